"""Clip files: `.npz` (save/load) and `.csv` (import). Loading never runs code from the file (allow_pickle=False);
every error is a MotionError naming the file, the field and the fix; sizes are bounded before anything is allocated
(`MIN_FPS`..`MAX_FPS`, `MAX_DURATION_S`, `MAX_MEMBER_BYTES`, `MAX_CSV_BYTES`); writes go to a temporary file that
is renamed, so nothing is half-written.

`.npz` fields: joint_names (string array [J]), fps (scalar), qpos and qvel ([T, J], rad and rad/s), name (string),
speed (scalar), loop (a real boolean). On load qvel may be absent (then it is finite differences of qpos), as may
name (file stem), speed (1.0) and loop (False); a qvel that disagrees with its qpos is replaced by finite
differences, with a note. `.csv`: a header row of joint names, then one row of radians per frame (or degrees with
degrees=True); the frame rate must be given.

`read*` returns the clip as stored (source rate) and notes; `load*` also runs `processing.prepare` (100 Hz,
optional slow-down, short-clip extension). Every reader takes the robot the clip is for (`spec`, a
`robots.RobotSpec`; aibo when None): its joint names order the columns and its limits check the clip.
"""

import csv
import os
import pathlib
import tempfile
from collections.abc import Iterable

import numpy as np
from numpy.lib import format as npy_format

from dfm_jax import robot, robots
from dfm_jax.motion import processing
from dfm_jax.motion.clip import (WINDOW, MotionClip, MotionError, fail, finite_difference_velocity,
                                 velocity_consistent, velocity_mismatch)

PathLike = str | os.PathLike

# Source frame rates accepted (Hz): below 1 Hz a file is keyframes, not motion; above 1 kHz it is a sensor log.
MIN_FPS, MAX_FPS = 1.0, 1000.0
MAX_DURATION_S = processing.MAX_DURATION_S
MAX_SOURCE_FRAMES = int(MAX_DURATION_S * MAX_FPS)
MAX_MEMBER_BYTES = 64 * 2**20  # one uncompressed .npz member; 10 min at 1 kHz of 14 float64 joints is 67 MB.
MAX_CSV_BYTES = 128 * 2**20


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


def _writable(path: pathlib.Path) -> None:
  if path.is_dir():
    raise fail(str(path), "out", "an existing directory", "a file path such as DIR/clip.npz (or --out-dir DIR)")


def save_npz(clip: MotionClip, path: PathLike) -> pathlib.Path:
  path = pathlib.Path(path)
  _writable(path)
  fields = dict(joint_names=np.array(clip.joint_names, dtype=str), fps=np.float64(clip.fps), qpos=clip.qpos,
                qvel=clip.qvel, name=np.array(clip.name, dtype=str), speed=np.float64(clip.speed),
                loop=np.bool_(clip.loop))
  _atomic_write(path, lambda f: np.savez(f, **fields))
  return path


def save_csv(clip: MotionClip, path: PathLike) -> pathlib.Path:
  """Positions only, in radians, as `load_csv` reads them back (velocities are recomputed on import)."""
  path = pathlib.Path(path)
  _writable(path)

  def write(f):
    lines = [",".join(clip.joint_names)] + [",".join(f"{v:.9g}" for v in row) for row in clip.qpos]
    f.write(("\n".join(lines) + "\n").encode())

  _atomic_write(path, write)
  return path


def _require_file(path: pathlib.Path) -> None:
  if not path.is_file():
    raise fail(str(path), "file", "no such file", "an existing file")


def _member(data, field: str, src: str) -> np.ndarray:
  """One .npz member, its header and size checked before its data is read (never unpickled)."""
  name = field + ".npy" if field + ".npy" in data.zip.namelist() else field
  info = data.zip.getinfo(name)
  if info.file_size > MAX_MEMBER_BYTES:
    raise fail(src, field, f"{info.file_size:,} bytes uncompressed", f"at most {MAX_MEMBER_BYTES:,} bytes (about "
               f"{MAX_DURATION_S:g} s at {MAX_FPS:g} Hz): cut the recording into shorter clips")
  try:
    with data.zip.open(name) as f:
      version = npy_format.read_magic(f)
      read_header = {(1, 0): npy_format.read_array_header_1_0, (2, 0): npy_format.read_array_header_2_0}[version]
      shape, _, dtype = read_header(f)
  except Exception as e:  # noqa: BLE001 - any broken header (bad magic, unknown version, garbage) is the same fix.
    raise fail(src, field, f"a member without a valid .npy header ({type(e).__name__}: {e})",
               "an intact array written by numpy: re-export the file") from None
  if dtype.hasobject:
    raise fail(src, field, f"an object array (dtype {dtype})", "a plain numeric/string array (pickle is not allowed)")
  nbytes = int(np.prod(shape, dtype=np.float64)) * dtype.itemsize
  if nbytes > MAX_MEMBER_BYTES:
    raise fail(src, field, f"a header declaring shape {shape} ({nbytes:,} bytes)",
               f"at most {MAX_MEMBER_BYTES:,} bytes: cut the recording into shorter clips")
  try:
    arr = data[field]
  except Exception as e:  # noqa: BLE001 - CRC errors, truncated data, zlib errors: the member is corrupt.
    raise fail(src, field, f"a corrupt member ({type(e).__name__}: {e})",
               "an intact .npz: re-export or re-copy the file") from None
  if not isinstance(arr, np.ndarray):
    raise fail(src, field, "a member that is not a .npy array", "an array written by numpy: re-export the file")
  return arr


def _scalar(data, field: str, src: str, default=None, kind=float):
  if field not in data.files:
    if default is None:
      raise fail(src, field, "no such field", f"a {kind.__name__} scalar")
    return default
  arr = _member(data, field, src)
  if arr.shape != () and arr.size != 1:
    raise fail(src, field, f"shape {arr.shape}", "a scalar")
  value = arr.reshape(()).item()
  if kind is bool:
    # bool("False") is True: only real booleans (or the integers 0 and 1) are read as booleans.
    if arr.dtype.kind == "b" or (arr.dtype.kind in "iu" and value in (0, 1)):
      return bool(value)
    raise fail(src, field, f"{value!r} (dtype {arr.dtype})", "a boolean, e.g. np.bool_(True); strings are not read "
               "as booleans")
  if kind is float and arr.dtype.kind not in "fiu":
    raise fail(src, field, f"{value!r} (dtype {arr.dtype})", "a number")
  try:
    return kind(value)
  except (TypeError, ValueError):
    raise fail(src, field, repr(value), f"a {kind.__name__}") from None


def _array(data, field: str, src: str, dtype) -> np.ndarray:
  arr = _member(data, field, src)
  if dtype is str:
    if arr.dtype.kind != "U":
      raise fail(src, field, f"dtype {arr.dtype}", "a string array")
    return arr
  if arr.dtype.kind not in "fiu":
    raise fail(src, field, f"dtype {arr.dtype}", "a float array")
  return arr.astype(np.float64)


def _order_columns(names, arrays: Iterable[np.ndarray | None], src: str,
                   spec: robots.RobotSpec) -> list[np.ndarray | None]:
  """Reorders columns from the file's joint order to the robot's, or explains what is wrong with the names."""
  names = [str(n).strip() for n in names]
  missing = [n for n in spec.joint_names if n not in names]
  unknown = [n for n in names if n not in spec.joint_names]
  dupes = sorted({n for n in names if names.count(n) > 1})
  if missing or unknown or dupes:
    other = _robot_with_joints(names, spec.name)
    raise fail(src, "joint_names", f"missing {missing}, unknown {unknown}, duplicated {dupes}",
               f"the {spec.num_joints} {spec.name} joints, each once; these are the {other} joints: pass --robot "
               f"{other} where the command takes it (robot='{other}' in Python)" if other else
               f"each of the {spec.num_joints} {spec.name} joints {list(spec.joint_names)} exactly once")
  order = [names.index(n) for n in spec.joint_names]
  return [None if a is None else a[:, order] for a in arrays]


def _robot_with_joints(names, current: str) -> str | None:
  """Another known robot whose joints are exactly `names` (a clip made for it), or None."""
  for name in robots.known_robots():
    try:
      if name != current and set(names) == set(robots.load_robot(name).joint_names):
        return name
    except robots.RobotSpecError:  # A broken robot.json elsewhere must not replace this file's error.
      continue
  return None


def _check_rate(src: str, fps: float, frames: int, flag: str) -> None:
  """fps and duration inside the bounds, before resampling allocates duration x 100 Hz frames."""
  if not np.isfinite(fps) or not MIN_FPS <= fps <= MAX_FPS:
    raise fail(src, "fps", repr(fps), f"a frame rate in Hz between {MIN_FPS:g} and {MAX_FPS:g} ({flag})")
  if frames > MAX_SOURCE_FRAMES or frames / fps > MAX_DURATION_S:
    raise fail(src, "fps", f"{frames} frames at {fps:g} fps = {frames / fps:.0f} s", f"at most {MAX_DURATION_S:g} "
               f"s per clip ({MAX_SOURCE_FRAMES:,} frames): check the frame rate ({flag}) or cut the recording")


def _build(src: str, name: str, fps: float, qpos: np.ndarray, qvel: np.ndarray | None, loop: bool,
           speed: float, notes: list[str], spec: robots.RobotSpec) -> MotionClip:
  """The clip as stored, validated; a qvel that disagrees with its own qpos is replaced (with a note)."""
  for field, arr in (("qpos", qpos), ("qvel", qvel)):
    if arr is None:
      continue
    if arr.ndim != 2 or arr.shape[1] != spec.num_joints or arr.shape[0] < 2:
      raise fail(src, field, f"shape {arr.shape}", f"[frames, {spec.num_joints}] with at least 2 frames")
  derived = finite_difference_velocity(qpos, fps, loop) if np.isfinite(qpos).all() else np.zeros_like(qpos)
  try:
    clip = MotionClip(name=name, joint_names=spec.joint_names, fps=fps, qpos=qpos,
                      qvel=derived if qvel is None else qvel, loop=loop, speed=speed, robot=spec)
  except MotionError as e:
    raise _in_file(src, e) from None
  if qvel is not None and not velocity_consistent(clip):
    notes.append(f"{src}: qvel disagrees with finite differences of qpos by up to {velocity_mismatch(clip):.3f} "
                 "rad/s; replaced by "
                 "central differences of qpos")
    clip = clip.replace(qvel=derived)
  return clip


def _in_file(src: str, e: MotionError) -> MotionError:
  """The error re-sourced to the file (processing names the clip, which a user may not recognise)."""
  msg = str(e)
  if msg.startswith("clip '") or msg.startswith("MotionClip '"):
    msg = msg.split(": ", 1)[1]
  return MotionError(msg if msg.startswith(src) else f"{src}: {msg}")


def read_npz(path: PathLike, loop: bool | None = None, notes: list[str] | None = None,
             spec: robots.RobotSpec | None = None) -> MotionClip:
  """The clip as stored (its own fps); loop=None keeps the file's loop field, True/False overrides it."""
  spec = spec or robots.load_robot()
  path = pathlib.Path(path)
  src = str(path)
  notes = [] if notes is None else notes
  _require_file(path)
  try:
    data = np.load(path, allow_pickle=False)
  except Exception as e:  # noqa: BLE001 - any unreadable file gets the same clear message.
    raise fail(src, "file", f"unreadable ({type(e).__name__}: {e})", "a .npz archive written by numpy") from None
  if not isinstance(data, np.lib.npyio.NpzFile):
    raise fail(src, "file", f"a single {type(data).__name__}, not an archive", "a .npz archive (np.savez)")
  with data:
    for field in ("joint_names", "qpos"):
      if field not in data.files:
        raise fail(src, field, f"no such field (fields: {sorted(data.files)})", "joint_names, fps, qpos[, qvel]")
    if "fps" not in data.files:
      raise fail(src, "fps", "no such field: the frame rate is unknown", "a scalar frame rate in Hz")
    fps = _scalar(data, "fps", src)
    names = _array(data, "joint_names", src, str)
    qpos = _array(data, "qpos", src, float)
    _check_rate(src, fps, qpos.shape[0] if qpos.ndim else 0, "the file's fps field")
    qvel = _array(data, "qvel", src, float) if "qvel" in data.files else None
    name = _scalar(data, "name", src, default=path.stem, kind=str)
    speed = _scalar(data, "speed", src, default=1.0)
    stored_loop = _scalar(data, "loop", src, default=False, kind=bool)
  if names.ndim != 1:
    raise fail(src, "joint_names", f"shape {names.shape}", "a 1-D string array")
  if qpos.ndim != 2:
    raise fail(src, "qpos", f"shape {qpos.shape}", "[frames, joints]")
  if qpos.shape[1] != names.shape[0]:
    raise fail(src, "qpos", f"{qpos.shape[1]} columns", f"one per joint name ({names.shape[0]})")
  if qvel is not None and qvel.shape != qpos.shape:
    raise fail(src, "qvel", f"shape {qvel.shape}", f"the shape of qpos {qpos.shape}")
  qpos, qvel = _order_columns(names, (qpos, qvel), src, spec)
  if loop is not None and loop != stored_loop:
    qvel = None  # the file's velocities at the ends assume its own loop flag.
  return _build(src, name, fps, qpos, qvel, stored_loop if loop is None else loop, speed, notes, spec)


def read_csv(path: PathLike, fps: float | None, name: str | None = None, loop: bool = False, degrees: bool = False,
             notes: list[str] | None = None, spec: robots.RobotSpec | None = None) -> MotionClip:
  """A header-plus-rows CSV of joint angles recorded at `fps` (required: CSV carries no frame rate), as stored."""
  spec = spec or robots.load_robot()
  path = pathlib.Path(path)
  src = str(path)
  notes = [] if notes is None else notes
  _require_file(path)
  if fps is None:
    raise fail(src, "fps", "not given (CSV files carry no frame rate)", "fps=<Hz> of the recording (CLI --fps)")
  if not isinstance(fps, (int, float)) or not np.isfinite(fps) or not MIN_FPS <= fps <= MAX_FPS:
    raise fail(src, "fps", repr(fps), f"a frame rate in Hz between {MIN_FPS:g} and {MAX_FPS:g} (--fps)")
  size = path.stat().st_size
  if size > MAX_CSV_BYTES:
    raise fail(src, "file", f"{size:,} bytes", f"at most {MAX_CSV_BYTES:,} bytes: cut the recording into clips")
  rows = []
  try:
    with open(path, newline="", encoding="utf-8-sig") as f:
      reader = csv.reader(f)
      for r in reader:
        if r and any(c.strip() for c in r):
          rows.append(r)
          if len(rows) > MAX_SOURCE_FRAMES + 1:
            raise fail(src, "rows", f"more than {MAX_SOURCE_FRAMES:,} frames",
                       f"at most {MAX_SOURCE_FRAMES:,} ({MAX_DURATION_S:g} s at {MAX_FPS:g} Hz): cut the recording")
  except UnicodeDecodeError as e:
    raise fail(src, "file", f"bytes that are not UTF-8 text (byte {e.start}: {e.object[e.start:e.start + 4]!r})",
               "a UTF-8 CSV: re-save it as UTF-8 text") from None
  except csv.Error as e:
    raise fail(src, f"line {reader.line_num}", f"a malformed CSV record ({e})",
               f"comma-separated numbers, each cell under {csv.field_size_limit():,} characters") from None
  if len(rows) < 2:
    raise fail(src, "rows", f"{len(rows)} non-empty rows", "a header row of joint names and at least 2 frames")
  header, body = rows[0], rows[1:]
  _check_rate(src, float(fps), len(body), "--fps")
  values = np.empty((len(body), len(header)))
  for i, row in enumerate(body):
    if len(row) != len(header):
      raise fail(src, f"row {i + 2}", f"{len(row)} cells", f"{len(header)} (one per header column)")
    for j, cell in enumerate(row):
      try:
        values[i, j] = float(cell)
      except ValueError:
        raise fail(src, f"row {i + 2}, column '{header[j].strip()}'", repr(cell[:40]), "a number") from None
  if degrees:
    values = np.deg2rad(values)
  (qpos,) = _order_columns(header, (values,), src, spec)
  return _build(src, name or path.stem, float(fps), qpos, None, bool(loop), 1.0, notes, spec)


def read(path: PathLike, fps: float | None = None, loop: bool | None = None, degrees: bool = False,
         notes: list[str] | None = None, spec: robots.RobotSpec | None = None) -> MotionClip:
  """Dispatches on the suffix. Options that a format does not use are refused, not ignored: a .npz carries its own
  fps and radians, so fps and degrees are errors there; loop applies to both (None: the file's, or False for CSV)."""
  path = pathlib.Path(path)
  suffix = path.suffix.lower()
  if suffix == ".csv":
    return read_csv(path, fps, loop=bool(loop), degrees=degrees, notes=notes, spec=spec)
  if suffix == ".npz":
    if fps is not None:
      raise fail(str(path), "fps", f"fps={fps:g} given (--fps), but a .npz carries its own frame rate",
                 "no fps for .npz files (they are resampled to 100 Hz on import)")
    if degrees:
      raise fail(str(path), "degrees", "degrees=True given (--degrees), but a .npz stores radians",
                 "no degrees option for .npz files")
    return read_npz(path, loop=loop, notes=notes, spec=spec)
  raise fail(str(path), "file", f"suffix {path.suffix!r}", "'.npz' or '.csv'")


def load(path: PathLike, fps: float | None = None, loop: bool | None = None, degrees: bool = False,
         target_fps: float | None = robot.MOTION_FPS, min_frames: int = WINDOW, fix_speed: bool = False,
         extend: str | None = None, notes: list[str] | None = None,
         spec: robots.RobotSpec | None = None) -> MotionClip:
  """`read`, then `processing.prepare`: resampled to target_fps (None keeps the file's rate), optionally slowed to
  fit the servos, and a clip under min_frames extended (extend: None tiles loops only, or 'tile'/'hold'/'mirror')."""
  clip = read(path, fps=fps, loop=loop, degrees=degrees, notes=notes, spec=spec)
  try:
    return processing.prepare(clip, fps=target_fps or clip.fps, min_frames=min_frames, fix_speed=fix_speed,
                              extend_mode=extend)
  except MotionError as e:
    raise _in_file(str(path), e) from None


def load_npz(path: PathLike, target_fps: float | None = robot.MOTION_FPS, min_frames: int = WINDOW,
             fix_speed: bool = False, loop: bool | None = None, extend: str | None = None,
             spec: robots.RobotSpec | None = None) -> MotionClip:
  """Loads and validates a clip; resamples to target_fps (None keeps the file's rate); tiles a short loop."""
  if pathlib.Path(path).suffix.lower() != ".npz":
    raise fail(str(path), "file", f"suffix {pathlib.Path(path).suffix!r}", "'.npz' (use io.load for other files)")
  return load(path, loop=loop, target_fps=target_fps, min_frames=min_frames, fix_speed=fix_speed, extend=extend,
              spec=spec)


def load_csv(path: PathLike, fps: float | None, name: str | None = None, loop: bool = False,
             target_fps: float | None = robot.MOTION_FPS, min_frames: int = WINDOW, degrees: bool = False,
             fix_speed: bool = False, extend: str | None = None, spec: robots.RobotSpec | None = None) -> MotionClip:
  """Imports a header-plus-rows CSV of joint angles recorded at `fps` (required: CSV carries no frame rate)."""
  clip = read_csv(path, fps, name=name, loop=loop, degrees=degrees, spec=spec)
  try:
    return processing.prepare(clip, fps=target_fps or clip.fps, min_frames=min_frames, fix_speed=fix_speed,
                              extend_mode=extend)
  except MotionError as e:
    raise _in_file(str(path), e) from None
