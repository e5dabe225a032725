"""Encoding whole clips: DFM's fresh sliding-window encoding and FLD's encode-once-and-propagate (Eq. 1-2)."""

import functools

import jax
import jax.numpy as jnp
import numpy as np

from dfm_jax.representation import pae
from dfm_jax.representation.types import Latents, PAEModel

# Windows per jitted call in encode_clip / reconstruct; bounds memory for long clips.
_CHUNK = 4096


def check_clip(qpos: np.ndarray, window: int, state_dim: int, name: str = "qpos") -> np.ndarray:
  """Returns qpos as float32 [T, d] or raises naming what is wrong (shape, length < H, non-finite frames)."""
  qpos = np.asarray(qpos, np.float32)
  if qpos.ndim != 2 or qpos.shape[1] != state_dim:
    raise ValueError(f"{name}: expected joint positions [T, {state_dim}] in rad, got shape {qpos.shape}")
  if qpos.shape[0] < window:
    raise ValueError(f"{name}: clip has {qpos.shape[0]} frames, shorter than the window H={window}; "
                     "the PAE needs at least one full window")
  bad = np.flatnonzero(~np.isfinite(qpos).all(axis=1))
  if bad.size:
    raise ValueError(f"{name}: {bad.size} frames hold NaN/inf (first at frame {bad[0]}); expected finite rad")
  return qpos


def window_indices(num_frames: int, window: int, loop: bool, extra: int = 0) -> np.ndarray:
  """[T, H + extra] frame indices of the window ending at each frame t (plus `extra` frames after it).

  Before the first full window a looping clip wraps around to its end and a non-looping clip repeats frame 0;
  past the end a looping clip wraps and a non-looping one repeats its last frame.
  """
  idx = np.arange(num_frames)[:, None] - (window - 1) + np.arange(window + extra)[None, :]
  return np.mod(idx, num_frames) if loop else np.clip(idx, 0, num_frames - 1)


def clip_windows(qpos: np.ndarray, window: int, loop: bool) -> np.ndarray:
  """[T, H, d] window ending at each frame (see `window_indices`)."""
  return qpos[window_indices(qpos.shape[0], window, loop)]


@jax.jit
def _encode_jit(model: PAEModel, windows: jax.Array) -> Latents:
  return pae.encode(model, windows)


@jax.jit
def _decode_jit(model: PAEModel, latents: Latents) -> jax.Array:
  return pae.decode(model, latents)


@jax.jit
def _reconstruct_jit(model: PAEModel, latents: Latents) -> jax.Array:
  return pae.decode(model, latents)[..., -1, :]


def _chunked(fn, model: PAEModel, tree, length: int):
  model = model.network_only()
  parts = [fn(model, jax.tree.map(lambda x: x[s:s + _CHUNK], tree)) for s in range(0, length, _CHUNK)]
  return jax.tree.map(lambda *xs: jnp.concatenate(xs, axis=0), *parts)


def encode_clip(model: PAEModel, qpos: np.ndarray, loop: bool) -> Latents:
  """Latents [T, c]: at each frame t the encoding of the latest H frames ending at t (DFM's fresh encoding)."""
  cfg = model.config
  qpos = check_clip(qpos, cfg.window, cfg.state_dim)
  windows = jnp.asarray(clip_windows(qpos, cfg.window, loop))
  return _chunked(_encode_jit, model, windows, windows.shape[0])


def reconstruct(model: PAEModel, latents: Latents) -> jax.Array:
  """q* [T, d] in rad: the last frame of each decoded window (the RL imitation target)."""
  if latents.phase.ndim != 2:
    raise ValueError(f"reconstruct: latents must be [T, c], got {latents.phase.shape}")
  return _chunked(_reconstruct_jit, model, latents, latents.phase.shape[0])


@functools.partial(jax.jit, static_argnames=("num_steps",))
def propagate(latents0: Latents, num_steps: int, dt: float) -> Latents:
  """Latents [num_steps, c] from latents0 [c] by Eq. 1-2: θ held, φ_j = wrap(φ_0 + j·f·dt), j = 0..num_steps-1."""
  steps = jnp.arange(num_steps, dtype=jnp.float32)[:, None]
  phase = pae.wrap_phase(latents0.phase[None, :] + steps * latents0.frequency[None, :] * dt)
  hold = lambda v: jnp.broadcast_to(v[None, :], phase.shape)
  return Latents(phase=phase, frequency=hold(latents0.frequency), amplitude=hold(latents0.amplitude),
                 offset=hold(latents0.offset))


def fld_reconstruct_clip(model: PAEModel, qpos: np.ndarray) -> tuple[np.ndarray, Latents]:
  """FLD's reconstruction of a whole clip: encode the first full window once, then propagate (Eq. 1-2).

  As FLD's `scripts/fld/evaluate.py`: frames 0..H-1 are the decoded first window, each later frame t is the last
  frame of the window decoded from the latents propagated t-H+1 steps. Returns (q [T, d], latents [T, c]); the
  latents of frames before H-1 repeat those of the first window.
  """
  cfg = model.config
  qpos = check_clip(qpos, cfg.window, cfg.state_dim)
  first = _encode_jit(model.network_only(), jnp.asarray(qpos[None, :cfg.window]))[0]
  rolled = propagate(first, qpos.shape[0] - cfg.window + 1, cfg.dt)
  head = np.asarray(_decode_jit(model.network_only(), first))[:-1]  # frames 0..H-2
  tail = np.asarray(reconstruct(model, rolled))  # frames H-1..T-1
  pad = jax.tree.map(lambda v: jnp.broadcast_to(v[:1], (cfg.window - 1,) + v.shape[1:]), rolled)
  latents = jax.tree.map(lambda a, b: jnp.concatenate([a, b], axis=0), pad, rolled)
  return np.concatenate([head, tail], axis=0), latents


def dfm_reconstruct_clip(model: PAEModel, qpos: np.ndarray, loop: bool) -> tuple[np.ndarray, Latents]:
  """DFM's reconstruction of a whole clip: fresh encoding at every frame, last decoded frame. (q [T, d], latents)."""
  latents = encode_clip(model, qpos, loop)
  return np.asarray(reconstruct(model, latents)), latents
