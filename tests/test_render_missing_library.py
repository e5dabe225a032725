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
