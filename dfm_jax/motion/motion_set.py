"""A motion set: a user's clips (a folder, or a list of .npz/.csv files), optionally with the built-in library, as
the one input every later stage takes. Clips may have any length, loop or not, and any source rate: each goes
through `io.load` (100 Hz, qvel from qpos where resampled, short clips extended by the rule in
`processing.extend`), so what comes out is what `check --out` would have written. The reference table pads clips to
one length and masks the padding (`learning.reference`).
"""

import os
import pathlib
from collections.abc import Sequence

from dfm_jax import robots
from dfm_jax.motion import io, library_for, processing
from dfm_jax.motion.clip import WINDOW, MotionClip, fail

SUFFIXES = (".npz", ".csv")


def motion_files(paths: str | os.PathLike | Sequence[str | os.PathLike]) -> list[pathlib.Path]:
  """The files a set names: each path a clip file, or a folder whose .npz/.csv files (sorted) are taken."""
  paths = [paths] if isinstance(paths, (str, os.PathLike)) else list(paths)
  if not paths:
    raise fail("motion set", "paths", "no paths", "a folder or .npz/.csv files")
  files = []
  for p in map(pathlib.Path, paths):
    if p.is_dir():
      found = sorted(f for f in p.iterdir() if f.is_file() and f.suffix.lower() in SUFFIXES)
      if not found:
        raise fail(str(p), "folder", "no .npz or .csv files", "a folder holding clip files (.npz, .csv)")
      files.extend(found)
    elif p.suffix.lower() in SUFFIXES:
      files.append(p)
    elif not p.exists():
      raise fail(str(p), "file", "no such file or folder", "an existing .npz/.csv file or a folder of them")
    else:
      raise fail(str(p), "file", f"suffix {p.suffix!r}", "'.npz' or '.csv', or a folder of them")
  dupes = sorted({str(f) for f in files if files.count(f) > 1})
  if dupes:
    raise fail("motion set", "paths", f"files named twice: {dupes}", "each file once")
  return files


def load_motion_set(paths: str | os.PathLike | Sequence[str | os.PathLike] | None, include_library: bool = False,
                    speeds: Sequence[float] = (1.0,), library_speeds: Sequence[float] | None = None,
                    library_duration_s: float = 6.0, csv_fps: float | None = None, fix_speed: bool = False,
                    extend: str | None = None, min_frames: int = WINDOW,
                    notes: list[str] | None = None, robot: str = robots.DEFAULT_ROBOT) -> list[MotionClip]:
  """Loads a user's clips for `robot` (each at every factor in `speeds`) and, with include_library, the robot's
  library (aibo: the 34 dances at `library_speeds`, default its five; mit_humanoid: its 42 gaits as generated).
  Names are unique: a user clip is named after its file stem (plus `_x<speed>` when several speeds are asked), and
  one that clashes with a library clip is refused.

  Args:
    paths: folder(s) or .npz/.csv files; None or [] with include_library=True gives the library alone.
    speeds: playback-speed factors for the user's clips (DFM augments its dances to five; default as recorded).
    csv_fps: the frame rate of every .csv file (CSV carries none); refused if the set has no .csv.
    fix_speed, extend: as `io.load` (slow clips that are too fast for the servos; extend short ones).
  """
  spec = robots.load_robot(robot)  # A RobotSpecError names the robots known.
  library = library_for(robot)
  files = motion_files(paths) if paths or not include_library else []
  if csv_fps is not None and not any(f.suffix.lower() == ".csv" for f in files):
    raise fail("motion set", "csv_fps", f"{csv_fps:g} given but the set has no .csv files", "no csv_fps")
  if not speeds or any(not s > 0 for s in speeds):
    raise fail("motion set", "speeds", repr(tuple(speeds)), "positive playback-speed factors, e.g. (1.0,)")
  clips = []
  for f in files:
    base = io.load(f, fps=csv_fps if f.suffix.lower() == ".csv" else None, fix_speed=fix_speed, extend=extend,
                   min_frames=min_frames, notes=notes, spec=spec)
    for s in speeds:
      name = f.stem if len(speeds) == 1 else f"{f.stem}_x{s:g}"
      clip = base if s == 1.0 else processing.extend(processing.with_derived_velocity(
          processing.change_speed(base, s)), extend, min_frames)
      clips.append(clip.replace(name=name))
  names = [c.name for c in clips]
  dupes = sorted({n for n in names if names.count(n) > 1})
  if dupes:
    raise fail("motion set", "paths", f"clip names used twice: {dupes}", "file stems that differ (rename one)")
  if include_library:
    clash = sorted(set(names) & set(library.dance_names()))
    if clash:
      raise fail("motion set", "paths", f"files named like library clips: {clash}", "other file names")
    lib_speeds = {} if library_speeds is None else {"speeds": tuple(library_speeds)}
    clips.extend(library.all_clips(**lib_speeds, duration_s=library_duration_s))
  return clips


def describe(clips: Sequence[MotionClip]) -> str:
  """One line: how many clips, their lengths and how many loop."""
  lengths = [c.num_frames for c in clips]
  return (f"{len(clips)} clips, {min(lengths)}-{max(lengths)} frames at 100 Hz, "
          f"{sum(c.loop for c in clips)} looping")


# Quality gate: a policy conditioned on the latents can only follow the reconstruction, so a set that the PAE encodes
# much worse than its own training clips will be imitated about that badly (issue 36 measured 6x the library's MAE).
GATE_FACTOR = 2.0


def reconstruction_mae(model, clips: Sequence[MotionClip]) -> list[float]:
  """DFM-style (fresh encoding per frame) reconstruction MAE in rad of each clip under `model`."""
  import numpy as np  # pylint: disable=import-outside-toplevel
  from dfm_jax import representation as rep  # pylint: disable=import-outside-toplevel
  out = []
  for c in clips:
    ref = np.asarray(c.qpos, np.float32)
    q, _ = rep.dfm_reconstruct_clip(model, ref, c.loop)
    out.append(float(np.mean(np.abs(np.asarray(q) - ref))))
  return out


def flagged(names: Sequence[str], maes: Sequence[float], baseline_mae: float,
            factor: float = GATE_FACTOR) -> list[tuple[str, float]]:
  """(name, MAE) of every clip reconstructed more than factor x baseline_mae: the quality gate's verdict."""
  return [(n, m) for n, m in zip(names, maes) if m > factor * baseline_mae]


def quality_warning(names: Sequence[str], maes: Sequence[float], baseline_mae: float,
                    factor: float = GATE_FACTOR, robot: str = robots.DEFAULT_ROBOT) -> str | None:
  """A warning naming every clip reconstructed more than factor x baseline_mae, or None if there is none."""
  bad = flagged(names, maes, baseline_mae, factor)
  if not bad:
    return None
  listed = ", ".join(f"{n} {m:.3f} rad ({m / baseline_mae:.1f}x)" for n, m in bad)
  flag = robots.robot_flag(robot)
  return (f"warning: the representation reconstructs {len(bad)} of {len(names)} clips more than {factor:g}x worse "
          f"than its own training clips ({baseline_mae:.3f} rad): {listed}. A policy conditioned on its latents can "
          f"only follow the reconstruction; fine-tune it first (encode{flag} --motions ... --finetune) or train it on "
          f"the set (encode{flag} --motions ... --include-library)")
