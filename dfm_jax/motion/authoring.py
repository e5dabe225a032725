"""Keyframe authoring in the style of animation tools: key poses at times, splines and easing, holds, accents,
left/right mirroring and additive layers (e.g. a head layer over a body layer).

Conventions (chosen for designers, who think in degrees and in offsets from a neutral stance):
- A pose is a partial dict {joint name: angle in DEGREES} giving the OFFSET from `robot.HOME_QPOS`;
  joints not named stay at home (offset 0). Clips, by contrast, are absolute and in radians.
- A `Key(t, pose, ease, hold)` says: reach `pose` at time `t` (s), arriving the way `ease` says, then stay
  there for `hold` s. Eases: 'smooth' (monotone cubic spline through the key: flows on, never overshoots),
  'ease' (ease-in-out: starts and stops at rest), 'accent' (a snap: fast attack that peaks a quarter of the
  way in, long settle; starts and stops at rest).
- Every track is cyclic: its keys lie in [0, period) and the motion after the last key runs back to the first
  key, arriving the way the FIRST key's `ease` says. So any sampling time wraps without a jump.
- Velocities are the analytic derivative of the spline, so qvel is exactly consistent with qpos.
- Layers add: a dance's offset is the sum of its tracks' offsets; each track's period must divide the cycle.
"""

import dataclasses
from collections.abc import Mapping, Sequence

import numpy as np

from dfm_jax import robot
from dfm_jax.motion.clip import MotionClip, MotionError, fail

EASES = ("smooth", "ease", "accent")
PERIODICITY_TAGS = ("periodic", "mixed", "aperiodic")
Pose = Mapping[str, float]


def pose_vector(pose: Pose, source: str = "pose") -> np.ndarray:
  """Partial {joint: degrees offset} -> [J] radians offset; unknown joint names raise MotionError."""
  out = np.zeros(robot.NUM_JOINTS)
  for name, deg in pose.items():
    if name not in robot.JOINT_NAMES:
      raise fail(source, "pose", f"unknown joint {name!r}", f"one of {list(robot.JOINT_NAMES)}")
    out[robot.JOINT_NAMES.index(name)] = np.deg2rad(float(deg))
  return out


def combine(*poses: Pose, **joints: float) -> dict[str, float]:
  """Sums partial poses (offsets add), then adds explicit joint offsets: combine(tuck('RL', 20), head_pitch=10)."""
  out: dict[str, float] = {}
  for p in poses + (joints,):
    for name, deg in p.items():
      out[name] = out.get(name, 0.0) + float(deg)
  return out


def mirror_pose(pose: Pose) -> dict[str, float]:
  """Left/right mirror of a pose, through robot.MIRROR_PERMUTATION and MIRROR_SIGN."""
  vec = pose_vector(pose)
  mirrored = vec[robot.MIRROR_PERMUTATION] * robot.MIRROR_SIGN
  names = {robot.JOINT_NAMES[i] for i, src in enumerate(robot.MIRROR_PERMUTATION) if robot.JOINT_NAMES[src] in pose}
  return {n: float(np.rad2deg(mirrored[robot.JOINT_NAMES.index(n)])) for n in robot.JOINT_NAMES if n in names}


def mirror_qpos(q: np.ndarray) -> np.ndarray:
  """Mirrors absolute joint arrays [..., J] (valid because HOME_QPOS and the limits are left/right symmetric)."""
  return np.asarray(q)[..., robot.MIRROR_PERMUTATION] * robot.MIRROR_SIGN


def mirror_clip(clip: MotionClip, name: str | None = None) -> MotionClip:
  return clip.replace(name=name or f"{clip.name}_mirrored", qpos=mirror_qpos(clip.qpos), qvel=mirror_qpos(clip.qvel))


@dataclasses.dataclass(frozen=True)
class Key:
  t: float  # seconds from the start of the track's period.
  pose: Pose  # offsets from HOME_QPOS in degrees, partial.
  ease: str = "smooth"  # how the motion arrives here: 'smooth' | 'ease' | 'accent'.
  hold: float = 0.0  # seconds to stay at the pose after arriving.


def keys(*rows) -> tuple[Key, ...]:
  """Table rows (t, pose[, ease[, hold]]) -> Keys, so a dance reads as a list of tuples."""
  return tuple(Key(*row) for row in rows)


def _accent_shape(u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
  # f'(u) = 20 u (1 - u)^3: zero speed at both ends, peak at u = 1/4 (a snap that settles); f(1) = 1.
  f = 20.0 * (u**2 / 2 - u**3 + 0.75 * u**4 - u**5 / 5)
  return f, 20.0 * u * (1 - u) ** 3


@dataclasses.dataclass(frozen=True)
class KeyTrack:
  """A cyclic keyframe spline over all joints. Build with `KeyTrack(keys(...), period)`."""

  keys: tuple[Key, ...]
  period: float
  name: str = "track"

  def __post_init__(self):
    src = f"KeyTrack '{self.name}'"
    if not self.keys:
      raise fail(src, "keys", "no keys", "at least one Key")
    times = [k.t for k in self.keys]
    ends = [k.t + k.hold for k in self.keys]
    if times[0] != 0.0:
      raise fail(src, "keys[0].t", repr(times[0]), "0.0 (a track starts with a key)")
    for i in range(1, len(times)):
      if times[i] <= ends[i - 1] + 1e-9:
        raise fail(src, f"keys[{i}].t", f"{times[i]} (previous key ends at {ends[i - 1]})", "strictly later times")
    if not self.period > ends[-1] + 1e-9:
      raise fail(src, "period", repr(self.period), f"> last key end {ends[-1]} (the wrap segment needs time)")
    for i, k in enumerate(self.keys):
      if k.ease not in EASES:
        raise fail(src, f"keys[{i}].ease", repr(k.ease), f"one of {EASES}")
      if k.hold < 0:
        raise fail(src, f"keys[{i}].hold", repr(k.hold), ">= 0")
      pose_vector(k.pose, f"{src} keys[{i}]")
    object.__setattr__(self, "_knots", self._build_knots())

  def _build_knots(self):
    """Expands holds into knot pairs, appends the wrap knot, and picks each knot's tangent."""
    t, y, shape = [], [], []  # shape[i]: how segment i -> i+1 is drawn ('smooth', 'ease', 'accent', 'hold').
    for k in self.keys:
      t.append(k.t), y.append(pose_vector(k.pose))
      shape.append(k.ease)  # placeholder for the arrival shape; re-indexed below.
      if k.hold > 0:
        t.append(k.t + k.hold), y.append(pose_vector(k.pose)), shape.append("hold")
    # shape so far says how knot i was arrived at; segment i -> i+1 arrives at knot i+1 (wrap: knot 0).
    seg = shape[1:] + [shape[0]]
    t.append(self.period), y.append(y[0])
    t, y = np.array(t), np.array(y)
    h = np.diff(t)
    slope = np.diff(y, axis=0) / h[:, None]
    n_seg = len(seg)
    m = np.zeros_like(y)
    for i in range(n_seg + 1):
      before, after = (i - 1) % n_seg, i % n_seg
      if seg[before] != "smooth" or seg[after] != "smooth":
        continue  # a knot next to an ease, accent or hold is passed at rest, which keeps the velocity continuous.
      d0, d1, h0, h1 = slope[before], slope[after], h[before], h[after]
      w0, w1 = 2 * h1 + h0, h1 + 2 * h0
      same = d0 * d1 > 0  # monotone (Fritsch-Butland) tangents: zero at extrema, so no overshoot past a key.
      m[i] = np.where(same, (w0 + w1) / (w0 / np.where(same, d0, 1) + w1 / np.where(same, d1, 1)), 0.0)
    m[-1] = m[0]
    return t, y, m, tuple(seg)

  def evaluate(self, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Offsets [T, J] (rad) and their time derivative [T, J] (rad/s) at times tau (s), wrapped into the period."""
    t, y, m, seg = self._knots
    tau = np.mod(np.asarray(tau, dtype=np.float64), self.period)
    i = np.clip(np.searchsorted(t, tau, side="right") - 1, 0, len(seg) - 1)
    h = (t[i + 1] - t[i])[:, None]
    u = ((tau - t[i])[:, None]) / h
    y0, y1, m0, m1 = y[i], y[i + 1], m[i] * h, m[i + 1] * h  # tangents per unit u.
    h00, h10, h01, h11 = 2 * u**3 - 3 * u**2 + 1, u**3 - 2 * u**2 + u, -2 * u**3 + 3 * u**2, u**3 - u**2
    d00, d10, d01, d11 = 6 * u**2 - 6 * u, 3 * u**2 - 4 * u + 1, -6 * u**2 + 6 * u, 3 * u**2 - 2 * u
    q = h00 * y0 + h10 * m0 + h01 * y1 + h11 * m1
    dq = (d00 * y0 + d10 * m0 + d01 * y1 + d11 * m1) / h
    is_accent = np.array([s == "accent" for s in seg])[i]
    if is_accent.any():
      f, df = _accent_shape(u)
      q = np.where(is_accent[:, None], y0 + (y1 - y0) * f, q)
      dq = np.where(is_accent[:, None], (y1 - y0) * df / h, dq)
    return q, dq

  def key_times(self) -> np.ndarray:
    return self._knots[0][:-1]

  def mirrored(self) -> "KeyTrack":
    return KeyTrack(tuple(dataclasses.replace(k, pose=mirror_pose(k.pose)) for k in self.keys), self.period,
                    f"{self.name}_mirrored")

  def retimed(self, factor: float) -> "KeyTrack":
    """The same track with every time (keys, holds, period) multiplied by factor (> 1 is slower)."""
    return KeyTrack(tuple(dataclasses.replace(k, t=k.t * factor, hold=k.hold * factor) for k in self.keys),
                    self.period * factor, self.name)


@dataclasses.dataclass(frozen=True)
class Dance:
  """A named dance: additive layers of cyclic tracks; the whole dance repeats every `cycle_s` seconds."""

  name: str
  tag: str  # 'periodic' | 'mixed' | 'aperiodic' (DFM's point: FLD over-smooths the non-periodic parts).
  description: str
  layers: tuple[KeyTrack, ...]
  cycle_s: float = 0.0  # 0: the longest layer period.

  def __post_init__(self):
    src = f"Dance '{self.name}'"
    if self.tag not in PERIODICITY_TAGS:
      raise fail(src, "tag", repr(self.tag), f"one of {PERIODICITY_TAGS}")
    if not self.layers:
      raise fail(src, "layers", "none", "at least one KeyTrack")
    cycle = self.cycle_s or max(layer.period for layer in self.layers)
    object.__setattr__(self, "cycle_s", float(cycle))
    for layer in self.layers:
      ratio = cycle / layer.period
      if abs(ratio - round(ratio)) > 1e-6:
        raise fail(src, f"layer '{layer.name}' period", repr(layer.period), f"a divisor of the cycle {cycle} s")

  def evaluate(self, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Absolute qpos [T, J] (rad) and d qpos / d tau [T, J] at dance times tau (s)."""
    tau = np.asarray(tau, dtype=np.float64)
    q = np.broadcast_to(robot.HOME_QPOS, (tau.shape[0], robot.NUM_JOINTS)).copy()
    dq = np.zeros_like(q)
    for layer in self.layers:
      lq, ldq = layer.evaluate(tau)
      q += lq
      dq += ldq
    return q, dq

  def to_clip(self, speed: float = 1.0, duration_s: float = 6.0, fps: float = robot.MOTION_FPS) -> MotionClip:
    """Plays the dance `speed` times faster: frame k shows dance time k / fps * speed, wrapped at the cycle."""
    if not speed > 0:
      raise fail(f"Dance '{self.name}'", "speed", repr(speed), "a positive factor")
    n = int(round(duration_s * fps))
    q, dq = self.evaluate(np.arange(n) / fps * speed)
    cycles = n / fps * speed / self.cycle_s
    seamless = abs(cycles - round(cycles)) < 1e-9 and round(cycles) >= 1
    return MotionClip(name=self.name, joint_names=robot.JOINT_NAMES, fps=fps, qpos=q, qvel=dq * speed,
                      loop=seamless, speed=speed)

  def mirrored(self, name: str, description: str) -> "Dance":
    return Dance(name, self.tag, description, tuple(layer.mirrored() for layer in self.layers), self.cycle_s)


def layer(body: KeyTrack, *overlays: KeyTrack) -> tuple[KeyTrack, ...]:
  """Stacks additive overlays (typically a head track) on a body track; reads better than a bare tuple."""
  return (body,) + overlays


def limit_report(dance: Dance, speeds: Sequence[float], fps: float = robot.MOTION_FPS) -> list[str]:
  """Joint- and speed-limit problems of a dance at each playback speed (empty: it fits the robot everywhere)."""
  from dfm_jax.motion.clip import position_violations, speed_report  # local: avoid widening the module's API.
  out = []
  for s in speeds:
    try:
      clip = dance.to_clip(speed=s, duration_s=dance.cycle_s / s + 1.0 / fps, fps=fps)
    except MotionError as e:
      out.append(f"{dance.name} @ {s}x: {e}")
      continue
    out += [f"{dance.name} @ {s}x: {p}" for p in position_violations(clip.qpos)]
    rep = speed_report(clip)
    if not rep.ok:
      out.append(f"{dance.name} @ {s}x: {rep.describe()}")
  return out
