"""Small synthetic inputs for tests and `--tiny` runs: sinusoidal clips around the home pose and, while the
representation stage has no `encode_clip`, a shape-compatible stand-in for it (never used for real training)."""

import dataclasses
import types

import jax
import jax.numpy as jnp
import numpy as np

from dfm_jax import robot


@dataclasses.dataclass(frozen=True)
class SyntheticClip:
  """Duck-typed MotionClip: name, qpos [T, 14], qvel [T, 14], loop, speed."""
  name: str
  qpos: np.ndarray
  qvel: np.ndarray
  loop: bool = True
  speed: float = 1.0
  fps: float = robot.MOTION_FPS


def synthetic_clips(num_clips: int = 2, num_frames: int = 200, amplitude: float = 0.15) -> list[SyntheticClip]:
  """Looping clips: home pose plus a sine per joint (clip i at (i + 1) * 0.5 Hz), inside the joint limits."""
  t = np.arange(num_frames) / robot.MOTION_FPS
  clips = []
  for i in range(num_clips):
    freq = num_frames / robot.MOTION_FPS
    freq = max(1, round((i + 1) * 0.5 * freq)) / freq  # whole cycles per clip, so it loops.
    phase = np.linspace(0.0, np.pi, robot.NUM_JOINTS)
    angle = 2 * np.pi * freq * t[:, None] + phase
    qpos = robot.HOME_QPOS + amplitude * np.sin(angle)
    qvel = amplitude * 2 * np.pi * freq * np.cos(angle)
    clips.append(SyntheticClip(f"synthetic_{i}", np.clip(qpos, robot.JOINT_LOWER, robot.JOINT_UPPER), qvel))
  return clips


@jax.tree_util.register_dataclass
@dataclasses.dataclass
class StandinLatents:
  phase: jax.Array
  frequency: jax.Array
  amplitude: jax.Array
  offset: jax.Array


def standin_representation(channels: int = 8) -> types.SimpleNamespace:
  """`encode_clip`, `reconstruct`, `propagate` with the representation API's shapes. Latents: phase from the frame
  index, offset = the first c joints; reconstruct puts the offsets back on the home pose (so q* is a valid pose)."""

  def encode_clip(model, qpos, loop):
    del model, loop
    n = qpos.shape[0]
    phase = jnp.mod(jnp.arange(n)[:, None] / 100.0 + jnp.linspace(0, 0.5, channels) + 0.5, 1.0) - 0.5
    offset = qpos[:, :channels] - jnp.asarray(robot.HOME_QPOS[:channels])
    return StandinLatents(phase, jnp.ones((n, channels)), 0.1 * jnp.ones((n, channels)), offset)

  def reconstruct(model, latents):
    del model
    q = jnp.broadcast_to(jnp.asarray(robot.HOME_QPOS, jnp.float32), latents.offset.shape[:-1] + (14,))
    return q.at[..., :channels].add(latents.offset)

  def propagate(latents0, n, dt):
    steps = jnp.arange(n)[:, None]
    phase = jnp.mod(latents0.phase + latents0.frequency * steps * dt + 0.5, 1.0) - 0.5
    tile = lambda x: jnp.broadcast_to(x, (n,) + x.shape)
    return StandinLatents(phase, tile(latents0.frequency), tile(latents0.amplitude), tile(latents0.offset))

  return types.SimpleNamespace(encode_clip=encode_clip, reconstruct=reconstruct, propagate=propagate)
