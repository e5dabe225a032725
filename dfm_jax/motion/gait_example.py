"""A worked example of a user's own motion set for aibo: animal-like gaits from a simple kinematic model, at an
animal's timing, which is faster than the robot's servos.

    python -m dfm_jax.motion gait-example --out DIR      # writes DIR/<clip>.npz and prints the next commands

Each leg is the MJCF's planar two-link chain (thigh 0.0695 m, shank 0.0654 m front, 0.0677 m rear; front knees bend
backward, rear knees forward). A foot moves in its hip's sagittal plane: in stance it slides back at ground height
at a constant speed; in swing it returns on a minimum-jerk path that meets stance smoothly (C2) at lift-off and
touch-down, lifted by up to `lift`; hip pitch and knee follow in closed form (`leg_ik`). A gait is the legs' phase
offsets (walk: lateral sequence; trot: diagonal pairs; pace: lateral pairs; bound: front pair, then rear pair;
gallop: rotary), plus a trunk bob or pitch, a side sway on the hip rolls and head layers. The six gaits loop, with
strides of 0.45-0.65 s; two one-shots (a pounce, a turn in place to the left) are 0.7 s and end in another pose than
they start, so they do not loop.

The files are what a recording would give: joint_names, fps = 60, qpos (rad), loop; no qvel (derived on import).
The gaits peak at 3.2-3.8x the servo speed limits (robots/aibo/robot.json), so `check --fix-speed` slows each by its
own factor (to loops of 1.6-4.1 s); the one-shots peak at 1.2-1.3x, so even slowed they stay under one 100-frame
window and `--extend` must lengthen them (a one-shot 3x too fast would come out 2.1 s long and need none).
`--extend mirror` (forward then back, as a loop) lets both PAE models train on them; `hold` pads them to exactly one
window, which leaves FLD's N = 100 forecast no room, so `encode` trains FLD without them and says so.
Deterministic: `seed` jitters the gaits' strides, lifts and leg phases and the one-shots' amplitudes by a few percent,
as two recordings of one animal differ (the head's phase is drawn anew); the same seed gives the same files.
"""

import dataclasses
import io as stdio
import os
import pathlib

import numpy as np

from dfm_jax import atomic, robots
from dfm_jax.motion.clip import fail

FPS = 60.0
THIGH = 0.0695
SHANK = {"F": 0.06543, "R": 0.06765}
LEGS = ("FL", "FR", "RL", "RR")
# Hip-to-foot height of the home pose (hip pitch -/+0.5, knee 1.0): the stance foot's ground level in the hip frame.
STANCE_DEPTH = {f: (THIGH + s) * np.cos(0.5) for f, s in SHANK.items()}
CROUCH = 0.012  # Gaits run 1.2 cm lower than home, so that a foot at the end of a stride stays within reach.
ONE_SHOT_S = 0.7


@dataclasses.dataclass(frozen=True)
class Gait:
  """One looping gait; lengths in m, angles in degrees, `phase` the leg's touch-down time as a fraction of the
  period."""

  name: str
  period: float
  duty: float  # fraction of the period a foot is down.
  phase: dict  # {leg: offset in [0, 1)}.
  stride: float = 0.08
  lift: float = 0.035
  bob: float = 0.0  # trunk height oscillation (m) twice per period; `pitch_bob` front and rear in counter-phase.
  pitch_bob: float = 0.0
  sway: float = 0.0  # hip-roll sway (deg) once per period, left and right in counter-phase.
  head_pitch: float = 0.0  # amplitude (deg) at twice the stride frequency.
  head_yaw: float = 0.0  # amplitude (deg) once per period (or per `head_yaw_periods` periods).
  head_yaw_periods: int = 1


GAITS = (
    Gait("walk", 0.65, 0.70, {"RL": 0.0, "FL": 0.25, "RR": 0.5, "FR": 0.75}, stride=0.09, lift=0.035, bob=0.004,
         sway=5.0, head_pitch=6.0),
    Gait("trot", 0.50, 0.55, {"FL": 0.0, "RR": 0.0, "FR": 0.5, "RL": 0.5}, stride=0.10, lift=0.03, bob=0.005),
    Gait("pace", 0.55, 0.50, {"FL": 0.0, "RL": 0.0, "FR": 0.5, "RR": 0.5}, stride=0.11, lift=0.035, sway=8.0,
         head_yaw=10.0),
    Gait("bound", 0.45, 0.40, {"FL": 0.0, "FR": 0.0, "RL": 0.5, "RR": 0.5}, stride=0.10, lift=0.03,
         pitch_bob=0.008, head_pitch=8.0),
    Gait("gallop", 0.45, 0.35, {"RL": 0.0, "RR": 0.1, "FL": 0.5, "FR": 0.6}, stride=0.10, lift=0.03,
         pitch_bob=0.006),
    Gait("trot_look", 0.60, 0.55, {"FL": 0.0, "RR": 0.0, "FR": 0.5, "RL": 0.5}, stride=0.11, lift=0.035,
         bob=0.004, head_yaw=35.0, head_yaw_periods=2, head_pitch=4.0),
)
ONE_SHOTS = ("pounce", "turn_left")


def leg_ik(leg: str, x: np.ndarray, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
  """Hip pitch and knee (rad) that put `leg`'s foot at (x forward, z up) in its hip frame (closed form)."""
  l1, l2 = THIGH, SHANK[leg[0]]
  r = np.hypot(x, z)
  if r.max() > 0.98 * (l1 + l2):  # A clamped, straight leg would kink the path: a model change went too far.
    raise fail("gait_example", f"{leg} foot", f"{r.max():.4f} m from the hip", f"<= {0.98 * (l1 + l2):.4f} m (reach)")
  knee = np.arccos(np.clip((r**2 - l1**2 - l2**2) / (2 * l1 * l2), -1.0, 1.0))
  beta = np.arctan2(l2 * np.sin(knee), l1 + l2 * np.cos(knee))
  aim = np.arctan2(x, -z)
  # Front knees bend backward (the foot lies ahead of the thigh), rear knees forward.
  return (aim - beta if leg[0] == "F" else aim + beta), knee


def _min_jerk(u: np.ndarray) -> np.ndarray:
  """0 -> 1 over u in [0, 1] with zero first and second derivatives at both ends."""
  return u**3 * (10 - 15 * u + 6 * u**2)


def foot_path(p: np.ndarray, duty: float, stride: float, lift: float) -> tuple[np.ndarray, np.ndarray]:
  """Foot (x, height above ground) at gait phases p in [0, 1): stance first (lift-off at p = duty)."""
  stance = p < duty
  x_stance = stride * (0.5 - p / duty)
  u = np.clip((p - duty) / (1 - duty), 0.0, 1.0)
  slope = -stride * (1 - duty) / duty  # the stance speed per unit u of swing.
  # Stance speed carried on, plus a minimum-jerk return: position, speed and acceleration meet stance's at both ends
  # (a kink there reverses a joint within two 60 fps frames, which `check` refuses as frame-rate oscillation).
  x_swing = -stride / 2 + slope * u + (stride - slope) * _min_jerk(u)
  return np.where(stance, x_stance, x_swing), np.where(stance, 0.0, lift * 64 * (u * (1 - u)) ** 3)


def _qpos(spec: robots.RobotSpec, frames: int) -> np.ndarray:
  return np.tile(np.asarray(spec.home_qpos, np.float64), (frames, 1))


def _set(q: np.ndarray, spec: robots.RobotSpec, joint: str, value) -> None:
  q[:, spec.joint_names.index(joint)] = value


def gait_qpos(gait: Gait, rng: np.random.Generator, spec: robots.RobotSpec) -> np.ndarray:
  """[T, J] one loop of `gait` at FPS (`head_yaw_periods` strides), jittered by `rng`."""
  period = round(gait.period * FPS) / FPS  # A whole number of frames per stride keeps the loop seamless.
  n = int(round(period * FPS)) * gait.head_yaw_periods  # A slower look-around sets the loop: strides repeat under it.
  t = np.arange(n) / FPS
  w = 2 * np.pi * t / period
  stride, lift = gait.stride * rng.uniform(0.95, 1.05), gait.lift * rng.uniform(0.95, 1.05)
  q = _qpos(spec, n)
  for leg in LEGS:
    p = np.mod(t / period - gait.phase[leg] + rng.uniform(-0.02, 0.02), 1.0)
    x, h = foot_path(p, gait.duty, stride, lift)
    # The trunk's bob and pitch move the ground relative to the hip: the stance depth changes.
    pitch = gait.pitch_bob * np.cos(w) * (1 if leg[0] == "F" else -1)
    depth = STANCE_DEPTH[leg[0]] - CROUCH + gait.bob * np.cos(2 * w) + pitch
    hip, knee = leg_ik(leg, x, h - depth)
    side = 1 if leg[1] == "L" else -1
    roll = 4.0 + gait.sway * side * np.sin(w) + 3.0 * (h / lift)  # a swing leg abducts a little, for clearance.
    _set(q, spec, f"{leg}_hip_pitch", hip)
    _set(q, spec, f"{leg}_knee", knee)
    _set(q, spec, f"{leg}_hip_roll", np.deg2rad(roll))
  head_phase = rng.uniform(0, 2 * np.pi)
  _set(q, spec, "head_pitch", np.deg2rad(gait.head_pitch * np.sin(2 * w + head_phase)))
  _set(q, spec, "head_yaw", np.deg2rad(gait.head_yaw * np.sin(w / gait.head_yaw_periods)))
  return q


def _ease(t: np.ndarray, t0: float, t1: float) -> np.ndarray:
  """0 before t0, 1 after t1, minimum-jerk in between (starts and stops at rest)."""
  return _min_jerk(np.clip((t - t0) / (t1 - t0), 0.0, 1.0))


def one_shot_qpos(name: str, rng: np.random.Generator, spec: robots.RobotSpec) -> np.ndarray:
  """[T, J] a 0.7 s non-looping clip: 'pounce' (crouch, spring, land) or 'turn_left' (four steps, head leading)."""
  n = int(round(ONE_SHOT_S * FPS))
  t = np.arange(n) / FPS
  q = _qpos(spec, n)
  k = rng.uniform(0.95, 1.05)
  if name == "pounce":
    crouch, spring, land = _ease(t, 0.0, 0.3), _ease(t, 0.25, 0.5), _ease(t, 0.45, 0.7)
    for leg in LEGS:
      front = leg[0] == "F"
      # Crouch lowers the trunk 1.2 cm, the spring stretches the legs 1.2 cm and throws the front feet forward
      # 2 cm; the landing settles into a lower, front-reaching pose than the start.
      drop = k * (0.012 * crouch - 0.024 * spring + (0.02 if front else 0.016) * land)
      x = k * ((0.02 * spring - 0.01 * land) if front else (-0.012 * spring + 0.01 * land))
      hip, knee = leg_ik(leg, x, drop - STANCE_DEPTH[leg[0]])
      _set(q, spec, f"{leg}_hip_pitch", hip)
      _set(q, spec, f"{leg}_knee", knee)
    _set(q, spec, "head_pitch", np.deg2rad(k * (-15 * crouch + 25 * spring - 5 * land)))
  elif name == "turn_left":
    # Each leg steps sideways in turn (hip roll out and back, knee lifted), the head turns first and stays turned.
    for i, leg in enumerate(("FR", "RL", "FL", "RR")):
      t0 = 0.04 + 0.13 * i
      step = np.sin(np.pi * np.clip((t - t0) / 0.25, 0.0, 1.0)) ** 2
      lift = 0.02 * k * step
      hip, knee = leg_ik(leg, np.zeros(n), lift - STANCE_DEPTH[leg[0]])
      _set(q, spec, f"{leg}_hip_pitch", hip)
      _set(q, spec, f"{leg}_knee", knee)
      _set(q, spec, f"{leg}_hip_roll", np.deg2rad(10.0 * k * step))
    _set(q, spec, "head_yaw", np.deg2rad(45.0 * k * _ease(t, 0.0, 0.35)))
    _set(q, spec, "head_pitch", np.deg2rad(-8.0 * _ease(t, 0.1, 0.6)))
  else:
    raise fail("gait_example", "name", repr(name), f"one of {ONE_SHOTS}")
  return q


def example_set(seed: int = 0, robot: str = "aibo") -> dict[str, dict[str, np.ndarray]]:
  """{clip name: .npz fields} of the whole set (see the module docstring); the same seed gives the same arrays."""
  spec = robots.load_robot(robot)
  if spec.name != "aibo":
    raise fail("gait_example", "robot", repr(robot), "'aibo' (the kinematic model is aibo's legs and head)")
  rng = np.random.default_rng(seed)
  out = {}
  lo, hi = np.asarray(spec.joint_lower), np.asarray(spec.joint_upper)
  for name, qpos, loop in ([(g.name, gait_qpos(g, rng, spec), True) for g in GAITS] +
                           [(s, one_shot_qpos(s, rng, spec), False) for s in ONE_SHOTS]):
    bad = np.flatnonzero(((qpos < lo) | (qpos > hi)).any(axis=0))
    if bad.size:  # A change to the kinematic model that leaves the joint ranges is a bug of this module.
      j = int(bad[0])
      raise fail(f"gait_example clip '{name}'", f"qpos[:, {j}] ({spec.joint_names[j]})",
                 f"{qpos[:, j].min():.3f}..{qpos[:, j].max():.3f} rad",
                 f"within {lo[j]:.3f}..{hi[j]:.3f} rad (robots/aibo/robot.json): smaller strides or lifts in GAITS")
    out[name] = {"joint_names": np.array(spec.joint_names, dtype=str), "fps": np.float64(FPS), "qpos": qpos,
                 "loop": np.bool_(loop)}
  return out


def write_example(out: str | os.PathLike, seed: int = 0) -> list[pathlib.Path]:
  """Writes OUT/<name>.npz for every clip of `example_set(seed)`; returns the paths."""
  paths = []
  for name, fields in example_set(seed).items():
    buf = stdio.BytesIO()
    np.savez(buf, **fields)
    paths.append(atomic.write(pathlib.Path(out) / f"{name}.npz", buf.getvalue()))
  return paths
