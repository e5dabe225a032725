"""The periodic autoencoder network (PAE as used by FLD and DFM) and pure encode / decode.

Layout is NWC: a window is [B, H, channels], time on axis -2. Layer facts follow FLD's `learning/modules/fld.py`
(mit-biomimetics/fld a2b04c5): kernel-H convolutions with batch norm and ELU (also on the latent), a weightless FFT
layer for θ = (f, a, b), one Linear(H -> 2) + BatchNorm(2) per channel and atan2 for φ, and a decoder that maps
a·sin(2π(f·t + φ)) + b back to the state through mirrored convolutions.
"""

import functools

import jax
import jax.numpy as jnp
import flax.linen as nn
import numpy as np

from dfm_jax.representation.types import Latents, PAEConfig, PAEModel

# BatchNorm as PyTorch's default (momentum 0.1 there is 0.9 here, eps 1e-5), which FLD uses everywhere.
BN_MOMENTUM = 0.9
BN_EPSILON = 1e-5
# Guards Σ power = 0 (a constant latent), the NaN source of PAE/FLD's frequency ratio.
POWER_EPS = 1e-8


def wrap_phase(phase: jax.Array) -> jax.Array:
  """Wraps phase in cycles to [-0.5, 0.5), FLD's `(φ + 0.5) % 1 - 0.5`."""
  return jnp.mod(phase + 0.5, 1.0) - 0.5


def time_grid(window: int, dt: float) -> jax.Array:
  """[H] seconds, centred on the window as FLD's `args`, so φ is the phase at the window centre."""
  return (jnp.arange(window, dtype=jnp.float32) - (window - 1) / 2.0) * dt


def fft_parameters(latent: jax.Array, dt: float) -> tuple[jax.Array, jax.Array, jax.Array]:
  """FFT layer: frequency [Hz], amplitude and offset of each latent curve.

  Args:
    latent: [..., H, c] latent curves sampled every `dt` seconds.
    dt: sample spacing in seconds.
  Returns:
    (f, a, b), each [..., c]. f is the power-weighted mean of the bin frequencies k/(H·dt), k = 1..H//2 (FLD
    uses the bin index k, which equals Hz only for H·dt = 1 s); a = 2·sqrt(Σ P)/H and b = Re X_0 / H as in FLD.
    For even H the Nyquist bin enters with weight 1/2, because it stands for one spectral line where the others
    stand for a conjugate pair; then a = sqrt(2)·RMS of the curve's AC part (Parseval), the amplitude of the
    sinusoid of equal power, for every curve. FLD weights it 1; the two agree unless power sits at H·dt/2 Hz.
  """
  window = latent.shape[-2]
  spectrum = jnp.fft.rfft(latent, axis=-2)  # [..., H//2 + 1, c]
  power = jnp.square(spectrum.real[..., 1:, :]) + jnp.square(spectrum.imag[..., 1:, :])
  bins = np.arange(1, window // 2 + 1)
  weight = np.ones(len(bins), np.float32)
  if window % 2 == 0:
    weight[-1] = 0.5
  weighted = power * weight[:, None]
  total = jnp.sum(weighted, axis=-2)
  freqs_hz = (bins / (window * dt)).astype(np.float32)
  frequency = jnp.sum(weighted * freqs_hz[:, None], axis=-2) / (total + POWER_EPS)
  amplitude = 2.0 * jnp.sqrt(total + POWER_EPS) / window
  offset = spectrum.real[..., 0, :] / window
  return frequency, amplitude, offset


def _conv_bn_elu(x: jax.Array, width: int, kernel: int, train: bool) -> jax.Array:
  x = nn.Conv(width, (kernel,), padding="SAME")(x)
  x = nn.BatchNorm(use_running_average=not train, momentum=BN_MOMENTUM, epsilon=BN_EPSILON)(x)
  return nn.elu(x)


class PeriodicEncoder(nn.Module):
  """[B, H, d] z-scored window -> (Latents [B, c], latent curves [B, H, c])."""
  config: PAEConfig

  @nn.compact
  def __call__(self, x: jax.Array, train: bool) -> tuple[Latents, jax.Array]:
    cfg = self.config
    assert x.shape[-2:] == (cfg.window, cfg.state_dim), x.shape
    h = x
    for width in (*cfg.hidden, cfg.channels):
      h = _conv_bn_elu(h, width, cfg.window, train)
    frequency, amplitude, offset = fft_parameters(h, cfg.dt)
    # One Linear(H -> 2) per channel (FLD phase encoder), as a batched kernel [c, H, 2].
    kernel = self.param("phase_kernel", nn.initializers.lecun_normal(in_axis=-2, out_axis=-1, batch_axis=(0,)),
                        (cfg.channels, cfg.window, 2))
    bias = self.param("phase_bias", nn.initializers.zeros, (cfg.channels, 2))
    shift = jnp.einsum("bhc,chk->bck", h, kernel) + bias  # [B, c, 2]
    shift = nn.BatchNorm(use_running_average=not train, momentum=BN_MOMENTUM, epsilon=BN_EPSILON)(
        shift.reshape(-1, 2 * cfg.channels)).reshape(-1, cfg.channels, 2)
    phase = wrap_phase(jnp.arctan2(shift[..., 1], shift[..., 0]) / (2 * jnp.pi))
    return Latents(phase=phase, frequency=frequency, amplitude=amplitude, offset=offset), h


class PeriodicDecoder(nn.Module):
  """Latents [B, c] -> [B, H, d] z-scored window, through the periodic signal a·sin(2π(f·t + φ)) + b."""
  config: PAEConfig

  @nn.compact
  def __call__(self, latents: Latents, train: bool) -> jax.Array:
    cfg = self.config
    t = time_grid(cfg.window, cfg.dt)[:, None]  # [H, 1]
    signal = (latents.amplitude[..., None, :]
              * jnp.sin(2 * jnp.pi * (latents.frequency[..., None, :] * t + latents.phase[..., None, :]))
              + latents.offset[..., None, :])  # [B, H, c]
    h = signal
    for width in reversed(cfg.hidden):
      h = _conv_bn_elu(h, width, cfg.window, train)
    return nn.Conv(cfg.state_dim, (cfg.window,), padding="SAME")(h)


class PeriodicAutoencoder(nn.Module):
  """Encoder and decoder under one variable tree ({'encoder': ..., 'decoder': ...})."""
  config: PAEConfig

  def setup(self):
    self.encoder = PeriodicEncoder(self.config)
    self.decoder = PeriodicDecoder(self.config)

  def __call__(self, x: jax.Array, train: bool = False) -> tuple[jax.Array, Latents]:
    latents, _ = self.encoder(x, train)
    return self.decoder(latents, train), latents

  def encode(self, x: jax.Array, train: bool = False) -> Latents:
    return self.encoder(x, train)[0]

  def decode(self, latents: Latents, train: bool = False) -> jax.Array:
    return self.decoder(latents, train)

  def forecast(self, x: jax.Array, steps: jax.Array, train: bool = False) -> tuple[jax.Array, Latents]:
    """Eq. 2: windows ŝ'_{t+i} [S, B, H, d] decoded from enc(x) with φ + i·f·Δt, θ held, for i in steps [S].

    All S·B windows go through the decoder as one batch (so batch norm sees them together, as in FLD)."""
    cfg = self.config
    latents = self.encoder(x, train)[0]
    shift = steps.astype(jnp.float32)[:, None, None] * latents.frequency[None] * cfg.dt  # [S, B, c]
    spread = lambda v: jnp.broadcast_to(v[None], shift.shape).reshape(-1, cfg.channels)
    ahead = Latents(phase=(latents.phase[None] + shift).reshape(-1, cfg.channels),
                    frequency=spread(latents.frequency), amplitude=spread(latents.amplitude),
                    offset=spread(latents.offset))
    y = self.decoder(ahead, train)
    return y.reshape(shift.shape[:2] + (cfg.window, cfg.state_dim)), latents


@functools.partial(jax.jit, static_argnames=("config",))
def init_variables(config: PAEConfig, key: jax.Array) -> dict:
  """Fresh {'params', 'batch_stats'} for `config` (jitted: op-by-op init of kernel-H convs is slow on CPU)."""
  dummy = jnp.zeros((2, config.window, config.state_dim), jnp.float32)
  return dict(PeriodicAutoencoder(config).init(key, dummy, train=False))


def init_model(config: PAEConfig, key: jax.Array) -> PAEModel:
  """An untrained model with identity normalisation (mean 0, std 1), for tests and as a training template."""
  return PAEModel(config=config, variables=init_variables(config, key),
                  state_mean=jnp.zeros(config.state_dim, jnp.float32),
                  state_std=jnp.ones(config.state_dim, jnp.float32))


def _flatten(x: jax.Array, trailing: int) -> tuple[jax.Array, tuple[int, ...]]:
  lead = x.shape[:x.ndim - trailing]
  return x.reshape((-1,) + x.shape[x.ndim - trailing:]), lead


def encode(model: PAEModel, windows: jax.Array) -> Latents:
  """Latents [..., c] of windows [..., H, d] in rad (eval-mode batch norm). Pure and jittable."""
  cfg = model.config
  if windows.shape[-2:] != (cfg.window, cfg.state_dim):
    raise ValueError(f"encode: windows must be [..., H={cfg.window}, d={cfg.state_dim}], got {windows.shape}")
  flat, lead = _flatten(windows, 2)
  x = (flat - model.state_mean) / model.state_std
  latents = PeriodicAutoencoder(cfg).apply(model.variables, x, method=PeriodicAutoencoder.encode)
  return jax.tree.map(lambda v: v.reshape(lead + (cfg.channels,)), latents)


def decode(model: PAEModel, latents: Latents) -> jax.Array:
  """Windows [..., H, d] in rad decoded from latents [..., c] (eval-mode batch norm). Pure and jittable."""
  cfg = model.config
  if latents.phase.shape[-1] != cfg.channels:
    raise ValueError(f"decode: latents must be [..., c={cfg.channels}], got {latents.phase.shape}")
  lead = latents.phase.shape[:-1]
  flat = jax.tree.map(lambda v: v.reshape(-1, cfg.channels), latents)
  y = PeriodicAutoencoder(cfg).apply(model.variables, flat, method=PeriodicAutoencoder.decode)
  y = y * model.state_std + model.state_mean
  return y.reshape(lead + (cfg.window, cfg.state_dim))
