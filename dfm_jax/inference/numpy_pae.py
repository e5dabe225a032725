"""The PAE encoder and decoder in plain NumPy for the 100 Hz runtime (no jax, flax or training code).

Same maths as `dfm_jax.representation.pae` in eval mode; tests check it against `rep.encode` / `rep.decode`. Two
changes make one control step cheap on a single CPU core:
- Batch norm (eval mode, an affine map) is folded into the preceding convolution.
- The kernel-H convolutions over an H-frame window run as FFT products (kernel size = window, so a direct
  convolution costs H x C_in x C_out multiply-adds per output frame; the FFT form costs that per frequency bin
  of one window, ~H/2 times less), and the decoder's last convolution is evaluated at the last frame only, the
  one frame the runtime needs (q* is the last decoded frame).
"""

import dataclasses
from typing import Any, Mapping

import numpy as np

BN_EPSILON = 1e-5  # Matches representation.pae.BN_EPSILON (PyTorch's default, FLD's).
POWER_EPS = 1e-8  # Matches representation.pae.POWER_EPS.


def _nice_length(n: int) -> int:
  """Smallest 2^a 3^b 5^c >= n (fast pocketfft sizes)."""
  while True:
    m = n
    for p in (2, 3, 5):
      while m % p == 0:
        m //= p
    if m == 1:
      return n
    n += 1


def same_padding(kernel: int) -> tuple[int, int]:
  """lax/flax 'SAME' padding of a stride-1 convolution: (k - 1) // 2 before, the rest after."""
  return (kernel - 1) // 2, kernel - 1 - (kernel - 1) // 2


@dataclasses.dataclass(frozen=True)
class FFTConv:
  """A 'SAME' 1D convolution (cross-correlation, as lax.conv) over a fixed-length window, as an FFT product.

  y[p] = sum_j x[p + j - lo] W[j] = sum_m x[m] V[p - m] with V[d] = W[lo - d]; the linear convolution is exact
  through a circular one of length >= H + max(lo, hi), which `fft_length` is.
  """
  kernel_fft: np.ndarray  # [F, C_in, C_out] complex64
  bias: np.ndarray  # [C_out]
  window: int
  fft_length: int

  @classmethod
  def build(cls, kernel: np.ndarray, bias: np.ndarray, window: int) -> "FFTConv":
    k = kernel.shape[0]
    lo, hi = same_padding(k)
    length = _nice_length(window + max(lo, hi))
    v = np.zeros((length,) + kernel.shape[1:], np.float64)
    for j in range(k):  # V[(lo - j) mod L] = W[j]
      v[(lo - j) % length] = kernel[j]
    return cls(np.fft.rfft(v, axis=0).astype(np.complex64), np.asarray(bias, np.float32), window, length)

  def __call__(self, x: np.ndarray) -> np.ndarray:
    """x [H, C_in] -> [H, C_out]."""
    spectrum = np.fft.rfft(x, n=self.fft_length, axis=0)  # [F, C_in]
    product = np.matmul(spectrum[:, None, :], self.kernel_fft)[:, 0, :]  # [F, C_out]
    return np.fft.irfft(product, n=self.fft_length, axis=0)[:self.window].astype(np.float32) + self.bias


def _fold_bn(kernel, bias, bn_params, bn_stats):
  scale = np.asarray(bn_params["scale"]) / np.sqrt(np.asarray(bn_stats["var"]) + BN_EPSILON)
  return (np.asarray(kernel) * scale, (np.asarray(bias) - np.asarray(bn_stats["mean"])) * scale
          + np.asarray(bn_params["bias"]))


def _elu(x: np.ndarray) -> np.ndarray:
  return np.where(x > 0, x, np.expm1(np.minimum(x, 0.0)))


def wrap_phase(phase: np.ndarray) -> np.ndarray:
  return np.mod(phase + 0.5, 1.0) - 0.5


@dataclasses.dataclass(frozen=True)
class NumpyPAE:
  """Eval-mode encoder and last-frame decoder. Arrays are float32; `arrays()` serialises it (bundle.load_bundle reads it back, checking every shape)."""
  window: int
  channels: int
  dt: float
  state_mean: np.ndarray  # [d]
  state_std: np.ndarray  # [d]
  enc_kernels: tuple[np.ndarray, ...]  # BN-folded conv kernels [H, C_in, C_out]
  enc_biases: tuple[np.ndarray, ...]
  phase_kernel: np.ndarray  # [c, H, 2]
  phase_bias: np.ndarray  # [c, 2], BN folded in
  phase_scale: np.ndarray  # [c, 2] (the folded BN's scale, applied after the linear map)
  dec_kernels: tuple[np.ndarray, ...]  # hidden convs BN-folded, then the output conv
  dec_biases: tuple[np.ndarray, ...]

  def __post_init__(self):
    w = self.window
    object.__setattr__(self, "_enc", tuple(FFTConv.build(k, b, w) for k, b in zip(self.enc_kernels,
                                                                                  self.enc_biases)))
    object.__setattr__(self, "_dec", tuple(FFTConv.build(k, b, w) for k, b in zip(self.dec_kernels[:-1],
                                                                                  self.dec_biases[:-1])))
    # Output conv at the last frame p = H - 1 only: taps j with 0 <= p + j - lo < H.
    lo, _ = same_padding(self.dec_kernels[-1].shape[0])
    taps = np.arange(self.dec_kernels[-1].shape[0])
    rows = w - 1 + taps - lo
    valid = (rows >= 0) & (rows < w)
    object.__setattr__(self, "_last_rows", rows[valid])
    object.__setattr__(self, "_last_kernel", self.dec_kernels[-1][taps[valid]].reshape(-1, self.dec_kernels[-1]
                                                                                        .shape[-1]))
    t = (np.arange(w, dtype=np.float32) - (w - 1) / 2.0) * self.dt
    object.__setattr__(self, "_time", t[:, None])
    bins = np.arange(1, w // 2 + 1)
    weight = np.ones(len(bins), np.float32)
    if w % 2 == 0:
      weight[-1] = 0.5
    object.__setattr__(self, "_bin_weight", weight[:, None])
    object.__setattr__(self, "_bin_hz", (bins / (w * self.dt)).astype(np.float32)[:, None])

  @classmethod
  def from_model(cls, model: Any) -> "NumpyPAE":
    """From a `rep.PAEModel` (its flax variables and normalisation)."""
    cfg = model.config
    params, stats = model.variables["params"], model.variables["batch_stats"]
    n_enc = len(cfg.hidden) + 1
    enc = [_fold_bn(params["encoder"][f"Conv_{i}"]["kernel"], params["encoder"][f"Conv_{i}"]["bias"],
                    params["encoder"][f"BatchNorm_{i}"], stats["encoder"][f"BatchNorm_{i}"]) for i in range(n_enc)]
    bn_p, bn_s = params["encoder"][f"BatchNorm_{n_enc}"], stats["encoder"][f"BatchNorm_{n_enc}"]
    scale = (np.asarray(bn_p["scale"]) / np.sqrt(np.asarray(bn_s["var"]) + BN_EPSILON)).reshape(cfg.channels, 2)
    mean = np.asarray(bn_s["mean"]).reshape(cfg.channels, 2)
    shift = np.asarray(bn_p["bias"]).reshape(cfg.channels, 2)
    phase_bias = (np.asarray(params["encoder"]["phase_bias"]) - mean) * scale + shift
    n_dec = len(cfg.hidden)
    dec = [_fold_bn(params["decoder"][f"Conv_{i}"]["kernel"], params["decoder"][f"Conv_{i}"]["bias"],
                    params["decoder"][f"BatchNorm_{i}"], stats["decoder"][f"BatchNorm_{i}"]) for i in range(n_dec)]
    dec.append((np.asarray(params["decoder"][f"Conv_{n_dec}"]["kernel"]),
                np.asarray(params["decoder"][f"Conv_{n_dec}"]["bias"])))
    f32 = lambda x: np.asarray(x, np.float32)
    return cls(window=cfg.window, channels=cfg.channels, dt=float(cfg.dt), state_mean=f32(model.state_mean),
               state_std=f32(model.state_std), enc_kernels=tuple(f32(k) for k, _ in enc),
               enc_biases=tuple(f32(b) for _, b in enc), phase_kernel=f32(params["encoder"]["phase_kernel"]),
               phase_bias=f32(phase_bias), phase_scale=f32(scale), dec_kernels=tuple(f32(k) for k, _ in dec),
               dec_biases=tuple(f32(b) for _, b in dec))

  def arrays(self, prefix: str = "pae/") -> dict[str, np.ndarray]:
    out = {f"{prefix}state_mean": self.state_mean, f"{prefix}state_std": self.state_std,
           f"{prefix}phase_kernel": self.phase_kernel, f"{prefix}phase_bias": self.phase_bias,
           f"{prefix}phase_scale": self.phase_scale}
    for name in ("enc_kernels", "enc_biases", "dec_kernels", "dec_biases"):
      for i, a in enumerate(getattr(self, name)):
        out[f"{prefix}{name}/{i}"] = a
    return out

  def header(self) -> dict[str, Any]:
    return {"window": self.window, "channels": self.channels, "dt": self.dt,
            "num_enc_kernels": len(self.enc_kernels), "num_enc_biases": len(self.enc_biases),
            "num_dec_kernels": len(self.dec_kernels), "num_dec_biases": len(self.dec_biases)}

  def encode(self, window: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(phase, frequency, amplitude, offset), each [c], of one window [H, d] in rad."""
    h = (np.asarray(window, np.float32) - self.state_mean) / self.state_std
    for conv in self._enc:
      h = _elu(conv(h))
    spectrum = np.fft.rfft(h, axis=0)  # [H//2 + 1, c]
    power = (np.square(spectrum.real[1:]) + np.square(spectrum.imag[1:])) * self._bin_weight
    total = power.sum(axis=0)
    frequency = (power * self._bin_hz).sum(axis=0) / (total + POWER_EPS)
    amplitude = 2.0 * np.sqrt(total + POWER_EPS) / self.window
    offset = spectrum.real[0] / self.window
    shift = (np.einsum("hc,chk->ck", h, self.phase_kernel) * self.phase_scale + self.phase_bias)
    phase = wrap_phase(np.arctan2(shift[:, 1], shift[:, 0]) / (2 * np.pi))
    f32 = lambda x: np.asarray(x, np.float32)
    return f32(phase), f32(frequency), f32(amplitude), f32(offset)

  def decode_last(self, phase, frequency, amplitude, offset) -> np.ndarray:
    """q* [d] in rad: the last frame of the window decoded from one set of latents [c]."""
    h = (amplitude * np.sin(2 * np.pi * (frequency * self._time + phase)) + offset).astype(np.float32)
    for conv in self._dec:
      h = _elu(conv(h))
    y = h[self._last_rows].reshape(-1) @ self._last_kernel + self.dec_biases[-1]
    return (y * self.state_std + self.state_mean).astype(np.float32)
