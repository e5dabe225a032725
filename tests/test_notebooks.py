"""Runs every notebook in experiments/notebooks top to bottom at tiny size (DFM_NOTEBOOK_TINY=1), headless."""

import os
import pathlib

import pytest

nbclient = pytest.importorskip("nbclient", reason="nbclient is in the 'test' extra: pip install -e '.[test]'")
nbformat = pytest.importorskip("nbformat", reason="nbformat is in the 'test' extra: pip install -e '.[test]'")

from dfm_jax.viz import gl  # noqa: E402

ROOT = pathlib.Path(__file__).resolve().parents[1]
NOTEBOOKS = ROOT / "experiments" / "notebooks"
# Notebooks that roll out or train a policy in MJX compile the env on CPU (tens of seconds): marked slow.
SLOW = ("03_watch_a_policy.ipynb", "04_train.ipynb")
CELL_TIMEOUT_S = 600


def _params():
  paths = sorted(NOTEBOOKS.glob("*.ipynb"))
  return [pytest.param(p, id=p.stem, marks=[pytest.mark.slow] if p.name in SLOW else []) for p in paths]


@pytest.fixture(scope="module")
def out_dir(tmp_path_factory):
  return tmp_path_factory.mktemp("notebooks")  # shared, so 02 finds the dance that 01 saved.


def test_every_notebook_is_collected():
  assert (NOTEBOOKS / "01_design_a_dance.ipynb").exists() and (NOTEBOOKS / "02_encode.ipynb").exists()


@pytest.mark.parametrize("path", _params())
def test_notebook_runs_at_tiny_size(path: pathlib.Path, out_dir, monkeypatch):
  if gl.default_backend() == "osmesa" and not gl.osmesa_available():
    pytest.skip("OSMesa is not installed (apt-get install -y libosmesa6); the notebooks render video")
  # The kernel inherits this environment.
  monkeypatch.setenv("DFM_NOTEBOOK_TINY", "1")
  monkeypatch.setenv("DFM_NOTEBOOK_OUT", str(out_dir))
  monkeypatch.setenv("JAX_PLATFORMS", "cpu")
  monkeypatch.setenv("JAX_COMPILATION_CACHE_DIR", os.environ.get("DFM_JAX_CACHE", str(ROOT / ".cache" / "jax")))
  monkeypatch.setenv("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "1")
  monkeypatch.setenv("MUJOCO_GL", gl.default_backend())
  monkeypatch.delenv("MPLBACKEND", raising=False)  # The kernel's inline backend shows the figures.
  if path.name == "03_watch_a_policy.ipynb":  # A user's clip of its own length, not a library dance.
    from dfm_jax.motion import io, library  # pylint: disable=import-outside-toplevel
    clip = library.build_clip("side_sway")
    io.save_npz(clip.replace(name="my_sway", qpos=clip.qpos[:148], qvel=clip.qvel[:148]), out_dir / "my_sway.npz")
    monkeypatch.setenv("DFM_NOTEBOOK_MOTION", str(out_dir / "my_sway.npz"))
  nb = nbformat.read(path, as_version=4)
  client = nbclient.NotebookClient(nb, timeout=CELL_TIMEOUT_S, kernel_name="python3",
                                   resources={"metadata": {"path": str(NOTEBOOKS)}})
  client.execute()  # Raises CellExecutionError, with the failing cell and its traceback, on any error.
  outputs = [o for cell in nb.cells if cell.cell_type == "code" for o in cell.outputs]
  assert not [o for o in outputs if o.output_type == "error"]
  assert any("image/png" in o.get("data", {}) or "image/gif" in o.get("data", {}) for o in outputs), \
      f"{path.name}: no figure or video was displayed"
  if path.name == "03_watch_a_policy.ipynb":
    assert list((out_dir / "03_policy").glob("my_sway_*.gif")), "notebook 03 did not show the user's clip"
