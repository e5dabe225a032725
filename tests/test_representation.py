"""PAE layers, the encoding API and model files: shapes, numerics against NumPy, windowing, bad input, round trips."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from dfm_jax import representation as rep
from dfm_jax.representation import checkpoint

TINY = rep.PAEConfig(window=16, channels=4, hidden=(8, 8), batch_size=16)
# Jitted once here: op-by-op execution of kernel-H convolutions is slow on CPU.
encode = jax.jit(rep.encode)
decode = jax.jit(rep.decode)


@pytest.fixture(scope="module")
def model():
  return rep.init_model(TINY, jax.random.key(0))


@pytest.fixture(scope="module")
def qpos():
  return np.random.default_rng(0).normal(0.0, 0.3, (40, 14)).astype(np.float32)


def test_config_defaults_are_table_one():
  cfg = rep.PAEConfig()
  assert (cfg.dt, cfg.batch_size, cfg.learning_rate, cfg.weight_decay) == (0.01, 50, 1e-4, 5e-4)
  assert (cfg.iterations, cfg.channels, cfg.window, cfg.forecast_steps) == (5000, 8, 100, 0)
  assert cfg.hidden == (64, 64) and cfg.state_dim == 14
  assert rep.PAEConfig.from_json(cfg.to_json()) == cfg


def test_config_rejects_bad_values():
  with pytest.raises(ValueError, match="window"):
    rep.PAEConfig(window=2)
  with pytest.raises(ValueError, match="forecast_sample_steps"):
    rep.PAEConfig(forecast_steps=3, forecast_sample_steps=5)
  with pytest.raises(ValueError, match="unknown PAEConfig fields"):
    rep.PAEConfig.from_json({"windw": 10}, "x.json")


def _numpy_fft_parameters(x: np.ndarray, dt: float):
  """float64 reference of the FFT layer for one curve [H]: Parseval amplitude, power-weighted mean frequency."""
  h = x.shape[0]
  spec = np.fft.rfft(x)
  power = np.abs(spec[1:]) ** 2
  if h % 2 == 0:
    power[-1] *= 0.5
  freqs = np.fft.rfftfreq(h, d=dt)[1:]
  return (freqs * power).sum() / power.sum(), 2 * np.sqrt(power.sum()) / h, spec[0].real / h


@pytest.mark.parametrize("window,dt", [(16, 0.01), (100, 0.01), (51, 0.02)])
def test_fft_layer_recovers_sinusoid_in_hz(window, dt):
  # Channel j holds a_j·sin(2π f_j t + p_j) + b_j with f_j on FFT bin k_j, i.e. f_j = k_j / (H·dt) Hz.
  t = np.arange(window) * dt
  bins, amp, off, ph = np.array([1, 2, 5]), np.array([0.7, 1.3, 0.2]), np.array([0.1, -2.0, 0.5]), [0.3, 1.0, 2.0]
  f_hz = bins / (window * dt)
  x = amp * np.sin(2 * np.pi * f_hz * t[:, None] + ph) + off  # [H, 3]
  f, a, b = (np.asarray(v) for v in rep.fft_parameters(jnp.asarray(x[None], jnp.float32), dt))
  np.testing.assert_allclose(f[0], f_hz, rtol=1e-4)
  np.testing.assert_allclose(a[0], amp, rtol=1e-4)
  np.testing.assert_allclose(b[0], off, atol=1e-5)


def test_fft_layer_matches_numpy_on_mixed_signal_and_nyquist():
  dt, window = 0.01, 16
  rng = np.random.default_rng(1)
  x = rng.normal(size=(window, 2))
  x[:, 1] = 0.4 * np.cos(np.pi * np.arange(window))  # Pure Nyquist line (50 Hz), RMS 0.4.
  f, a, b = (np.asarray(v)[0] for v in rep.fft_parameters(jnp.asarray(x[None], jnp.float32), dt))
  for j in range(2):
    np.testing.assert_allclose([f[j], a[j], b[j]], _numpy_fft_parameters(x[:, j], dt), rtol=1e-4, atol=1e-6)
  # a = sqrt(2)·RMS of the AC part (Parseval): the amplitude of the sinusoid with the same power.
  np.testing.assert_allclose([f[1], a[1], a[0]], [50.0, np.sqrt(2) * 0.4, np.sqrt(2) * x[:, 0].std()], rtol=1e-4)


def test_fft_layer_zero_input_is_finite_with_finite_gradient():
  zeros = jnp.zeros((2, 16, 3))
  f, a, b = rep.fft_parameters(zeros, 0.01)
  assert np.all(np.asarray(f) == 0) and np.all(np.asarray(b) == 0) and np.all(np.asarray(a) < 1e-4)
  grad = jax.jit(jax.grad(lambda x: sum(jnp.sum(v) for v in rep.fft_parameters(x, 0.01))))(zeros)
  assert np.all(np.isfinite(np.asarray(grad)))


def test_wrap_phase_to_half_open_interval():
  got = np.asarray(rep.wrap_phase(jnp.array([0.5, 0.75, -0.5, 1.2, -1.3, 0.0, 0.499])))
  np.testing.assert_allclose(got, [-0.5, -0.25, -0.5, 0.2, -0.3, 0.0, 0.499], atol=1e-6)


def test_propagate_advances_phase_and_holds_theta():
  z0 = rep.Latents(phase=jnp.array([0.45, -0.1]), frequency=jnp.array([2.0, 0.5]), amplitude=jnp.array([1.0, 2.0]),
                   offset=jnp.array([0.3, -0.3]))
  out = rep.propagate(z0, 4, 0.01)
  assert out.phase.shape == (4, 2)
  # Channel 0: 0.45 + 0.02 j -> 0.45, 0.47, 0.49, 0.51 wrapped to -0.49. Channel 1: -0.1 + 0.005 j.
  np.testing.assert_allclose(out.phase, [[0.45, -0.1], [0.47, -0.095], [0.49, -0.09], [-0.49, -0.085]], atol=1e-6)
  for field in ("frequency", "amplitude", "offset"):
    np.testing.assert_array_equal(getattr(out, field), np.tile(getattr(z0, field), (4, 1)))


def test_encode_decode_shapes_and_phase_range(model):
  windows = jnp.asarray(np.random.default_rng(2).normal(size=(3, 2, 16, 14)), jnp.float32)
  latents = encode(model, windows)
  for v in (latents.phase, latents.frequency, latents.amplitude, latents.offset):
    assert v.shape == (3, 2, 4) and np.all(np.isfinite(np.asarray(v)))
  assert np.all(np.asarray(latents.phase) >= -0.5) and np.all(np.asarray(latents.phase) < 0.5)
  assert np.all(np.asarray(latents.frequency) >= 0) and np.all(np.asarray(latents.frequency) <= 50.0)  # Nyquist.
  assert decode(model, latents).shape == (3, 2, 16, 14)
  with pytest.raises(ValueError, match="windows must be"):
    rep.encode(model, windows[..., :13])


def test_window_indices_hand_worked():
  # T = 5, H = 3: the window ending at t is t-2, t-1, t; before frame 0 a loop wraps, a non-loop repeats frame 0.
  np.testing.assert_array_equal(rep.window_indices(5, 3, loop=True)[:3], [[3, 4, 0], [4, 0, 1], [0, 1, 2]])
  np.testing.assert_array_equal(rep.window_indices(5, 3, loop=False)[:3], [[0, 0, 0], [0, 0, 1], [0, 1, 2]])
  np.testing.assert_array_equal(rep.window_indices(5, 3, loop=True)[4], [2, 3, 4])
  np.testing.assert_array_equal(rep.window_indices(5, 3, loop=True, extra=2)[4], [2, 3, 4, 0, 1])


@pytest.mark.parametrize("loop", [True, False])
def test_encode_clip_encodes_latest_window_at_each_frame(model, qpos, loop):
  window = TINY.window
  manual = []
  for t in range(qpos.shape[0]):
    frames = [(t - window + 1 + j) for j in range(window)]
    frames = [f % qpos.shape[0] if loop else max(f, 0) for f in frames]
    manual.append(qpos[frames])
  expected = encode(model, jnp.asarray(np.stack(manual)))
  got = rep.encode_clip(model, qpos, loop)
  assert got.phase.shape == (40, 4)
  for g, e in zip(jax.tree.leaves(got), jax.tree.leaves(expected)):
    np.testing.assert_allclose(g, e, atol=1e-5)


def test_reconstruct_is_last_frame_of_decoded_window(model, qpos):
  latents = rep.encode_clip(model, qpos, loop=True)
  np.testing.assert_allclose(rep.reconstruct(model, latents), decode(model, latents)[:, -1], atol=1e-5)


def test_fld_reconstruction_starts_with_first_window_then_propagates(model, qpos):
  q, latents = rep.fld_reconstruct_clip(model, qpos)
  first = encode(model, jnp.asarray(qpos[:16]))
  np.testing.assert_allclose(q[:16], decode(model, first), atol=1e-5)
  later = rep.propagate(first, 40 - 15, TINY.dt)
  np.testing.assert_allclose(q[15:], rep.reconstruct(model, later), atol=1e-5)
  assert q.shape == (40, 14) and latents.phase.shape == (40, 4)


def test_bad_clips_get_clear_errors(model, qpos):
  with pytest.raises(ValueError, match="shorter than the window H=16"):
    rep.encode_clip(model, qpos[:10], loop=True)
  nan = qpos.copy()
  nan[7, 3] = np.nan
  with pytest.raises(ValueError, match="first at frame 7"):
    rep.encode_clip(model, nan, loop=False)
  with pytest.raises(ValueError, match=r"expected joint positions \[T, 14\]"):
    rep.encode_clip(model, qpos[:, :12], loop=False)
  with pytest.raises(ValueError, match="first at frame 7"):
    rep.fld_reconstruct_clip(model, nan)


@pytest.mark.parametrize("fmt", ["orbax", "npz"])
def test_save_load_round_trip_gives_identical_encodings(model, qpos, tmp_path, fmt):
  trained_like = model.replace(state_mean=jnp.full(14, 0.1), state_std=jnp.full(14, 0.5))
  path = rep.save_model(trained_like, tmp_path / "m", format=fmt)
  loaded = rep.load_model(path)
  assert loaded.config == TINY
  before = rep.encode_clip(trained_like, qpos, loop=True)
  after = rep.encode_clip(loaded, qpos, loop=True)
  for b, a in zip(jax.tree.leaves(before), jax.tree.leaves(after)):
    np.testing.assert_array_equal(a, b)
  assert not (tmp_path / "m.tmp").exists()


def test_load_errors_name_the_path(tmp_path, monkeypatch):
  with pytest.raises(FileNotFoundError, match="config.json"):
    rep.load_model(tmp_path)
  monkeypatch.setattr(checkpoint, "MODELS_DIR", tmp_path / "models")
  with pytest.raises(FileNotFoundError, match=r"models/dfm.*--save-models"):
    rep.load_committed("dfm")
  with pytest.raises(ValueError, match="one of"):
    rep.load_committed("pae")


def test_model_size_counts_float32_parameters(model):
  # Encoder convs 16·(14·8 + 8·8 + 8·4) + biases, phase 4·16·2 + 8, decoder mirrored; BN scale/bias/mean/var.
  n_params = sum(x.size for x in jax.tree.leaves(model.variables))
  assert rep.model_size_bytes(model) == 4 * (n_params + 28)
