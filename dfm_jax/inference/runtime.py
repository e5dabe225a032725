"""The 100 Hz dance controller (DFM, Hardware Inference): sensors in, joint position targets out, NumPy only.

Each `step` (one control period, `ctrl_dt` = 10 ms):
1. checks the reading (NaN, shapes, a stale IMU) and updates the gravity estimate (gyro + accelerometer fusion,
   `imu.GravityFilter`);
2. advances the dance timeline by speed * dt and appends the pose there to the window of the last H played
   frames, so the fresh encoding follows the tempo (speed may change at any time, within [0.5, 1.5]);
3. encodes the window (PAE, `numpy_pae.NumpyPAE`); during a switch it also encodes the previous dance's window
   and blends the two latents (Eq. 4 as corrected in `representation/latent_blend.py`, alpha 0 -> 1 over 0.5 s);
4. decodes q* (the last decoded frame), builds the Table II observation, runs the policy MLP and returns
   clip(q* + action_scale * action, joint limits) (action_mode 'residual'; 'home' uses the robot's home pose instead of q*),
   exactly as `dfm_jax.learning.env.DanceEnv.step` (both through `dfm_jax.policy_io`).
The robot (joint order and count J, feet, limits, servo speeds) is the bundle's (`ControllerBundle.spec`); the
sizes below are aibo's.
Bad input never raises inside `step`. Joint readings that are not finite, outside the joint limits plus a margin,
faster than `joint_speed_factor` times the servo speed, or bit-identical for `frozen_steps` steps while dancing, a
policy output that is not finite, or an IMU that is NaN, beyond its full scale, stale, or stamped with a time that is
not a number or goes backwards for longer than `imu_timeout_s`, hold the last safe targets (mode 'safe_hold'); paw
readings outside [0, 1] count as no contact; commands out of range are clamped and unknown or unplayable dances are
refused. `status.faults` lists what happened this step; each new fault is logged once.

Example loop (a robot's 100 Hz control thread):

    from dfm_jax.inference import bundle, runtime
    controller = runtime.DanceController(bundle.load_bundle())  # the committed export (aibo's)
    controller.play("head_bob", speed=1.0)
    while running:
      r = robot.read()  # joint q, qd [14] in robot.JOINT_NAMES order, paw switches [4], accel, gyro [3]
      targets = controller.step(runtime.SensorReading(r.q, r.qd, r.paws, r.accel, r.gyro, imu_stamp=r.imu_time))
      robot.send_position_targets(targets)
      if controller.status.faults: log(controller.status.faults)
      if beat_changed: controller.set_speed(new_tempo / base_tempo)
      if user_asked: controller.play("side_sway")  # blends over 0.5 s
"""

import dataclasses
import logging
import time
from typing import Optional

import numpy as np

from dfm_jax import policy_io, robot, robots
from dfm_jax.inference.bundle import ControllerBundle, DanceTrack
from dfm_jax.inference.imu import GravityFilter, GravityFilterConfig
from dfm_jax.motion.clip import MotionClip
from dfm_jax.motion.processing import sample

LOG = logging.getLogger(__name__)
TRANSITION_S = 0.5  # DFM Hardware Inference: "set to 0.5 seconds" (= representation.latent_blend.TRANSITION_S).


@dataclasses.dataclass(frozen=True)
class RuntimeConfig:
  """Command ranges and fault handling. Speed range: the paper's augmentation speeds 0.5..1.5 (Motion Design)."""
  speed_range: tuple[float, float] = (0.5, 1.5)
  yaw_rate_limit: float = 1.0  # rad/s, dfm_jax choice (in-place turning while dancing, Fig. 8 of the paper).
  gaze_pitch_range: tuple[float, float] = (float(robot.JOINT_LOWER[12]), float(robot.JOINT_UPPER[12]))
  gaze_yaw_range: tuple[float, float] = (float(robot.JOINT_LOWER[13]), float(robot.JOINT_UPPER[13]))
  imu_stale_s: float = 0.03  # An IMU stamp unchanged this long is stale (3 control periods).
  imu_timeout_s: float = 0.2  # Bad/stale IMU this long: hold the safe pose until it recovers.
  transition_s: float = TRANSITION_S
  gravity_filter: GravityFilterConfig = GravityFilterConfig()  # aibo's; another robot's: `for_robot`.
  # Plausibility of a reading (dfm_jax choices): beyond these it is a sensor or bus fault, not the robot's state.
  joint_margin_rad: float = 0.1  # A joint reads at most this far outside its limit (hard stops, calibration).
  joint_speed_factor: float = 3.0  # |qd| at most this times the servo's no-load speed (the robot's joint_speed_limit).
  gyro_limit: float = 35.0  # rad/s, a +-2000 deg/s IMU's full scale.
  accel_limit: float = 16.0 * 9.81  # m/s^2, a +-16 g accelerometer's full scale.
  frozen_steps: int = 100  # Joint readings bit-identical this many steps (1 s) while dancing: the sensor is dead.

  @classmethod
  def for_robot(cls, spec: robots.RobotSpec) -> "RuntimeConfig":
    """The defaults with the robot's own gravity filter (robot.json `imu_filter`)."""
    return cls(gravity_filter=GravityFilterConfig.for_robot(spec))


@dataclasses.dataclass
class SensorReading:
  """One 100 Hz sample. imu_stamp: the IMU's own sample time in s (None: trust that it is fresh)."""
  q: np.ndarray  # [J] rad, in the bundle robot's joint_names order (aibo: 14)
  qd: np.ndarray  # [J] rad/s
  foot_contact: np.ndarray  # [F] binary foot switches in the robot's feet order (aibo: 4 paws)
  accel: np.ndarray  # [3] m/s^2, specific force in the IMU frame (+g up at rest)
  gyro: np.ndarray  # [3] rad/s in the IMU frame
  imu_stamp: Optional[float] = None


@dataclasses.dataclass
class Command:
  """What the controller was asked to do (yaw rate and gaze are kept for command-taking policies; the dance-only
  policy ignores them)."""
  dance: Optional[str] = None
  speed: float = 1.0
  yaw_rate: float = 0.0  # rad/s
  gaze_pitch: float = 0.0  # rad
  gaze_yaw: float = 0.0  # rad


@dataclasses.dataclass
class ControllerStatus:
  mode: str = "idle"  # 'idle' (no dance: HOME_QPOS), 'dancing', 'transition', 'safe_hold'
  faults: tuple[str, ...] = ()
  dance: Optional[str] = None
  speed: float = 1.0
  alpha: float = 1.0  # Transition progress (1 when not switching).
  tau: float = 0.0  # Dance time of the current dance, s.
  steps: int = 0
  step_ms: float = 0.0


@dataclasses.dataclass(frozen=True)
class CommandResult:
  accepted: bool
  message: str = ""


def blend_latents(a: tuple, b: tuple, alpha: float) -> tuple:
  """NumPy twin of `representation.latent_blend.blend` (phase on the shorter arc, theta linear); tests check they
  agree. The jax version costs ~0.3 ms per call on a CPU, a sixth of the step budget."""
  wrap = lambda p: np.mod(p + 0.5, 1.0) - 0.5
  phase = wrap(a[0] + alpha * wrap(b[0] - a[0]))
  return (phase,) + tuple((1.0 - alpha) * x + alpha * y for x, y in zip(a[1:], b[1:]))


def build_observation(q, qd, last_action, foot_contact, gravity, latents) -> np.ndarray:
  """Table II observation (89 dims for c = 8) of a 'dfm' dance policy from named pieces, through policy_io as the
  env builds it; latents: (phase, frequency, amplitude, offset), each [c]."""
  return policy_io.observation(q, qd, last_action, foot_contact, gravity,
                               policy_io.latent_features(*latents)).astype(np.float32)


class _Playback:
  """A dance being played: its timeline tau (s of dance time) and the window of the last H played poses."""

  def __init__(self, track: DanceTrack, window: int, dt: float, speed: float, tau: float = 0.0,
               spec: Optional[robots.RobotSpec] = None):
    self.track = track
    spec = spec or robots.load_robot()
    self.clip = MotionClip(name=track.name, joint_names=spec.joint_names, fps=spec.motion_fps,
                           qpos=track.qpos, qvel=track.qvel, loop=track.loop, speed=1.0, robot=spec)
    self.dt = dt
    self.tau = float(tau)
    # As training (representation.window_indices): before the start a looping dance wraps, others hold frame 0.
    taus = self.tau - speed * dt * np.arange(window - 1, -1, -1)
    self.window = sample(self.clip, taus)[0].astype(np.float32)

  def advance(self, speed: float) -> None:
    self.tau += speed * self.dt
    self.window = np.roll(self.window, -1, axis=0)
    self.window[-1] = sample(self.clip, np.array([self.tau]))[0][0]


def _number(value) -> float:
  """A command's argument as a float; NaN where it is not a number at all (None, a string, a list)."""
  try:
    return float(value)
  except (TypeError, ValueError, OverflowError):
    return float("nan")


def _finite(x, size: int) -> Optional[np.ndarray]:
  """`x` as a finite float64 vector of `size`, or None (missing, wrong shape, not numbers, NaN or inf)."""
  if x is None:
    return None
  try:
    x = np.asarray(x, np.float64).reshape(size)
  except (TypeError, ValueError, OverflowError):
    return None
  return x if np.all(np.isfinite(x)) else None


def _within(x: Optional[np.ndarray], lo, hi) -> Optional[np.ndarray]:
  """`x` if every entry is in [lo, hi], else None."""
  return x if x is not None and np.all(x >= lo) and np.all(x <= hi) else None


class DanceController:
  """See the module docstring. Not thread-safe: call commands and `step` from the control thread."""

  def __init__(self, bundle: ControllerBundle, config: Optional[RuntimeConfig] = None):
    """config: None takes `RuntimeConfig.for_robot` of the bundle's robot; a given one is used as it is."""
    self.bundle = bundle
    self.spec = bundle.spec
    self.config = config = RuntimeConfig.for_robot(self.spec) if config is None else config
    h = bundle.header
    self.dt = float(h["ctrl_dt"])
    self.action_mode = h["action_mode"]
    self.residual = self.action_mode == "residual"
    env_config = h.get("env_config", {})
    self.joint_action_scale = policy_io.joint_action_scale(float(h["action_scale"]),
                                                           float(env_config.get("head_action_gain", 1.0)), self.spec)
    self.home = np.asarray(h["home_qpos"], np.float32)
    self.lower = np.asarray(h["joint_lower"], np.float32)
    self.upper = np.asarray(h["joint_upper"], np.float32)
    self._tracks = {d.name: d for d in bundle.dances}
    self._q_lo = self.lower - config.joint_margin_rad
    self._q_hi = self.upper + config.joint_margin_rad
    self._qd_max = config.joint_speed_factor * self.spec.joint_speed_limit
    self.gravity = GravityFilter(self.dt, config.gravity_filter)
    self.reset()

  # --- Commands (return CommandResult; never raise).
  def play(self, name: str, speed: Optional[float] = None, start_s: float = 0.0) -> CommandResult:
    """Starts `name` at its beginning (or `start_s` s of dance time into it); if a dance is playing, blends from it
    over `transition_s`."""
    if not isinstance(name, str) or name not in self._tracks:
      msg = f"unknown dance {name!r}; known: {', '.join(self._tracks)}"
      self._raise_fault("unknown_dance", msg)
      return CommandResult(False, msg)
    start = _number(start_s)
    if not np.isfinite(start):
      msg = f"dance {name!r}: start_s {start_s!r} is not a finite number of seconds"
      self._raise_fault("start_s_invalid", msg)
      return CommandResult(False, msg)
    result = self.set_speed(self.command.speed if speed is None else speed)
    try:
      new = _Playback(self._tracks[name], self.bundle.pae.window, self.dt, self.command.speed, tau=start,
                      spec=self.spec)
    except (ValueError, TypeError) as e:  # A track that is not a valid clip (NaN, out of limits): keep playing.
      msg = f"dance {name!r} cannot be played: {e}"
      self._raise_fault("dance_invalid", msg)
      return CommandResult(False, msg)
    self._previous = self._current
    self._since_switch = 0.0
    self._current = new
    self.command.dance = name
    return CommandResult(True, result.message)

  switch = play

  def set_speed(self, speed: float) -> CommandResult:
    lo, hi = self.config.speed_range
    value, msg = self._clamp("speed", speed, lo, hi, self.command.speed)
    self.command.speed = value
    return CommandResult(not msg, msg)

  def set_yaw_rate(self, yaw_rate: float) -> CommandResult:
    lim = self.config.yaw_rate_limit
    self.command.yaw_rate, msg = self._clamp("yaw_rate", yaw_rate, -lim, lim, self.command.yaw_rate)
    return CommandResult(not msg, msg)

  def set_gaze(self, pitch: float, yaw: float) -> CommandResult:
    self.command.gaze_pitch, m1 = self._clamp("gaze_pitch", pitch, *self.config.gaze_pitch_range,
                                              self.command.gaze_pitch)
    self.command.gaze_yaw, m2 = self._clamp("gaze_yaw", yaw, *self.config.gaze_yaw_range, self.command.gaze_yaw)
    msg = "; ".join(m for m in (m1, m2) if m)
    return CommandResult(not msg, msg)

  def stop(self) -> None:
    """Back to idle (HOME_QPOS targets)."""
    self._current = self._previous = None
    self.command.dance = None

  def reset(self) -> None:
    self.command = Command()
    self.status = ControllerStatus()
    self._current: Optional[_Playback] = None
    self._previous: Optional[_Playback] = None
    self._since_switch = 0.0
    self._last_action = np.zeros(self.spec.num_joints, np.float32)
    self._hold = self.home.copy()
    self._pending: list[str] = []
    self._active_faults: set[str] = set()
    self._imu_bad_s = 0.0
    self._imu_last_stamp: Optional[float] = None
    self._imu_same_s = 0.0
    self._q_previous: Optional[bytes] = None
    self._q_same_steps = 0
    self.gravity.reset()
    self.latents: Optional[tuple] = None
    self.q_star: Optional[np.ndarray] = None
    self.observation: Optional[np.ndarray] = None  # The last observation the policy saw (for logs and checks).

  # --- The control step.
  def step(self, reading: SensorReading) -> np.ndarray:
    """Joint position targets [J] (rad, within joint limits) for the next control period."""
    t0 = time.perf_counter()
    faults: list[str] = list(self._pending)
    self._pending = []
    try:
      targets, mode = self._step(reading, faults)
    except Exception as e:  # pylint: disable=broad-except  # The loop must not die; hold and report.
      fault = f"internal_error:{type(e).__name__}"
      if fault not in self._active_faults:  # The traceback once when it starts, not at 100 Hz.
        LOG.exception("controller step failed")
      faults.append(fault)
      targets, mode = self._hold.copy(), "safe_hold"
    self._report(faults)
    cur = self._current
    self.status = ControllerStatus(mode=mode, faults=tuple(faults), dance=self.command.dance,
                                   speed=self.command.speed, alpha=self._alpha(), tau=cur.tau if cur else 0.0,
                                   steps=self.status.steps + 1, step_ms=(time.perf_counter() - t0) * 1e3)
    return targets

  def _step(self, reading: SensorReading, faults: list[str]) -> tuple[np.ndarray, str]:
    joints, feet = self.spec.num_joints, len(self.spec.feet)
    q, qd = _finite(getattr(reading, "q", None), joints), _finite(getattr(reading, "qd", None), joints)
    contact = _finite(getattr(reading, "foot_contact", None), feet)
    imu_ok = self._update_imu(reading, faults)
    if q is None or qd is None:
      faults.append("joint_state_invalid")
    else:
      q, qd = self._check_joints(q, qd, faults)
    if contact is None:
      faults.append("foot_contact_invalid")
      contact = np.zeros(feet)
    elif _within(contact, 0.0, 1.0) is None:
      faults.append("foot_contact_out_of_range")
      contact = np.zeros(feet)
    if q is None or qd is None or not imu_ok:
      return self._hold.copy(), "safe_hold"
    if self._current is None:
      self._hold = self.home.copy()
      return self._hold.copy(), "idle"
    latents, q_star = self._reference()
    obs = build_observation(q, qd, self._last_action, (contact > 0.5).astype(np.float32), self.gravity.gravity,
                            latents)
    action = self.bundle.policy(obs)
    if not np.all(np.isfinite(action)):
      faults.append("policy_output_invalid")
      return self._hold.copy(), "safe_hold"
    targets = policy_io.joint_targets(q_star, action, self.joint_action_scale, self.action_mode,
                                      spec=self.spec).astype(np.float32)
    self._last_action = action
    self._hold = targets
    self.latents, self.q_star, self.observation = latents, q_star, obs
    return targets.copy(), ("transition" if self._previous is not None else "dancing")

  def _reference(self) -> tuple[tuple, np.ndarray]:
    """Advances the timelines, encodes, blends during a switch, decodes q*."""
    pae = self.bundle.pae
    self._current.advance(self.command.speed)
    latents = pae.encode(self._current.window)
    if self._previous is not None:
      self._since_switch += self.dt
      self._previous.advance(self.command.speed)
      alpha = self._alpha()
      latents = blend_latents(pae.encode(self._previous.window), latents, alpha)
      if alpha >= 1.0:
        self._previous = None
    q_star = pae.decode_last(*latents) if self.residual else self.home
    return latents, q_star

  def _alpha(self) -> float:
    if self._previous is None:
      return 1.0
    return float(np.clip(self._since_switch / self.config.transition_s + 1e-9, 0.0, 1.0))

  def _check_joints(self, q: np.ndarray, qd: np.ndarray, faults: list[str]) -> tuple:
    """(q, qd), or None for a reading outside the joint limits plus margin, faster than the servos can turn, or
    bit-identical for `frozen_steps` steps while dancing."""
    same = q.tobytes() == self._q_previous
    self._q_same_steps = self._q_same_steps + 1 if same and self._current is not None else 0
    self._q_previous = q.tobytes()
    if _within(q, self._q_lo, self._q_hi) is None:
      faults.append("joint_position_out_of_range")
      q = None
    elif self._q_same_steps >= self.config.frozen_steps:
      faults.append("joint_state_frozen")
      q = None
    if _within(qd, -self._qd_max, self._qd_max) is None:
      faults.append("joint_velocity_out_of_range")
      qd = None
    return q, qd

  def _imu_stamp(self, reading: SensorReading, faults: list[str]) -> tuple[bool, bool]:
    """(stamp usable, stale). A stamp that is not a finite number or goes backwards makes this sample unusable."""
    raw = getattr(reading, "imu_stamp", None)
    if raw is None:
      return True, False
    try:
      stamp = float(raw)
    except (TypeError, ValueError, OverflowError):
      stamp = float("nan")
    if not np.isfinite(stamp):
      faults.append("imu_stamp_invalid")
      return False, False
    last = self._imu_last_stamp
    self._imu_same_s = self._imu_same_s + self.dt if stamp == last else 0.0
    self._imu_last_stamp = stamp  # After a jump back (an IMU restart) the new clock is the reference.
    if last is not None and stamp < last:
      faults.append("imu_stamp_backwards")
      return False, False
    return True, self._imu_same_s >= self.config.imu_stale_s - 1e-9

  def _update_imu(self, reading: SensorReading, faults: list[str]) -> bool:
    """Filter update; False once the IMU has been unusable for longer than imu_timeout_s."""
    accel, gyro = _finite(getattr(reading, "accel", None), 3), _finite(getattr(reading, "gyro", None), 3)
    if accel is not None and _within(accel, -self.config.accel_limit, self.config.accel_limit) is None:
      faults.append("accel_out_of_range")
      accel = None
    if gyro is not None and _within(gyro, -self.config.gyro_limit, self.config.gyro_limit) is None:
      faults.append("gyro_out_of_range")
      gyro = None
    stamp_ok, stale = self._imu_stamp(reading, faults)
    if stamp_ok and stale:
      faults.append("imu_stale")
    elif stamp_ok and (accel is None or gyro is None) and not {"accel_out_of_range", "gyro_out_of_range"} & set(faults):
      faults.append("imu_invalid")
    if stamp_ok and not stale and accel is not None and gyro is not None:
      self._imu_bad_s = 0.0
      self.gravity.update(accel, gyro)
    else:
      self._imu_bad_s += self.dt
      if stamp_ok and not stale:  # Use whichever half is good; a sample of unknown time is not fused.
        self.gravity.update(accel if accel is not None else np.full(3, np.nan),
                            gyro if gyro is not None else np.full(3, np.nan))
    if self._imu_bad_s > self.config.imu_timeout_s:
      faults.append("imu_timeout")
      return False
    return True

  def _clamp(self, field: str, value, lo: float, hi: float, fallback: float) -> tuple[float, str]:
    v = _number(value)
    if not np.isfinite(v):
      msg = f"{field}: found {value!r}; expected a finite number in [{lo}, {hi}]; kept {fallback}"
      self._raise_fault(f"{field}_invalid", msg)
      return fallback, msg
    if v < lo or v > hi:
      clamped = float(np.clip(v, lo, hi))
      msg = f"{field}: found {v}; expected [{lo}, {hi}]; clamped to {clamped}"
      self._raise_fault(f"{field}_clamped", msg)
      return clamped, msg
    return v, ""

  def _raise_fault(self, fault: str, message: str) -> None:
    LOG.warning("%s", message)
    self._pending.append(fault)

  def _report(self, faults: list[str]) -> None:
    """Logs each fault when it starts (not at 100 Hz while it lasts)."""
    now = set(faults)
    for f in sorted(now - self._active_faults):
      LOG.warning("controller fault: %s", f)
    self._active_faults = now
