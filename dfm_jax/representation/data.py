"""Training windows from a clip library: z-score statistics, a device-resident clip bank and (seed, step) sampling."""

import functools
from typing import Protocol, Sequence

import flax.struct
import jax
import jax.numpy as jnp
import numpy as np

from dfm_jax.representation import encoding
from dfm_jax.representation.types import PAEConfig

# Added to the per-joint std as FLD's statistics (`std + 1e-6`), so a constant joint z-scores to 0, not NaN.
STD_EPS = 1e-6


class ClipLike(Protocol):
  """What the representation needs of a `dfm_jax.motion.MotionClip`."""
  name: str
  qpos: np.ndarray  # [T, 14] rad
  loop: bool


@flax.struct.dataclass
class WindowBank:
  """All clips padded to one length, z-scored, on device; window ends t in [0, train_ends[k]) are for training."""
  frames: jax.Array  # [K, T_max, d] z-scored joint positions.
  lengths: jax.Array  # [K] int32 frames per clip.
  loops: jax.Array  # [K] bool.
  train_ends: jax.Array  # [K] int32 number of training window-end positions.


def state_statistics(clips: Sequence[ClipLike], config: PAEConfig) -> tuple[np.ndarray, np.ndarray]:
  """Per-joint mean and std [d] (float32, rad) over all frames of all clips, after checking every clip."""
  frames = np.concatenate([encoding.check_clip(c.qpos, config.window, config.state_dim, f"clip {c.name!r}.qpos")
                           for c in clips], axis=0).astype(np.float64)
  return frames.mean(axis=0).astype(np.float32), (frames.std(axis=0) + STD_EPS).astype(np.float32)


def _held_out(num_frames: int, config: PAEConfig) -> int:
  return int(round(config.val_fraction * num_frames))


def training_ends(num_frames: int, loop: bool, config: PAEConfig) -> int:
  """How many window-end positions of a clip train: a window ending at t needs frames up to t + N; a looping clip
  wraps, a non-looping one must stop at T - 1; the last `val_fraction` are held out."""
  ends = num_frames if loop else num_frames - config.forecast_steps
  return min(ends, num_frames - _held_out(num_frames, config))


def trains(clip: ClipLike, config: PAEConfig) -> bool:
  """Whether `clip` gives `config` at least one training window (one window long, and room for its forecast)."""
  num = clip.qpos.shape[0]
  return num >= config.window and training_ends(num, bool(clip.loop), config) >= 1


def one_shot_frames(config: PAEConfig) -> int:
  """The fewest frames of a non-looping clip that give `config` a training window (a looping one needs a window)."""
  return next(n for n in range(config.window, 100_000) if training_ends(n, False, config) >= 1)


def check_trainable(clips: Sequence[ClipLike], config: PAEConfig, model: str = "the PAE",
                    fix: str = "a longer recording, or the file's loop flag if it loops") -> None:
  """Raises a ValueError naming every clip that is shorter than one window or leaves no training window for
  `config`, and the fix."""
  short = [(c.name, c.qpos.shape[0]) for c in clips if not trains(c, config)]
  if short:
    need = one_shot_frames(config)
    raise ValueError(f"{model}: clips {', '.join(f'{n!r} ({t} frames)' for n, t in short)}: field 'qpos': no "
                     f"training window for H={config.window}, N={config.forecast_steps} forecast steps, "
                     f"val_fraction={config.val_fraction}; expected at least {need} frames for a non-looping clip "
                     f"({config.window} for a looping one): {fix}")


def build_bank(clips: Sequence[ClipLike], config: PAEConfig, mean: np.ndarray, std: np.ndarray) -> WindowBank:
  """Pads and z-scores the clips; the last `val_fraction` of window ends of each clip are left out of training."""
  if not clips:
    raise ValueError("build_bank: no clips given; expected the motion library's clips")
  t_max = max(c.qpos.shape[0] for c in clips)
  frames = np.zeros((len(clips), t_max, config.state_dim), np.float32)
  lengths, loops, train_ends = [], [], []
  for k, clip in enumerate(clips):
    qpos = encoding.check_clip(clip.qpos, config.window, config.state_dim, f"clip {clip.name!r}.qpos")
    num = qpos.shape[0]
    frames[k, :num] = (qpos - mean) / std
    ends = training_ends(num, bool(clip.loop), config)
    if ends < 1:
      raise ValueError(f"clip {clip.name!r}: {num} frames leave no training window for H={config.window}, "
                       f"N={config.forecast_steps}, val_fraction={config.val_fraction} (loop={clip.loop})")
    lengths.append(num)
    loops.append(bool(clip.loop))
    train_ends.append(ends)
  return WindowBank(frames=jnp.asarray(frames), lengths=jnp.asarray(lengths, jnp.int32),
                    loops=jnp.asarray(loops), train_ends=jnp.asarray(train_ends, jnp.int32))


@functools.partial(jax.jit, static_argnames=("batch_size", "window", "forecast_steps"))
def sample_windows(bank: WindowBank, key: jax.Array, batch_size: int, window: int, forecast_steps: int) -> jax.Array:
  """[B, H + N, d] z-scored frames: a uniform clip, then a uniform training window end t, frames t-H+1..t+N.

  Frames before 0 wrap (looping clip) or repeat frame 0, exactly as `encoding.encode_clip` builds its windows.
  """
  key_clip, key_end = jax.random.split(key)
  clip = jax.random.randint(key_clip, (batch_size,), 0, bank.frames.shape[0])
  end = jnp.floor(jax.random.uniform(key_end, (batch_size,)) * bank.train_ends[clip]).astype(jnp.int32)
  end = jnp.minimum(end, bank.train_ends[clip] - 1)
  idx = end[:, None] + jnp.arange(window + forecast_steps)[None, :] - (window - 1)
  num = bank.lengths[clip][:, None]
  idx = jnp.where(bank.loops[clip][:, None], jnp.mod(idx, num), jnp.clip(idx, 0, num - 1))
  return bank.frames[clip[:, None], idx]


def validation_windows(clips: Sequence[ClipLike], config: PAEConfig) -> np.ndarray:
  """[V, H, d] rad: a fixed subset (from `config.seed`) of the held-out windows, those ending in each clip's last
  `val_fraction` of frames. Held-out window positions, not frames: their early frames also appear in training."""
  windows = []
  for clip in clips:
    qpos = np.asarray(clip.qpos, np.float32)
    held = _held_out(qpos.shape[0], config)
    if held:
      windows.append(encoding.clip_windows(qpos, config.window, clip.loop)[-held:])
  if not windows:
    return np.zeros((0, config.window, config.state_dim), np.float32)
  windows = np.concatenate(windows, axis=0)
  if windows.shape[0] > config.val_windows:
    pick = np.random.default_rng(config.seed).choice(windows.shape[0], config.val_windows, replace=False)
    windows = windows[np.sort(pick)]
  return windows
