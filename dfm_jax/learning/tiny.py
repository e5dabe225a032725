"""The tiny task of `--tiny` runs, benchmarks and tests: sinusoidal clips around the home pose, the ONE tiny PAE and
tiny env (same sizes and values everywhere, so the persistent compilation cache serves the tests and the `--tiny`
runs alike: a jitted env embeds its reference table, so any other clip count, length or PAE is a fresh ~20 s
compile), and a shape-compatible stand-in representation for benchmarks (never used for real training)."""

import dataclasses
import functools
import types
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from dfm_jax import robot
from dfm_jax.representation.synthetic import SyntheticClip  # Duck-typed MotionClip.

# The tiny sizes shared by all tests and `--tiny` runs (see the module docstring for why they must agree).
TINY_NUM_CLIPS = 2
TINY_NUM_FRAMES = 120
TINY_PAE_WINDOW = 16
TINY_PAE_HIDDEN = (8,)
TINY_EPISODE_LENGTH = 20
TINY_FLD_START_STRIDE = 40  # Start grid 0, 40, 80.


def _pose(spec: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
  """(home, lower, upper, motion fps) of a robot spec, or of aibo's module (`robot`) for None."""
  if spec is None:
    return robot.HOME_QPOS, robot.JOINT_LOWER, robot.JOINT_UPPER, robot.MOTION_FPS
  return spec.home_qpos, spec.joint_lower, spec.joint_upper, spec.motion_fps


def synthetic_clips(num_clips: int = 2, num_frames: int = 200, amplitude: float = 0.15,
                    offset: Any = 0.0, spec: Any = None) -> list[SyntheticClip]:
  """Looping clips of robot `spec` (a robots.RobotSpec; None: aibo): home pose + `offset` (scalar or [J]) plus a sine
  per joint (clip i at (i + 1) * 0.5 Hz), inside the joint limits."""
  home, lower, upper, fps = _pose(spec)
  t = np.arange(num_frames) / fps
  clips = []
  for i in range(num_clips):
    freq = num_frames / fps
    freq = max(1, round((i + 1) * 0.5 * freq)) / freq  # whole cycles per clip, so it loops.
    phase = np.linspace(0.0, np.pi, len(home))
    angle = 2 * np.pi * freq * t[:, None] + phase
    qpos = home + np.asarray(offset) + amplitude * np.sin(angle)
    qvel = amplitude * 2 * np.pi * freq * np.cos(angle)
    clips.append(SyntheticClip(f"synthetic_{i}", np.clip(qpos, lower, upper), qvel))
  return clips


def tiny_clips() -> list[SyntheticClip]:
  return synthetic_clips(TINY_NUM_CLIPS, TINY_NUM_FRAMES)


@functools.lru_cache(maxsize=1)
def tiny_pae_model() -> Any:
  """The untrained tiny PAE (`rep.init_model`, key 0) that tests and `--tiny` runs encode with."""
  from dfm_jax import representation as rep  # pylint: disable=import-outside-toplevel
  return rep.init_model(rep.PAEConfig(window=TINY_PAE_WINDOW, hidden=TINY_PAE_HIDDEN), jax.random.key(0))


def tiny_env_config(conditioning: str = "dfm", **changes) -> Any:
  """DanceEnvConfig with the tiny episode length and FLD start grid; `changes` override any field."""
  from dfm_jax.learning.config import DanceEnvConfig  # pylint: disable=import-outside-toplevel
  return DanceEnvConfig(conditioning=conditioning, episode_length=TINY_EPISODE_LENGTH,
                        fld_start_stride=TINY_FLD_START_STRIDE).replace(**changes)


@functools.lru_cache(maxsize=8)
def tiny_env(conditioning: str = "dfm", **changes) -> Any:
  """DanceEnv on `tiny_clips()` (and `tiny_pae_model()` unless DeepMimic); one instance per argument set."""
  from dfm_jax.learning import env as env_lib  # pylint: disable=import-outside-toplevel
  from dfm_jax.learning import reference  # pylint: disable=import-outside-toplevel
  config = tiny_env_config(conditioning, **changes)
  model = None if conditioning == "deepmimic" else tiny_pae_model()
  return env_lib.DanceEnv(config, reference.build_reference_table(tiny_clips(), config, model=model))


@jax.tree_util.register_dataclass
@dataclasses.dataclass
class StandinLatents:
  phase: jax.Array
  frequency: jax.Array
  amplitude: jax.Array
  offset: jax.Array


def standin_representation(channels: int = 8, spec: Any = None) -> types.SimpleNamespace:
  """`encode_clip`, `reconstruct`, `propagate` with the representation API's shapes, for robot `spec` (None: aibo).
  Latents: phase from the frame index, offset = the first c joints; reconstruct puts the offsets back on the home pose
  (so q* is a valid pose)."""
  home = _pose(spec)[0]

  def encode_clip(model, qpos, loop):
    del model, loop
    n = qpos.shape[0]
    phase = jnp.mod(jnp.arange(n)[:, None] / 100.0 + jnp.linspace(0, 0.5, channels) + 0.5, 1.0) - 0.5
    offset = qpos[:, :channels] - jnp.asarray(home[:channels])
    return StandinLatents(phase, jnp.ones((n, channels)), 0.1 * jnp.ones((n, channels)), offset)

  def reconstruct(model, latents):
    del model
    q = jnp.broadcast_to(jnp.asarray(home, jnp.float32), latents.offset.shape[:-1] + (len(home),))
    return q.at[..., :channels].add(latents.offset)

  def propagate(latents0, n, dt):
    steps = jnp.arange(n)[:, None]
    phase = jnp.mod(latents0.phase + latents0.frequency * steps * dt + 0.5, 1.0) - 0.5
    tile = lambda x: jnp.broadcast_to(x, (n,) + x.shape)
    return StandinLatents(phase, tile(latents0.frequency), tile(latents0.amplitude), tile(latents0.offset))

  return types.SimpleNamespace(encode_clip=encode_clip, reconstruct=reconstruct, propagate=propagate)
