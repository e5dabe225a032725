"""A machine without the OSMesa library (simulated: the loader finds no library) gets one line with the fix and exit
status 2 from the entry points that render, never PyOpenGL's NullFunctionError traceback."""

import ctypes.util

import pytest

from dfm_jax.viz import gl


@pytest.fixture
def no_gl_library(monkeypatch):
  real = ctypes.util.find_library
  monkeypatch.setattr(ctypes.util, "find_library", lambda name: None if name in ("OSMesa", "EGL") else real(name))
  monkeypatch.setattr(gl, "_has_nvidia_gpu", lambda: False)
  monkeypatch.delenv("DISPLAY", raising=False)


def test_check_names_the_package_to_install(no_gl_library):
  with pytest.raises(gl.RenderUnavailable) as err:
    gl.ensure_headless()
  message = str(err.value)
  assert "\n" not in message
  assert message.startswith("rendering needs the") and "fix: apt-get install -y lib" in message


def test_demo_exits_2_with_one_line(no_gl_library, capsys, tmp_path):
  from dfm_jax.experiments import demo  # pylint: disable=import-outside-toplevel
  with pytest.raises(SystemExit) as exit_:
    demo.main(["--tiny", "--out", str(tmp_path / "demo")])
  assert exit_.value.code == 2
  captured = capsys.readouterr()
  lines = captured.err.strip().splitlines()
  assert len(lines) == 1 and lines[0].startswith("error: rendering needs the"), captured.err
  assert "apt-get install -y lib" in lines[0] and "Traceback" not in captured.out + captured.err
  assert not (tmp_path / "demo").exists()  # Nothing half-written.


# A fresh Python process that finds no GL library: the loader lookup is patched at start-up by a sitecustomize module
# on PYTHONPATH, so `make demo` and a notebook's kernel run as they would on a machine without OSMesa or EGL.
_NO_GL_SITECUSTOMIZE = """
import ctypes.util
_real = ctypes.util.find_library
ctypes.util.find_library = lambda name: None if name in ("OSMesa", "EGL") else _real(name)
"""


@pytest.fixture
def no_gl_env(tmp_path):
  import os  # pylint: disable=import-outside-toplevel
  site = tmp_path / "no_gl_site"
  site.mkdir()
  (site / "sitecustomize.py").write_text(_NO_GL_SITECUSTOMIZE)
  env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "MUJOCO_GL")}
  env["PYTHONPATH"] = os.pathsep.join([str(site)] + [p for p in [os.environ.get("PYTHONPATH")] if p])
  return env


def test_make_demo_without_the_library_prints_one_line_with_the_fix(no_gl_env, tmp_path):
  import pathlib  # pylint: disable=import-outside-toplevel
  import shutil  # pylint: disable=import-outside-toplevel
  import subprocess  # pylint: disable=import-outside-toplevel
  root = pathlib.Path(__file__).resolve().parents[1]
  if shutil.which("make") is None or not (root / ".venv" / ".installed-stamp").exists():
    pytest.skip("needs make and the repository's .venv (`make install`)")
  if gl._has_nvidia_gpu():  # pylint: disable=protected-access
    pytest.skip("a GPU machine renders with EGL")
  result = subprocess.run(["make", "-s", "demo", f"OUT={tmp_path / 'runs'}"], cwd=root, env=no_gl_env,
                          capture_output=True, text=True, timeout=600, check=False)
  lines = [l for l in result.stderr.splitlines() if l.startswith("error:")]
  assert result.returncode != 0 and len(lines) == 1, result.stdout[-2000:] + result.stderr[-2000:]
  assert "rendering needs the OSMesa library" in lines[0] and "fix: apt-get install -y libosmesa6" in lines[0]
  assert "Traceback" not in result.stdout + result.stderr and not (tmp_path / "runs" / "demo").exists()


def test_a_notebook_without_the_library_runs_and_prints_the_fix(no_gl_env, tmp_path, monkeypatch):
  import pathlib  # pylint: disable=import-outside-toplevel
  nbclient = pytest.importorskip("nbclient")
  nbformat = pytest.importorskip("nbformat")
  if gl._has_nvidia_gpu():  # pylint: disable=protected-access
    pytest.skip("a GPU machine renders with EGL")
  notebooks = pathlib.Path(__file__).resolve().parents[1] / "experiments" / "notebooks"
  for key, value in {**no_gl_env, "DFM_NOTEBOOK_TINY": "1", "DFM_NOTEBOOK_OUT": str(tmp_path),
                     "JAX_PLATFORMS": "cpu"}.items():
    monkeypatch.setenv(key, value)  # The kernel inherits this environment.
  monkeypatch.delenv("MUJOCO_GL", raising=False)
  monkeypatch.delenv("MPLBACKEND", raising=False)
  nb = nbformat.read(notebooks / "01_design_a_dance.ipynb", as_version=4)
  nbclient.NotebookClient(nb, timeout=600, kernel_name="python3",
                          resources={"metadata": {"path": str(notebooks)}}).execute()
  text = "".join(o.get("text", "") for c in nb.cells if c.cell_type == "code" for o in c.outputs)
  assert "fix: apt-get install -y libosmesa6" in text
  assert not [o for c in nb.cells if c.cell_type == "code" for o in c.outputs if o.output_type == "error"]
