"""Headless OpenGL for `mujoco.Renderer`: EGL on a GPU machine, OSMesa (Debian `libosmesa6`) on CPU.

MuJoCo picks its GL backend from MUJOCO_GL when `mujoco` is first imported, so `select_backend` must run before that
import (`dfm_jax.viz` calls it on import). When mujoco was already imported without MUJOCO_GL on a machine with no
display, `ensure_headless` swaps in the headless context class, because the default (GLFW) needs a window system.
"""

import ctypes.util
import os
import pathlib
import sys

HEADLESS = ("egl", "osmesa")
# The shared library each headless backend loads through PyOpenGL, and the Debian/Ubuntu package that provides it.
LIBRARIES = {"osmesa": ("OSMesa", "libosmesa6"), "egl": ("EGL", "libegl1")}


class RenderUnavailable(RuntimeError):
  """The GL library of the headless backend is missing; the message is one line that ends with the fix."""


def missing_library_message(backend: str) -> str:
  """The one line a user sees when `backend`'s GL library is missing (entry points print it and exit 2)."""
  lib, package = LIBRARIES[backend]
  return (f"rendering needs the {lib} library (MUJOCO_GL={backend}), which is not installed; fix: "
          f"apt-get install -y {package}")


def _has_nvidia_gpu() -> bool:
  return any(pathlib.Path("/dev").glob("nvidia[0-9]*"))


def default_backend() -> str:
  """'egl' where an NVIDIA GPU is visible, else 'osmesa' (software rendering, works on any Linux machine)."""
  return "egl" if _has_nvidia_gpu() else "osmesa"


def select_backend() -> str:
  """Sets MUJOCO_GL (unless the user did) before mujoco is imported; returns the backend in effect."""
  if "mujoco" not in sys.modules and not os.environ.get("DISPLAY"):
    os.environ.setdefault("MUJOCO_GL", default_backend())
  return active_backend()


def active_backend() -> str:
  """The backend mujoco's Renderer will use: 'egl', 'osmesa', 'glfw' (needs a display) or 'unset'."""
  if "mujoco" in sys.modules:
    from mujoco.rendering.classic import gl_context  # pylint: disable=import-outside-toplevel
    name = getattr(gl_context, "_MUJOCO_GL", "")
  else:
    name = os.environ.get("MUJOCO_GL", "")
  return name if name in HEADLESS else ("glfw" if name in ("", "glfw") else name)


def library_available(backend: str) -> bool:
  """True if `backend`'s GL library can be found (OSMesa: apt-get install libosmesa6; EGL: libegl1)."""
  return backend not in LIBRARIES or ctypes.util.find_library(LIBRARIES[backend][0]) is not None


def osmesa_available() -> bool:
  """True if the OSMesa library is installed (Debian/Ubuntu: apt-get install libosmesa6)."""
  return library_available("osmesa")


def check_available() -> None:
  """Raises RenderUnavailable (one line with the fix) if the backend mujoco will use lacks its GL library; without
  this check PyOpenGL fails later with a NullFunctionError traceback on the first context."""
  backend = active_backend()
  if backend not in HEADLESS and not os.environ.get("DISPLAY"):
    backend = default_backend()
  if not library_available(backend):
    raise RenderUnavailable(missing_library_message(backend))


def ensure_headless() -> str:
  """Makes mujoco.Renderer usable without a display; returns the backend. Raises RenderUnavailable with the fix
  if the backend's GL library is missing."""
  check_available()
  backend = active_backend()
  if backend in HEADLESS or os.environ.get("DISPLAY"):
    return backend
  from mujoco.rendering.classic import gl_context  # pylint: disable=import-outside-toplevel
  wanted = default_backend()
  try:
    if wanted == "egl":
      from mujoco.egl import GLContext  # pylint: disable=import-outside-toplevel
    else:
      from mujoco.osmesa import GLContext  # pylint: disable=import-outside-toplevel
  except ImportError as e:
    raise RuntimeError(f"dfm_jax.viz: mujoco was imported with MUJOCO_GL unset and there is no display; loading the "
                       f"{wanted} context failed ({e}). Set MUJOCO_GL={wanted} before Python starts.") from e
  gl_context.GLContext = GLContext  # Renderer reads this module attribute when it is constructed.
  gl_context._MUJOCO_GL = wanted  # pylint: disable=protected-access
  return wanted
