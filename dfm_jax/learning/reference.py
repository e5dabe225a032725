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
- Clips may differ in length: each is encoded at its own length T_i, then padded to the longest T as the clip says
  (a loop continues, a non-looping clip holds its last frame), so every padded frame equals what `frame_index` reads
  for it. `length` [N] carries each T_i; `frame_index` wraps and holds at T_i, so the env never leaves a clip's own
  frames, and `valid_mask` [N, T] masks the padding out of metrics.
- A scripted table (`scripted_table`, the transition experiment's) holds one rollout's per-step reference per clip
  and the observation's reference `features` [N, T, F] as given, which the env then reads instead of computing them.
"""

import dataclasses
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
  length: Optional[jax.Array] = None  # [N] int32 frames of each clip before padding (None: all num_frames)
  features: Optional[jax.Array] = None  # [N, T, F] reference features as scripted (None: from q_ref or the latents)

  @property
  def num_clips(self) -> int:
    return int(self.q_ref.shape[0])

  @property
  def num_frames(self) -> int:
    return int(self.q_ref.shape[1])

  @property
  def channels(self) -> int:
    return int(self.phase.shape[-1])


def select_clips(table: ReferenceTable, rows) -> ReferenceTable:
  """The table of clips `rows` (indices into table's clips, repeats allowed): the env draws its clips uniformly, so a
  clip given k rows is drawn k times as often."""
  rows = np.asarray(rows, np.int32)
  per_clip = {f.name: getattr(table, f.name) for f in dataclasses.fields(table) if f.name != "fld_starts"}
  return table.replace(**{k: v[rows] for k, v in per_clip.items() if v is not None})


def clip_length(table: ReferenceTable, clip: jax.Array) -> jax.Array:
  """Frames of clip `clip` before padding."""
  return jnp.int32(table.num_frames) if table.length is None else table.length[clip]


def frame_index(table: ReferenceTable, clip: jax.Array, t: jax.Array) -> jax.Array:
  """Frame of clip `clip` at time index t: wraps for looping clips, holds the last frame otherwise (at the clip's
  own length, so padding is never read)."""
  n = clip_length(table, clip)
  return jnp.where(table.loop[clip], jnp.mod(t, n), jnp.minimum(t, n - 1))


def valid_mask(table: ReferenceTable) -> jax.Array:
  """[N, T] bool: True on a clip's own frames, False on padding."""
  length = jnp.full((table.num_clips,), table.num_frames) if table.length is None else table.length
  return jnp.arange(table.num_frames)[None, :] < length[:, None]


def pad_index(length: int, num_frames: int, loop: bool) -> np.ndarray:
  """Source frame of each of num_frames padded frames: a loop continues, a non-looping clip holds its last frame."""
  t = np.arange(num_frames)
  return np.mod(t, length) if loop else np.minimum(t, length - 1)


def scripted_table(q_star: Any, features: Any, latents: Optional[Any] = None) -> ReferenceTable:
  """A table whose clip p is rollout p's scripted reference, frame k for control step k: the PD targets' q*
  [P, T, J] and the reference features [P, T, F] the policy observes (policy_io.latent_features or
  deepmimic_features, computed by the caller), with the latents [P, T, 4, c] (phase, frequency, amplitude, offset)
  they come from, which size a latent-conditioned observation (None: c = 0, DeepMimic). q_ref is q*, the clips hold
  their last frame and have no velocities, so their rollouts start on a pose of their own (DanceEnv.reset_to).
  The features are taken as given because DeepMimic's clip phase follows the script (the switched clips, the played
  dance time), which no frame of this table gives, and NumPy's sin and cos differ from XLA's in the last bit."""
  q_star = jnp.asarray(q_star, jnp.float32)
  features = jnp.asarray(features, jnp.float32)
  p, t, j = q_star.shape
  lat = jnp.zeros((p, t, 4, 0), jnp.float32) if latents is None else jnp.asarray(latents, jnp.float32)
  if features.shape[:2] != (p, t) or lat.shape[:3] != (p, t, 4):
    raise ValueError(f"scripted_table: q_star {q_star.shape}, features {features.shape}, latents {lat.shape}; "
                     f"expected [{p}, {t}, ...] each and latents [{p}, {t}, 4, c]")
  c = lat.shape[-1]
  return ReferenceTable(q_ref=q_star, qvel_ref=jnp.zeros_like(q_star), q_star=q_star, phase=lat[:, :, 0],
                        frequency=lat[:, :, 1], amplitude=lat[:, :, 2], offset=lat[:, :, 3],
                        loop=jnp.zeros((p,), bool), fld_starts=jnp.zeros((0,), jnp.int32),
                        fld_q_star=jnp.zeros((p, 0, 1, j)), fld_latents0=jnp.zeros((p, 0, 4, c)),
                        length=jnp.full((p,), t, jnp.int32), features=features)


def _default_representation() -> Any:
  from dfm_jax import representation  # pylint: disable=import-outside-toplevel
  return representation


def _check_clips(clips: Sequence[Any], config: DanceEnvConfig) -> int:
  if not clips:
    raise ValueError("build_reference_table: found 0 clips; expected at least one MotionClip")
  joints = config.spec.num_joints
  for c in clips:
    if c.qpos.ndim != 2 or c.qpos.shape[1:] != (joints,) or c.qvel.shape != c.qpos.shape or c.qpos.shape[0] < 1:
      raise ValueError(f"clip '{c.name}': qpos {c.qpos.shape}, qvel {c.qvel.shape}; expected [T, {joints}] each "
                       f"(robot '{config.robot}')")
  return max(int(c.qpos.shape[0]) for c in clips)


def build_reference_table(clips: Sequence[Any], config: DanceEnvConfig, model: Optional[Any] = None,
                          rep: Optional[types.ModuleType] = None) -> ReferenceTable:
  """Stacks clips and precomputes q* and latents for `config.conditioning`.

  Args:
    clips: MotionClips (name, qpos [T_i, J], qvel [T_i, J], loop), J the joints of config.robot, padded to the
      longest (module docstring).
    config: the env config (conditioning, episode length, FLD start stride, ctrl_dt).
    model: a `rep.PAEModel`; required for "dfm" and "fld".
    rep: the representation API (`encode_clip`, `reconstruct`, `propagate`); defaults to `dfm_jax.representation`.
  """
  num_frames = _check_clips(clips, config)
  joints = config.spec.num_joints
  index = [pad_index(int(c.qpos.shape[0]), num_frames, bool(c.loop)) for c in clips]
  pad = lambda arrays: np.stack([np.asarray(a)[i] for a, i in zip(arrays, index)])
  q_ref = jnp.asarray(pad([c.qpos for c in clips]), jnp.float32)
  # A held end frame is at rest; a loop's padding continues with its own velocities.
  qvel_ref = jnp.asarray(np.stack([np.where((np.arange(num_frames) < c.qpos.shape[0])[:, None] | bool(c.loop),
                                            np.asarray(c.qvel)[i], 0.0) for c, i in zip(clips, index)]), jnp.float32)
  loop = jnp.asarray([bool(c.loop) for c in clips])
  length = jnp.asarray([int(c.qpos.shape[0]) for c in clips], jnp.int32)
  n = len(clips)
  if config.conditioning == "deepmimic":
    empty = jnp.zeros((n, num_frames, 0), jnp.float32)
    return ReferenceTable(q_ref, qvel_ref, q_ref, empty, empty, empty, empty, loop,
                          jnp.zeros((0,), jnp.int32), jnp.zeros((n, 0, 1, joints)), jnp.zeros((n, 0, 4, 0)), length)
  if model is None:
    raise ValueError(f"build_reference_table: conditioning '{config.conditioning}' needs a PAE model; found None")
  rep = rep or _default_representation()
  lat, q_star = _encode_all(clips, model, rep, index)
  fld_starts = jnp.zeros((0,), jnp.int32)
  fld_q_star = jnp.zeros((n, 0, 1, joints))
  c = lat.phase.shape[-1]
  fld_latents0 = jnp.zeros((n, 0, 4, c))
  if config.conditioning == "fld":
    fld_starts = jnp.arange(0, num_frames, config.fld_start_stride, dtype=jnp.int32)
    fld_q_star, fld_latents0 = _fld_tables(lat, fld_starts, config.episode_length + 1, config.ctrl_dt, model, rep)
  return ReferenceTable(q_ref, qvel_ref, q_star, lat.phase, lat.frequency, lat.amplitude, lat.offset, loop,
                        fld_starts, fld_q_star, fld_latents0, length)


def _encode_all(clips, model, rep, index):
  """DFM: fresh encoding of the window ending at each frame, and q* = its reconstruction (last decoded frame); each
  clip at its own length, then padded by `index` (see `pad_index`)."""
  lats, q_stars = [], []
  for c, i in zip(clips, index):
    lat = rep.encode_clip(model, jnp.asarray(c.qpos, jnp.float32), bool(c.loop))
    lats.append(jax.tree.map(lambda x: jnp.asarray(x)[i], lat))
    q_stars.append(jnp.asarray(rep.reconstruct(model, lat))[i])
  lat = jax.tree.map(lambda *x: jnp.stack(x).astype(jnp.float32), *lats)
  return lat, jnp.stack(q_stars).astype(jnp.float32)


def _fld_tables(lat, starts, length, dt, model, rep):
  """FLD: for each clip and start frame, theta held and phase advanced (rep.propagate), decoded for `length` steps."""
  propagate = jax.vmap(lambda latents0: rep.propagate(latents0, length, dt))
  q_stars, lat0s = [], []
  for i in range(lat.phase.shape[0]):
    lat0 = jax.tree.map(lambda x: x[i][starts], lat)  # [S, c] each
    rolled = jax.tree.map(lambda x: x.reshape((-1,) + x.shape[2:]), propagate(lat0))  # [S * L, c]
    q_stars.append(jnp.asarray(rep.reconstruct(model, rolled)).reshape(len(starts), length, -1))  # [S, L, J]
    lat0s.append(jnp.stack([lat0.phase, lat0.frequency, lat0.amplitude, lat0.offset], axis=1))
  return jnp.stack(q_stars).astype(jnp.float32), jnp.stack(lat0s).astype(jnp.float32)


def fld_latents_at(latents0: jax.Array, k: jax.Array, dt: float) -> tuple[jax.Array, ...]:
  """FLD latents k control steps after the start: phase0 + f k dt wrapped to [-0.5, 0.5), theta held (Eq. 1)."""
  phase0, freq, amp, off = latents0[0], latents0[1], latents0[2], latents0[3]
  phase = jnp.mod(phase0 + freq * k * dt + 0.5, 1.0) - 0.5
  return phase, freq, amp, off
