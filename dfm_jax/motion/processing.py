"""Operations on sampled clips: resampling to another frame rate or playback speed, extending short clips (tile a
loop, hold the ends, mirror), and slowing a clip until its joint speeds fit the servo limits. These are the import
path for motion made elsewhere (mocap, another tool), so they work from frames alone, with C1 cubic Hermite
interpolation through (qpos, qvel).
"""

import numpy as np

from dfm_jax.motion.clip import (WINDOW, MotionClip, fail, finite_difference_velocity, oscillation_report,
                                 speed_report)


# Bounds on what an import may produce, checked before anything is allocated.
MIN_SPEED_FACTOR = 0.05  # slowing by more than 20x points to wrong units or a wrong fps, not to fast motion.
MAX_DURATION_S = 600.0  # 60,000 frames at 100 Hz; longer recordings should be cut into clips.


def sample(clip: MotionClip, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
  """qpos, qvel at arbitrary clip times (s): wraps if the clip loops, else clamps to [0, last frame]."""
  n, dt = clip.num_frames, clip.dt
  times = np.asarray(times, dtype=np.float64)
  q, v = clip.qpos, clip.qvel
  if clip.loop:
    times = np.mod(times, n * dt)
    q, v = np.concatenate([q, q[:1]]), np.concatenate([v, v[:1]])  # the frame after the last is the first.
  else:
    times = np.clip(times, 0.0, (n - 1) * dt)
  pos = times / dt
  i = np.clip(np.floor(pos).astype(int), 0, q.shape[0] - 2)
  u = (pos - i)[:, None]
  h00, h10, h01, h11 = 2 * u**3 - 3 * u**2 + 1, u**3 - 2 * u**2 + u, -2 * u**3 + 3 * u**2, u**3 - u**2
  d00, d10, d01, d11 = 6 * u**2 - 6 * u, 3 * u**2 - 4 * u + 1, -6 * u**2 + 6 * u, 3 * u**2 - 2 * u
  qi, qj, vi, vj = q[i], q[i + 1], v[i] * dt, v[i + 1] * dt
  qpos = h00 * qi + h10 * vi + h01 * qj + h11 * vj
  qvel = (d00 * qi + d10 * vi + d01 * qj + d11 * vj) / dt
  # Cubic overshoot between frames can poke past a limit the frames respect; clamp to the robot's range.
  return np.clip(qpos, clip.robot.joint_lower, clip.robot.joint_upper), qvel


def resample(clip: MotionClip, fps: float | None = None) -> MotionClip:
  """Same motion, same duration, new frame rate (e.g. 30 or 120 fps mocap -> 100 Hz; default the robot's)."""
  fps = clip.robot.motion_fps if fps is None else fps
  if not fps > 0:
    raise fail(f"clip '{clip.name}'", "fps", repr(fps), "a positive target frame rate")
  span = clip.duration_s if clip.loop else (clip.num_frames - 1) * clip.dt
  n = int(round(span * fps)) + (0 if clip.loop else 1)
  qpos, qvel = sample(clip, np.arange(n) / fps)
  return clip.replace(fps=fps, qpos=qpos, qvel=qvel)


def change_speed(clip: MotionClip, factor: float, duration_s: float | None = None) -> MotionClip:
  """Plays the clip `factor` times faster at the same fps: frame k shows clip time k * dt * factor.

  A looping clip wraps; a non-looping one is re-timed over its own length (duration / factor) unless
  duration_s is given, in which case it holds its last frame (speed 0) past the end.
  """
  if not factor > 0:
    raise fail(f"clip '{clip.name}'", "speed factor", repr(factor), "a positive number")
  if duration_s is None and clip.loop:
    # Whole frames per loop keep the seam exact; the factor moves by < 1/n, never faster than asked.
    n = int(np.ceil(clip.duration_s / factor * clip.fps - 1e-9))
    factor = clip.duration_s * clip.fps / n
  elif duration_s is None:
    n = int(round((clip.num_frames - 1) * clip.dt / factor * clip.fps)) + 1
  else:
    n = int(round(duration_s * clip.fps))
  times = np.arange(n) * clip.dt * factor
  qpos, qvel = sample(clip, times)
  if not clip.loop:
    qvel = np.where((times > (clip.num_frames - 1) * clip.dt)[:, None], 0.0, qvel)
  loop = clip.loop and duration_s is None
  return clip.replace(qpos=qpos, qvel=qvel * factor, speed=clip.speed * factor, loop=loop)


def with_derived_velocity(clip: MotionClip) -> MotionClip:
  """qvel replaced by central differences of qpos, so the two agree exactly as `check_clip` measures them."""
  return clip.replace(qvel=finite_difference_velocity(clip.qpos, clip.fps, clip.loop))


def tile(clip: MotionClip, min_frames: int = WINDOW) -> MotionClip:
  """Repeats a looping clip whole until it has at least min_frames; a non-looping short clip is an error."""
  if clip.num_frames >= min_frames:
    return clip
  if not clip.loop:
    raise fail(f"clip '{clip.name}'", "qpos", f"{clip.num_frames} frames and loop=False",
               f">= {min_frames} frames (one window), or loop=True so it can be tiled")
  reps = -(-min_frames // clip.num_frames)
  return clip.replace(qpos=np.tile(clip.qpos, (reps, 1)), qvel=np.tile(clip.qvel, (reps, 1)))


def hold_ends(clip: MotionClip, min_frames: int = WINDOW) -> MotionClip:
  """Pads a short clip to min_frames by holding its first and last frames (half before, half after), at rest."""
  missing = max(0, min_frames - clip.num_frames)
  before, after = missing // 2, missing - missing // 2
  qpos = np.concatenate([np.repeat(clip.qpos[:1], before, 0), clip.qpos, np.repeat(clip.qpos[-1:], after, 0)])
  return with_derived_velocity(clip.replace(qpos=qpos, qvel=np.zeros_like(qpos), loop=False))


def mirror_extend(clip: MotionClip, min_frames: int = WINDOW) -> MotionClip:
  """Plays the clip forward then backward (a palindrome, which loops without a jump), tiled to min_frames."""
  qpos = np.concatenate([clip.qpos, clip.qpos[-2:0:-1]])
  return tile(with_derived_velocity(clip.replace(qpos=qpos, qvel=np.zeros_like(qpos), loop=True)), min_frames)


EXTEND_MODES = {"tile": tile, "hold": hold_ends, "mirror": mirror_extend}


def short_clip_error(clip: MotionClip, min_frames: int, source: str | None = None):
  """The rule for clips under one window, with each way through named (API argument and CLI flag)."""
  return fail(source or f"clip '{clip.name}'", "qpos",
              f"{clip.num_frames} frames at {clip.fps:g} fps ({clip.num_frames / clip.fps:.2f} s), loop={clip.loop}",
              f">= {min_frames} frames (one PAE window). A looping clip is tiled (extend='tile'); otherwise choose "
              "extend='hold' (CLI --extend hold: hold the first and last frames), extend='mirror' (--extend mirror: "
              "play it forward then backward, as a loop), or, if the clip really loops, loop=True (--loop) so that "
              "it is tiled")


def extend(clip: MotionClip, mode: str | None, min_frames: int = WINDOW) -> MotionClip:
  """A clip of at least min_frames: unchanged if long enough, else extended by `mode` (None: tile loops only)."""
  if clip.num_frames >= min_frames:
    return clip
  if mode is None:
    if not clip.loop:
      raise short_clip_error(clip, min_frames)
    mode = "tile"
  if mode not in EXTEND_MODES:
    raise fail(f"clip '{clip.name}'", "extend", repr(mode), f"one of {sorted(EXTEND_MODES)}")
  if mode == "tile" and not clip.loop:
    raise fail(f"clip '{clip.name}'", "extend", "'tile' for a clip with loop=False (tiling it would jump at each "
               "seam)", "extend='hold' or 'mirror', or loop=True (--loop) if the clip really loops")
  return EXTEND_MODES[mode](clip, min_frames)


def fit_speed(clip: MotionClip, margin: float = 1.0) -> MotionClip:
  """Slows the clip just enough that every joint stays within `margin` x its servo speed limit (no-op if it does).

  qvel is derived from the slowed qpos, so the result passes `check_clip`'s consistency test; the factor actually
  applied is `result.speed / clip.speed` (whole frames per loop can make it a little slower than the report's).
  """
  out = clip
  for _ in range(5):  # interpolation between frames can add a hair of speed; re-check and nudge.
    factor = speed_report(out).fit_factor * min(margin, 1.0)
    if factor >= 1.0:
      return out
    if out.speed / clip.speed * factor < MIN_SPEED_FACTOR:
      raise fail(f"clip '{clip.name}'", "qvel", f"joint speeds {1 / factor:.1f}x the servo limits",
                 f"a clip that fits after slowing by at most {1 / MIN_SPEED_FACTOR:g}x: check the units (degrees "
                 "read as radians?) and the frame rate given")
    out = with_derived_velocity(change_speed(out, factor * (1.0 - 1e-3)))
  return out


def prepare(clip: MotionClip, fps: float | None = None, min_frames: int = WINDOW, fix_speed: bool = False,
            extend_mode: str | None = None) -> MotionClip:
  """The import pipeline: refuse frame-rate jitter, resample to fps (default the robot's; qvel derived from the
  resampled qpos), optionally slow to fit the servos, then extend a short clip (see `extend`)."""
  fps = clip.robot.motion_fps if fps is None else fps
  oscillation = oscillation_report(clip)
  if oscillation:
    raise fail(f"clip '{clip.name}'", "qpos", oscillation, "smooth motion")
  span = clip.duration_s / (speed_report(clip).fit_factor if fix_speed else 1.0)
  if span > MAX_DURATION_S:
    raise fail(f"clip '{clip.name}'", "qpos", f"{span:.0f} s of motion after import",
               f"at most {MAX_DURATION_S:g} s per clip: cut the recording into shorter clips")
  if not np.isclose(clip.fps, fps):
    clip = with_derived_velocity(resample(clip, fps))
  if fix_speed:
    clip = fit_speed(clip)
  return extend(clip, extend_mode, min_frames)
