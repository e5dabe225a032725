"""Precomputed references for all clips and frames, so the env step only indexes (the encoder would cost ~11 ms per
control step at 8192 envs on an H100, far more than the physics).

- `q_ref`, `qvel_ref` [N, T, J]: the designer's clip (start state and the evaluation target); J joints (aibo 14).
- `q_star` [N, T, J] and latents [N, T, c]: DFM's fresh encoding of the H-frame window ending at each frame and
  its reconstruction (last decoded frame); for DeepMimic q* = q_ref and there are no latents (c = 0).
- FLD holds theta from the episode's first window and advances the phase by f dt. That reference depends on the
  start frame, so it is precomputed on a grid of start frames (`fld_starts`, stride `fld_start_stride`) for every
  step of an episode: `fld_q_star` [N, S, L, J], `fld_latents0` [N, S, c] (decoding in the step instead costs one
  decoder pass per env and step, ~the encoder's cost; the table costs N*S*L*J floats, 143 MB for 170 clips,
  stride 20, L = 501).
"""

import types
from typing import Any, Optional, Sequence

import flax.struct
import jax
import jax.numpy as jnp
import numpy as np

from dfm_jax.learning.config import DanceEnvConfig


@flax.struct.dataclass
class ReferenceTable:
  """Reference data for N clips of T frames (see module docstring for each field's meaning)."""
  q_ref: jax.Array  # [N, T, J]
  qvel_ref: jax.Array  # [N, T, J]
  q_star: jax.Array  # [N, T, J]
  phase: jax.Array  # [N, T, c], cycles in [-0.5, 0.5)
  frequency: jax.Array  # [N, T, c], Hz
  amplitude: jax.Array  # [N, T, c]
  offset: jax.Array  # [N, T, c]
  loop: jax.Array  # [N] bool
  fld_starts: jax.Array  # [S] int32 start frames (S = 0 unless conditioning == "fld")
  fld_q_star: jax.Array  # [N, S, L, J]
  fld_latents0: jax.Array  # [N, S, 4, c]: phase, frequency, amplitude, offset at the start frame

  @property
  def num_clips(self) -> int:
    return int(self.q_ref.shape[0])

  @property
  def num_frames(self) -> int:
    return int(self.q_ref.shape[1])

  @property
  def channels(self) -> int:
    return int(self.phase.shape[-1])


def frame_index(table: ReferenceTable, clip: jax.Array, t: jax.Array) -> jax.Array:
  """Frame of clip `clip` at time index t: wraps for looping clips, holds the last frame otherwise."""
  n = table.num_frames
  return jnp.where(table.loop[clip], jnp.mod(t, n), jnp.minimum(t, n - 1))


def _default_representation() -> Any:
  from dfm_jax import representation  # pylint: disable=import-outside-toplevel
  return representation


def _check_clips(clips: Sequence[Any], config: DanceEnvConfig) -> int:
  if not clips:
    raise ValueError("build_reference_table: found 0 clips; expected at least one MotionClip")
  lengths = {int(c.qpos.shape[0]) for c in clips}
  if len(lengths) != 1:
    raise ValueError(f"build_reference_table: clips have frame counts {sorted(lengths)}; expected one length "
                     "(the table stacks clips)")
  joints = config.spec.num_joints
  for c in clips:
    if c.qpos.shape[1:] != (joints,) or c.qvel.shape != c.qpos.shape:
      raise ValueError(f"clip '{c.name}': qpos {c.qpos.shape}, qvel {c.qvel.shape}; expected [T, {joints}] each "
                       f"(robot '{config.robot}')")
  return lengths.pop()


def build_reference_table(clips: Sequence[Any], config: DanceEnvConfig, model: Optional[Any] = None,
                          rep: Optional[types.ModuleType] = None) -> ReferenceTable:
  """Stacks clips and precomputes q* and latents for `config.conditioning`.

  Args:
    clips: MotionClips (name, qpos [T, J], qvel [T, J], loop) of equal length T, J the joints of config.robot.
    config: the env config (conditioning, episode length, FLD start stride, ctrl_dt).
    model: a `rep.PAEModel`; required for "dfm" and "fld".
    rep: the representation API (`encode_clip`, `reconstruct`, `propagate`); defaults to `dfm_jax.representation`.
  """
  num_frames = _check_clips(clips, config)
  joints = config.spec.num_joints
  q_ref = jnp.asarray(np.stack([c.qpos for c in clips]), jnp.float32)
  qvel_ref = jnp.asarray(np.stack([c.qvel for c in clips]), jnp.float32)
  loop = jnp.asarray([bool(c.loop) for c in clips])
  n = len(clips)
  if config.conditioning == "deepmimic":
    empty = jnp.zeros((n, num_frames, 0), jnp.float32)
    return ReferenceTable(q_ref, qvel_ref, q_ref, empty, empty, empty, empty, loop,
                          jnp.zeros((0,), jnp.int32), jnp.zeros((n, 0, 1, joints)), jnp.zeros((n, 0, 4, 0)))
  if model is None:
    raise ValueError(f"build_reference_table: conditioning '{config.conditioning}' needs a PAE model; found None")
  rep = rep or _default_representation()
  lat, q_star = _encode_all(clips, model, rep)
  fld_starts = jnp.zeros((0,), jnp.int32)
  fld_q_star = jnp.zeros((n, 0, 1, joints))
  c = lat.phase.shape[-1]
  fld_latents0 = jnp.zeros((n, 0, 4, c))
  if config.conditioning == "fld":
    fld_starts = jnp.arange(0, num_frames, config.fld_start_stride, dtype=jnp.int32)
    fld_q_star, fld_latents0 = _fld_tables(lat, fld_starts, config.episode_length + 1, config.ctrl_dt, model, rep)
  return ReferenceTable(q_ref, qvel_ref, q_star, lat.phase, lat.frequency, lat.amplitude, lat.offset, loop,
                        fld_starts, fld_q_star, fld_latents0)


def _encode_all(clips, model, rep):
  """DFM: fresh encoding of the window ending at each frame, and q* = its reconstruction (last decoded frame)."""
  lats, q_stars = [], []
  for c in clips:
    lat = rep.encode_clip(model, jnp.asarray(c.qpos, jnp.float32), bool(c.loop))
    lats.append(lat)
    q_stars.append(rep.reconstruct(model, lat))
  lat = jax.tree.map(lambda *x: jnp.stack(x).astype(jnp.float32), *lats)
  return lat, jnp.stack(q_stars).astype(jnp.float32)


def _fld_tables(lat, starts, length, dt, model, rep):
  """FLD: for each clip and start frame, theta held and phase advanced (rep.propagate), decoded for `length` steps."""
  propagate = jax.vmap(lambda latents0: rep.propagate(latents0, length, dt))
  q_stars, lat0s = [], []
  for i in range(lat.phase.shape[0]):
    lat0 = jax.tree.map(lambda x: x[i][starts], lat)  # [S, c] each
    rolled = jax.tree.map(lambda x: x.reshape((-1,) + x.shape[2:]), propagate(lat0))  # [S * L, c]
    q_stars.append(jnp.asarray(rep.reconstruct(model, rolled)).reshape(len(starts), length, -1))  # [S, L, 14]
    lat0s.append(jnp.stack([lat0.phase, lat0.frequency, lat0.amplitude, lat0.offset], axis=1))
  return jnp.stack(q_stars).astype(jnp.float32), jnp.stack(lat0s).astype(jnp.float32)


def fld_latents_at(latents0: jax.Array, k: jax.Array, dt: float) -> tuple[jax.Array, ...]:
  """FLD latents k control steps after the start: phase0 + f k dt wrapped to [-0.5, 0.5), theta held (Eq. 1)."""
  phase0, freq, amp, off = latents0[0], latents0[1], latents0[2], latents0[3]
  phase = jnp.mod(phase0 + freq * k * dt + 0.5, 1.0) - 0.5
  return phase, freq, amp, off
