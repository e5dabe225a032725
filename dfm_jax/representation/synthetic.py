"""Synthetic dance-like clips with the motion library's interface, for tests and smoke runs without `dfm_jax.motion`.

Each joint is a sum of two harmonics of a base beat plus one non-periodic bump (a 'leg lift'), so the data have both
the periodic structure FLD assumes and the local detail DFM keeps. Not a substitute for the designed dances.
"""

import dataclasses

import numpy as np

from dfm_jax import robot

SPEEDS = (0.5, 0.75, 1.0, 1.25, 1.5)  # DFM, Motion Design (same as dfm_jax.motion.SPEEDS).


@dataclasses.dataclass(frozen=True)
class SyntheticClip:
  """Duck-typed MotionClip for synthetic data (the synthetic dances here, the tiny task's sines in learning.tiny),
  without MotionClip's limit and speed checks."""
  name: str
  qpos: np.ndarray  # [T, 14] rad
  qvel: np.ndarray  # [T, 14] rad/s
  loop: bool = True
  speed: float = 1.0
  fps: float = robot.MOTION_FPS
  joint_names: tuple[str, ...] = robot.JOINT_NAMES


def synthetic_clip(index: int, speed: float = 1.0, num_frames: int = 600, fps: float = robot.MOTION_FPS,
                   name: str | None = None) -> SyntheticClip:
  """Dance `index` played at `speed`: beat (0.5 + 0.25·(index % 4)) Hz × speed; looping for even index."""
  rng = np.random.default_rng(index)
  t = np.arange(num_frames) / fps
  loop = index % 2 == 0
  duration = num_frames / fps
  beat = 0.5 + 0.25 * (index % 4)
  if loop:  # Whole cycles in the clip, so the wrap-around is seamless.
    beat = max(1, round(beat * speed * duration)) / duration
  else:
    beat = beat * speed
  amp = rng.uniform(0.05, 0.4, (2, robot.NUM_JOINTS))
  phase = rng.uniform(0, 2 * np.pi, (2, robot.NUM_JOINTS))
  arg = 2 * np.pi * beat * t[:, None]
  qpos = robot.HOME_QPOS + amp[0] * np.sin(arg + phase[0]) + amp[1] * np.sin(2 * arg + phase[1])
  if not loop:  # A one-off lift of the rear-right leg joints, centred in the clip.
    bump = np.exp(-0.5 * ((t - duration / 2) / (0.3 / speed)) ** 2)
    qpos[:, 9:12] += 0.5 * bump[:, None]
  qvel = np.gradient(qpos, 1.0 / fps, axis=0)
  return SyntheticClip(name=name or f"synthetic_{index:02d}", joint_names=robot.JOINT_NAMES, fps=fps,
                       qpos=qpos.astype(np.float64), qvel=qvel, loop=loop, speed=float(speed))


class SyntheticLibrary:
  """Drop-in for `dfm_jax.motion.library` (dance_names, build_clip, all_clips) over `num_dances` synthetic dances."""

  def __init__(self, num_dances: int = 4, num_frames: int = 600):
    self.num_dances = num_dances
    self.num_frames = num_frames
    names = [f"synthetic_{i:02d}" for i in range(num_dances)]
    if num_dances > 1:
      names[1] = "synthetic_rear_leg_lift"  # Non-looping (odd index), has the rear-leg bump.
    self._names = tuple(names)

  def dance_names(self) -> tuple[str, ...]:
    return self._names

  def build_clip(self, name: str, speed: float = 1.0) -> SyntheticClip:
    if name not in self._names:
      raise KeyError(f"SyntheticLibrary: unknown dance {name!r}; known: {self._names}")
    return synthetic_clip(self._names.index(name), speed, self.num_frames, name=name)

  def all_clips(self, speeds=SPEEDS) -> list[SyntheticClip]:
    return [self.build_clip(n, s) for n in self._names for s in speeds]
