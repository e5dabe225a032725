"""`make demo` at its tiny size: with the committed models and policy present, every video and figure is written
and nothing is skipped (the demo is what a newcomer runs first)."""

import json

import numpy as np
import pytest
from PIL import Image

from dfm_jax import robots
from dfm_jax.viz import gl


@pytest.mark.slow
def test_tiny_demo_writes_videos_and_figures(tmp_path):
  if gl.default_backend() == "osmesa" and not gl.osmesa_available():
    pytest.skip("OSMesa is not installed (apt-get install -y libosmesa6)")
  from dfm_jax.experiments import demo  # pylint: disable=import-outside-toplevel
  from dfm_jax.learning import policy as policy_lib  # pylint: disable=import-outside-toplevel
  # --policy as a user passes their own run's folder (here the committed one, which is also the default).
  demo.main(["--tiny", "--policy", str(policy_lib.committed_dir() / "dfm"), "--out", str(tmp_path)])
  summary = json.loads((tmp_path / "summary.json").read_text())
  assert summary["skipped"] == [], summary["skipped"]
  assert any("policy_" in v for v in summary["videos"]) and len(summary["figures"]) >= 4
  for path in summary["videos"]:
    with Image.open(path) as gif:
      assert gif.n_frames >= 2
  for path in summary["figures"]:
    with Image.open(path) as png:
      assert png.size[0] > 100


def _motion_folder(root):
  from dfm_jax.motion import io, library  # pylint: disable=import-outside-toplevel
  for name, frames, loop in (("gait", 148, True), ("hop", 120, False)):
    q, v = library.get("side_sway" if loop else "bounce").evaluate(np.arange(frames) / 100.0)
    io.save_npz(library.build_clip("side_sway").replace(name=name, qpos=q, qvel=v, loop=loop), root / f"{name}.npz")
  return root


def test_demo_shows_a_motion_set_and_refuses_bad_input(tmp_path, capsys):
  """With --motions the demo's clips (videos, Figs. 4-5) and its transition pair are the user's; flags that do not fit
  and bad files end it with one line and no output folder."""
  from dfm_jax.experiments import demo  # pylint: disable=import-outside-toplevel
  (tmp_path / "set").mkdir()
  folder = _motion_folder(tmp_path / "set")
  args = demo.parse_args(["--motions", str(folder), "--out", str(tmp_path / "o")])
  clips, pair = demo.demo_clips(args)
  assert [c.name for c in clips] == ["gait", "hop"] and [c.name for c in pair] == ["gait", "hop"]
  assert [c.num_frames for c in clips] == [148, 120]
  one = demo.parse_args(["--motions", str(folder / "gait.npz"), "--out", str(tmp_path / "o")])
  pair = robots.load_robot("aibo").figures.demo_transition
  assert [c.name for c in demo.demo_clips(one)[1]] == list(pair)  # A set of one: the robot's pair.
  for argv, message in [(["--motions", str(folder), "--dances", "head_bob"], "expected no --dances"),
                        (["--extend", "hold"], "only with --motions"),
                        (["--models-dir", str(tmp_path / "nowhere")], "no PAE model at"),
                        (["--policy", str(tmp_path / "nowhere")], "no policy folder at")]:
    with pytest.raises(SystemExit):
      demo.parse_args([*argv, "--out", str(tmp_path / "o")])
    assert message in capsys.readouterr().err
  (folder / "bad.npz").write_bytes(b"not a zip")
  with pytest.raises(SystemExit) as e:
    demo.main(["--motions", str(folder), "--out", str(tmp_path / "o")])
  assert e.value.code == 2 and "bad.npz" in capsys.readouterr().err and not (tmp_path / "o").exists()


def test_demo_takes_the_robot(tmp_path, capsys):
  """`demo --robot mit_humanoid` shows the humanoid's gaits and its transition; a policy of the other robot is
  refused before anything is written."""
  from dfm_jax.experiments import demo  # pylint: disable=import-outside-toplevel
  from dfm_jax.learning import policy as policy_lib  # pylint: disable=import-outside-toplevel
  args = demo.parse_args(["--robot", "mit_humanoid", "--out", str(tmp_path / "o")])
  clips, pair = demo.demo_clips(args)
  figures = robots.load_robot("mit_humanoid").figures
  assert [c.name for c in clips] == list(figures.demo_dances)
  assert [c.name for c in pair] == list(figures.demo_transition)
  assert all(c.robot.name == "mit_humanoid" and c.qpos.shape[1] == 18 for c in clips + list(pair))
  for argv, message in [(["--policy", str(policy_lib.committed_dir() / "dfm")], "trained for robot 'aibo'"),
                        (["--dances", "head_bob"], "unknown ['head_bob']")]:
    with pytest.raises(SystemExit):
      demo.parse_args(["--robot", "mit_humanoid", *argv, "--out", str(tmp_path / "o")])
    assert message in capsys.readouterr().err
  assert not (tmp_path / "o").exists()
