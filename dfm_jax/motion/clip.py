"""The motion clip type and its checks against the robot (joint limits, servo speeds, velocity consistency).

A clip is what every later stage consumes: joint positions and velocities at a fixed frame rate, in its robot's
joint order (`clip.robot`, a `dfm_jax.robots.RobotSpec`; aibo unless given). Construction validates everything that
would silently break training (shapes, NaN, names, joint limits); servo speed limits are *reported*, not enforced,
because imported motion may need slowing first (`speed_report`, `fit_speed` in `processing.py`).
"""

import dataclasses

import numpy as np

from dfm_jax import robots

# DFM, Motion Design: each dance is augmented to five frequency variations.
SPEEDS = (0.5, 0.75, 1.0, 1.25, 1.5)
# DFM Table I: window length H = 100 frames at dt = 0.01 s; an imported clip shorter than this cannot be encoded.
WINDOW = 100
# Angles within this of a limit still count as inside it (float round-off from resampling).
LIMIT_TOL_RAD = 1e-6


class MotionError(ValueError):
  """Bad motion data: the message names the source (file or object), the field, what was found and expected."""


def fail(source: str, field: str, found: str, expected: str) -> MotionError:
  """Builds the one error shape used across the package."""
  return MotionError(f"{source}: field '{field}': found {found}; expected {expected}")


@dataclasses.dataclass(frozen=True)
class MotionClip:
  """A reference motion at a fixed frame rate.

  Attributes:
    name: dance or file name.
    joint_names: must equal `robot.joint_names` (the loaders reorder permuted columns for you).
    fps: frames per second (the pipeline uses `robot.motion_fps` = 100).
    qpos: [T, J] joint positions in rad, inside the robot's joint limits.
    qvel: [T, J] joint velocities in rad/s, consistent with qpos (analytic or finite differences).
    loop: True if the frame after the last one is the first one again, i.e. the clip can be played end to end
      repeatedly without a jump (tiling and wrap-around sampling rely on it).
    speed: playback-speed factor relative to the authored dance (1.0 = as designed; 1.5 = 1.5x faster).
    robot: the robot the clip is for: its joint names, limits and servo speeds are what the clip is checked against.
  """

  name: str
  joint_names: tuple[str, ...]
  fps: float
  qpos: np.ndarray
  qvel: np.ndarray
  loop: bool = False
  speed: float = 1.0
  robot: robots.RobotSpec = dataclasses.field(default_factory=robots.load_robot, repr=False, compare=False)

  def __post_init__(self):
    object.__setattr__(self, "joint_names", tuple(str(n) for n in self.joint_names))
    object.__setattr__(self, "fps", float(self.fps))
    object.__setattr__(self, "speed", float(self.speed))
    object.__setattr__(self, "loop", bool(self.loop))
    for field in ("qpos", "qvel"):
      arr = np.array(getattr(self, field), dtype=np.float64)  # a private copy, so the frozen clip cannot change.
      arr.setflags(write=False)
      object.__setattr__(self, field, arr)
    validate(self, source=f"MotionClip '{self.name}'")

  @property
  def num_frames(self) -> int:
    return int(self.qpos.shape[0])

  @property
  def duration_s(self) -> float:
    return self.num_frames / self.fps

  @property
  def dt(self) -> float:
    return 1.0 / self.fps

  def replace(self, **changes) -> "MotionClip":
    return dataclasses.replace(self, **changes)


def validate(clip: MotionClip, source: str) -> None:
  """Raises MotionError for anything a later stage cannot use; see `MotionClip` for the contract."""
  if not isinstance(clip.name, str) or not clip.name:
    raise fail(source, "name", repr(clip.name), "a non-empty string")
  spec = clip.robot
  if not isinstance(spec, robots.RobotSpec):
    raise fail(source, "robot", repr(spec), "a dfm_jax.robots.RobotSpec, e.g. robots.load_robot('aibo')")
  check_joint_names(clip.joint_names, source, spec)
  if not np.isfinite(clip.fps) or clip.fps <= 0:
    raise fail(source, "fps", repr(clip.fps), "a positive frame rate in Hz, e.g. 100")
  if not np.isfinite(clip.speed) or clip.speed <= 0:
    raise fail(source, "speed", repr(clip.speed), "a positive speed factor, e.g. 1.0")
  for field in ("qpos", "qvel"):
    arr = getattr(clip, field)
    if arr.ndim != 2 or arr.shape[1] != spec.num_joints or arr.shape[0] < 2:
      raise fail(source, field, f"shape {arr.shape}", f"[frames >= 2, {spec.num_joints}] (frames x joints)")
    bad = ~np.isfinite(arr)
    if bad.any():
      frame, joint = np.argwhere(bad)[0]
      raise fail(source, field, f"{bad.sum()} non-finite values (first at frame {frame}, joint "
                 f"{spec.joint_names[joint]})", "finite numbers")
  if clip.qvel.shape != clip.qpos.shape:
    raise fail(source, "qvel", f"shape {clip.qvel.shape}", f"the shape of qpos {clip.qpos.shape}")
  problems = position_violations(clip.qpos, spec)
  if problems:
    raise fail(source, "qpos", "; ".join(problems[:3]) + (" ..." if len(problems) > 3 else ""),
               f"angles inside the joint ranges of robots/{spec.name}/robot.json")


def check_joint_names(names, source: str, spec: robots.RobotSpec | None = None) -> None:
  spec = spec or robots.load_robot()
  names = tuple(names)
  if names == spec.joint_names:
    return
  missing = [n for n in spec.joint_names if n not in names]
  unknown = [n for n in names if n not in spec.joint_names]
  if missing or unknown or len(names) != len(set(names)):
    raise fail(source, "joint_names", f"missing {missing}, unknown {unknown}, {len(names)} names",
               f"the {spec.num_joints} {spec.name} joints {list(spec.joint_names)}")
  raise fail(source, "joint_names", f"order {list(names)}", f"{spec.name} order {list(spec.joint_names)} "
             "(load through dfm_jax.motion.io, which reorders columns)")


def position_violations(qpos: np.ndarray, spec: robots.RobotSpec | None = None) -> list[str]:
  """One line per joint whose angle leaves its range (of `spec`, default aibo), with the worst value and the frame."""
  spec = spec or robots.load_robot()
  out = []
  for j, name in enumerate(spec.joint_names):
    lo, hi = spec.joint_lower[j] - LIMIT_TOL_RAD, spec.joint_upper[j] + LIMIT_TOL_RAD
    col = qpos[:, j]
    if col.min() < lo or col.max() > hi:
      frame = int(np.argmax(np.maximum(lo - col, col - hi)))
      out.append(f"{name} = {col[frame]:.3f} rad at frame {frame} outside [{spec.joint_lower[j]:.3f}, "
                 f"{spec.joint_upper[j]:.3f}]")
  return out


@dataclasses.dataclass(frozen=True)
class SpeedReport:
  """Peak joint speed (as a servo sees it) relative to the servo limits. `fit_factor` < 1 is the slow-down that
  makes the clip fit."""

  peak_speed: np.ndarray  # [J] rad/s, max of |qvel| and the frame-to-frame speed per joint.
  ratio: np.ndarray  # [J] peak_speed / the robot's joint_speed_limit.
  worst_joint: str
  max_ratio: float
  fit_factor: float  # min(1, 1 / max_ratio): multiply the clip's speed by this to respect every servo limit.
  robot: robots.RobotSpec = dataclasses.field(default_factory=robots.load_robot, repr=False, compare=False)

  @property
  def ok(self) -> bool:
    return self.max_ratio <= 1.0 + 1e-9

  def describe(self) -> str:
    names, limits = self.robot.joint_names, self.robot.joint_speed_limit
    j = names.index(self.worst_joint)
    if self.ok:
      return (f"joint speeds OK: peak {self.max_ratio:.0%} of the limit ({self.worst_joint} "
              f"{self.peak_speed[j]:.2f} of {limits[j]:.2f} rad/s)")
    over = [f"{n} {s:.2f} rad/s > {lim:.2f} (+{r - 1:.0%})" for n, s, lim, r in
            zip(names, self.peak_speed, limits, self.ratio) if r > 1.0]
    return (f"joint speeds exceed the servo limits: {', '.join(over)}; playing it at speed factor "
            f"{self.fit_factor:.3f} (i.e. {1 / self.fit_factor:.3f}x slower) would fit")


def step_speed(qpos: np.ndarray, fps: float, loop: bool) -> np.ndarray:
  """|q[t+1] - q[t]| * fps [T-1 or T, J]: the speed a servo needs to reach each frame from the one before, at the
  clip's own rate. Unlike central differences, it sees a frame-to-frame zigzag (whose central difference is 0)."""
  q = np.concatenate([qpos, qpos[:1]]) if loop else qpos
  return np.abs(np.diff(q, axis=0)) * fps


def speed_report(clip: MotionClip) -> SpeedReport:
  """Peak speed per joint: the larger of |qvel| and the frame-to-frame speed (`step_speed`) a servo would need."""
  spec = clip.robot
  peak = np.maximum(np.abs(clip.qvel).max(axis=0), step_speed(clip.qpos, clip.fps, clip.loop).max(axis=0))
  ratio = peak / spec.joint_speed_limit
  worst = int(np.argmax(ratio))
  max_ratio = float(ratio[worst])
  return SpeedReport(peak, ratio, spec.joint_names[worst], max_ratio, min(1.0, 1.0 / max(max_ratio, 1e-12)), spec)


def finite_difference_velocity(qpos: np.ndarray, fps: float, loop: bool) -> np.ndarray:
  """Central differences (one-sided at the ends unless the clip loops), in rad/s."""
  if loop:
    return (np.roll(qpos, -1, axis=0) - np.roll(qpos, 1, axis=0)) * (fps / 2.0)
  return np.gradient(qpos, 1.0 / fps, axis=0)


def velocity_mismatch(clip: MotionClip) -> float:
  """Largest |qvel - finite difference of qpos| over the inner frames, in rad/s."""
  fd = finite_difference_velocity(clip.qpos, clip.fps, clip.loop)
  inner = slice(None) if clip.loop else slice(1, -1)
  return float(np.abs(clip.qvel[inner] - fd[inner]).max())


# A zigzag counts when a joint reverses direction on 2 frames in a row (3 alternating steps), each step moving at
# least this fraction of the joint's servo limit: smooth motion needs many frames to reverse once.
ZIGZAG_MIN_SPEED_FRACTION = 0.1


def oscillation_report(clip: MotionClip) -> str | None:
  """Frame-rate oscillation (the second difference flips sign every frame), or None if there is none.

  Such jitter is not a speed problem that slowing fixes; it comes from noise or a broken export.
  """
  q = np.concatenate([clip.qpos, clip.qpos[:1]]) if clip.loop else clip.qpos
  d = np.diff(q, axis=0)  # [S, J] per-frame steps.
  if d.shape[0] < 3:
    return None
  moving = np.abs(d) * clip.fps > ZIGZAG_MIN_SPEED_FRACTION * clip.robot.joint_speed_limit
  flips = (d[1:] * d[:-1] < 0) & moving[1:] & moving[:-1]  # [S-1, J] reversal at frame i+1.
  zigzag = flips[1:] & flips[:-1]  # two reversals in a row: a reversal at frame i+1 and i+2.
  if not zigzag.any():
    return None
  frames, joints = np.nonzero(zigzag)
  names = sorted({clip.robot.joint_names[j] for j in joints}, key=clip.robot.joint_names.index)
  first, last = int(frames.min()) + 1, int(frames.max()) + 2
  return (f"frame-rate oscillation: {', '.join(names)} reverse direction every frame at {len(set(frames))} frames "
          f"between frames {first} and {last} (the second difference flips sign each frame); slowing does not fix "
          "it: smooth the clip (e.g. a low-pass filter) or check the export")


def velocity_consistent(clip: MotionClip) -> bool:
  """qvel agrees with central differences of qpos to 5% of their peak plus 0.05 rad/s (the check's tolerance)."""
  fd_peak = float(np.abs(finite_difference_velocity(clip.qpos, clip.fps, clip.loop)).max())
  return velocity_mismatch(clip) <= 0.05 * fd_peak + 0.05


def check_clip(clip: MotionClip, min_frames: int = WINDOW) -> list[str]:
  """Everything the robot pipeline would object to; an empty list means the clip is usable as is."""
  problems = []
  if not np.isclose(clip.fps, clip.robot.motion_fps):
    problems.append(f"fps is {clip.fps:g}; the pipeline runs at {clip.robot.motion_fps:g} (resample it)")
  if clip.num_frames < min_frames:
    problems.append(f"{clip.num_frames} frames; at least one window of {min_frames} is needed")
  report = speed_report(clip)
  if not report.ok:
    problems.append(report.describe())
  oscillation = oscillation_report(clip)
  if oscillation:
    problems.append(oscillation)
  if not velocity_consistent(clip):
    problems.append(f"qvel disagrees with finite differences of qpos by up to {velocity_mismatch(clip):.3f} rad/s")
  if clip.loop:
    jump = np.abs(clip.qpos[0] - clip.qpos[-1]).max()
    step = np.abs(np.diff(clip.qpos, axis=0)).max()
    if jump > 3.0 * step + 1e-6:
      problems.append(f"loop=True but the last frame is {jump:.3f} rad away from the first (largest step "
                      f"inside the clip {step:.3f})")
  return problems
