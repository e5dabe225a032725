"""Clip files: `.npz` (save/load) and `.csv` (import). Loading never runs code from the file (allow_pickle=False);
every error names the file and the field; writes go to a temporary file that is renamed, so nothing is half-written.

`.npz` fields: joint_names (string array [J]), fps (scalar), qpos and qvel ([T, J], rad and rad/s), name (string),
speed (scalar), loop (bool). On load qvel may be absent (then it is finite differences of qpos), as may name
(file stem), speed (1.0) and loop (False). `.csv`: a header row of joint names, then one row of radians per frame
(or degrees with degrees=True); the frame rate must be given.
"""

import csv
import os
import pathlib
import tempfile
from collections.abc import Iterable

import numpy as np

from dfm_jax import robot
from dfm_jax.motion import processing
from dfm_jax.motion.clip import WINDOW, MotionClip, MotionError, fail, finite_difference_velocity

PathLike = str | os.PathLike


def _atomic_write(path: pathlib.Path, write) -> None:
  path.parent.mkdir(parents=True, exist_ok=True)
  fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
  try:
    with os.fdopen(fd, "wb") as f:
      write(f)
    os.replace(tmp, path)
  except BaseException:
    pathlib.Path(tmp).unlink(missing_ok=True)
    raise


def save_npz(clip: MotionClip, path: PathLike) -> pathlib.Path:
  path = pathlib.Path(path)
  fields = dict(joint_names=np.array(clip.joint_names, dtype=str), fps=np.float64(clip.fps), qpos=clip.qpos,
                qvel=clip.qvel, name=np.array(clip.name, dtype=str), speed=np.float64(clip.speed),
                loop=np.bool_(clip.loop))
  _atomic_write(path, lambda f: np.savez(f, **fields))
  return path


def save_csv(clip: MotionClip, path: PathLike) -> pathlib.Path:
  """Positions only, in radians, as `load_csv` reads them back (velocities are recomputed on import)."""
  path = pathlib.Path(path)

  def write(f):
    lines = [",".join(clip.joint_names)] + [",".join(f"{v:.9g}" for v in row) for row in clip.qpos]
    f.write(("\n".join(lines) + "\n").encode())

  _atomic_write(path, write)
  return path


def _require_file(path: pathlib.Path) -> None:
  if not path.is_file():
    raise fail(str(path), "file", "no such file", "an existing file")


def _scalar(data, field: str, src: str, default=None, kind=float):
  if field not in data.files:
    if default is None:
      raise fail(src, field, "no such field", f"a {kind.__name__} scalar")
    return default
  try:
    arr = data[field]
  except ValueError as e:  # object arrays need pickle, which is refused.
    raise fail(src, field, f"an object array ({e})", f"a plain {kind.__name__} scalar (pickle is not allowed)")
  if arr.shape != () and arr.size != 1:
    raise fail(src, field, f"shape {arr.shape}", "a scalar")
  try:
    return kind(arr.reshape(()).item())
  except (TypeError, ValueError):
    raise fail(src, field, repr(arr.reshape(()).item()), f"a {kind.__name__}") from None


def _array(data, field: str, src: str, dtype) -> np.ndarray:
  try:
    arr = data[field]
  except ValueError as e:
    raise fail(src, field, f"an object array ({e})", "a plain numeric/string array (pickle is not allowed)")
  if dtype is str:
    if arr.dtype.kind != "U":
      raise fail(src, field, f"dtype {arr.dtype}", "a string array")
    return arr
  if arr.dtype.kind not in "fiu":
    raise fail(src, field, f"dtype {arr.dtype}", "a float array")
  return arr.astype(np.float64)


def _order_columns(names, arrays: Iterable[np.ndarray | None], src: str) -> list[np.ndarray | None]:
  """Reorders columns from the file's joint order to robot.JOINT_NAMES, or explains what is wrong with the names."""
  names = [str(n).strip() for n in names]
  missing = [n for n in robot.JOINT_NAMES if n not in names]
  unknown = [n for n in names if n not in robot.JOINT_NAMES]
  dupes = sorted({n for n in names if names.count(n) > 1})
  if missing or unknown or dupes:
    raise fail(src, "joint_names", f"missing {missing}, unknown {unknown}, duplicated {dupes}",
               f"each of the {robot.NUM_JOINTS} robot joints {list(robot.JOINT_NAMES)} exactly once")
  order = [names.index(n) for n in robot.JOINT_NAMES]
  return [None if a is None else a[:, order] for a in arrays]


def _finish(src: str, name: str, fps: float, qpos: np.ndarray, qvel: np.ndarray | None, loop: bool, speed: float,
            target_fps: float | None, min_frames: int, fix_speed: bool) -> MotionClip:
  """Shared tail of both loaders: shape and value checks, clip validation, resample, slow-down, tiling."""
  if not np.isfinite(fps) or fps <= 0:
    raise fail(src, "fps", repr(fps), "a positive frame rate in Hz (e.g. 100)")
  for field, arr in (("qpos", qpos), ("qvel", qvel)):
    if arr is None:
      continue
    if arr.ndim != 2 or arr.shape[1] != robot.NUM_JOINTS or arr.shape[0] < 2:
      raise fail(src, field, f"shape {arr.shape}", f"[frames, {robot.NUM_JOINTS}] with at least 2 frames")
  if qvel is None:
    qvel = finite_difference_velocity(qpos, fps, loop) if np.isfinite(qpos).all() else np.zeros_like(qpos)
  try:
    clip = MotionClip(name=name, joint_names=robot.JOINT_NAMES, fps=fps, qpos=qpos, qvel=qvel, loop=loop,
                      speed=speed)
    if target_fps is not None and not np.isclose(fps, target_fps):
      clip = processing.resample(clip, target_fps)
    if fix_speed:
      clip = processing.fit_speed(clip)
    if clip.num_frames < min_frames and not clip.loop:
      raise fail(src, "qpos", f"{clip.num_frames} frames at {clip.fps:g} fps and loop=False",
                 f">= {min_frames} frames (one window), or a looping clip that can be tiled")
    return processing.tile(clip, min_frames)
  except MotionError as e:
    msg = str(e)
    raise MotionError(msg if msg.startswith(src) else f"{src}: {msg}") from None


def load_npz(path: PathLike, target_fps: float | None = robot.MOTION_FPS, min_frames: int = WINDOW,
             fix_speed: bool = False) -> MotionClip:
  """Loads and validates a clip; resamples to target_fps (None keeps the file's rate); tiles a short loop."""
  path = pathlib.Path(path)
  src = str(path)
  _require_file(path)
  try:
    data = np.load(path, allow_pickle=False)
  except Exception as e:  # noqa: BLE001 - any unreadable file gets the same clear message.
    raise fail(src, "file", f"unreadable ({type(e).__name__}: {e})", "a .npz archive written by numpy") from None
  with data:
    for field in ("joint_names", "qpos"):
      if field not in data.files:
        raise fail(src, field, f"no such field (fields: {sorted(data.files)})", "joint_names, fps, qpos[, qvel]")
    if "fps" not in data.files:
      raise fail(src, "fps", "no such field: the frame rate is unknown", "a scalar frame rate in Hz")
    names = _array(data, "joint_names", src, str)
    qpos = _array(data, "qpos", src, float)
    qvel = _array(data, "qvel", src, float) if "qvel" in data.files else None
    fps = _scalar(data, "fps", src)
    name = _scalar(data, "name", src, default=path.stem, kind=str)
    speed = _scalar(data, "speed", src, default=1.0)
    loop = _scalar(data, "loop", src, default=False, kind=bool)
  if names.ndim != 1:
    raise fail(src, "joint_names", f"shape {names.shape}", "a 1-D string array")
  if qpos.ndim != 2:
    raise fail(src, "qpos", f"shape {qpos.shape}", "[frames, joints]")
  if qpos.shape[1] != names.shape[0]:
    raise fail(src, "qpos", f"{qpos.shape[1]} columns", f"one per joint name ({names.shape[0]})")
  if qvel is not None and qvel.shape != qpos.shape:
    raise fail(src, "qvel", f"shape {qvel.shape}", f"the shape of qpos {qpos.shape}")
  qpos, qvel = _order_columns(names, (qpos, qvel), src)
  return _finish(src, name, fps, qpos, qvel, loop, speed, target_fps, min_frames, fix_speed)


def load_csv(path: PathLike, fps: float | None, name: str | None = None, loop: bool = False,
             target_fps: float | None = robot.MOTION_FPS, min_frames: int = WINDOW, degrees: bool = False,
             fix_speed: bool = False) -> MotionClip:
  """Imports a header-plus-rows CSV of joint angles recorded at `fps` (required: CSV carries no frame rate)."""
  path = pathlib.Path(path)
  src = str(path)
  _require_file(path)
  if fps is None:
    raise fail(src, "fps", "not given (CSV files carry no frame rate)", "fps=<Hz> of the recording")
  with open(path, newline="") as f:
    rows = [r for r in csv.reader(f) if r and any(c.strip() for c in r)]
  if len(rows) < 2:
    raise fail(src, "rows", f"{len(rows)} non-empty rows", "a header row of joint names and at least 2 frames")
  header, body = rows[0], rows[1:]
  values = np.empty((len(body), len(header)))
  for i, row in enumerate(body):
    if len(row) != len(header):
      raise fail(src, f"row {i + 2}", f"{len(row)} cells", f"{len(header)} (one per header column)")
    for j, cell in enumerate(row):
      try:
        values[i, j] = float(cell)
      except ValueError:
        raise fail(src, f"row {i + 2}, column '{header[j].strip()}'", repr(cell), "a number") from None
  if degrees:
    values = np.deg2rad(values)
  (qpos,) = _order_columns(header, (values,), src)
  return _finish(src, name or path.stem, float(fps), qpos, None, loop, 1.0, target_fps, min_frames, fix_speed)


def load(path: PathLike, fps: float | None = None, **kwargs) -> MotionClip:
  """Dispatches on the suffix: .npz -> load_npz, .csv -> load_csv (which needs fps)."""
  path = pathlib.Path(path)
  if path.suffix.lower() == ".csv":
    return load_csv(path, fps, **kwargs)
  if path.suffix.lower() == ".npz":
    kwargs.pop("loop", None), kwargs.pop("name", None), kwargs.pop("degrees", None)
    return load_npz(path, **kwargs)
  raise fail(str(path), "file", f"suffix {path.suffix!r}", "'.npz' or '.csv'")
