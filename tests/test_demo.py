"""`make demo` at its tiny size: with the committed models and policy present, every video and figure is written
and nothing is skipped (the demo is what a newcomer runs first)."""

import json

import pytest
from PIL import Image

from dfm_jax.viz import gl


@pytest.mark.slow
def test_tiny_demo_writes_videos_and_figures(tmp_path):
  if gl.default_backend() == "osmesa" and not gl.osmesa_available():
    pytest.skip("OSMesa is not installed (apt-get install -y libosmesa6)")
  from dfm_jax.experiments import demo  # pylint: disable=import-outside-toplevel
  demo.main(["--tiny", "--out", str(tmp_path)])
  summary = json.loads((tmp_path / "summary.json").read_text())
  assert summary["skipped"] == [], summary["skipped"]
  assert any("policy_" in v for v in summary["videos"]) and len(summary["figures"]) >= 4
  for path in summary["videos"]:
    with Image.open(path) as gif:
      assert gif.n_frames >= 2
  for path in summary["figures"]:
    with Image.open(path) as png:
      assert png.size[0] > 100
