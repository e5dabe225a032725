"""PAE training: window sampling, the Eq. 3 loss, learning on a tiny task, and resumption after a kill."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from dfm_jax import representation as rep
from dfm_jax.representation import data, pae, synthetic, training

# One step configuration shared by the tests below (one compilation); only loop settings differ.
TINY = rep.PAEConfig(window=16, channels=4, hidden=(8, 8), batch_size=16, learning_rate=1e-3, val_every=50,
                     checkpoint_every=50)


@pytest.fixture(scope="module")
def clips():
  return synthetic.SyntheticLibrary(num_dances=3, num_frames=120).all_clips(speeds=(0.75, 1.25))


def test_sampled_windows_are_consecutive_frames_with_wrap_or_clamp():
  # Clip k's frame value = 1000·k + frame index, so each sampled window reveals its clip and frames.
  class Clip:
    def __init__(self, k, num, loop):
      self.name, self.loop = f"c{k}", loop
      self.qpos = np.tile((1000.0 * k + np.arange(num))[:, None], (1, 14))
  cfg = rep.PAEConfig(window=8, forecast_steps=3, val_fraction=0.25)
  clips = [Clip(0, 20, True), Clip(1, 12, False)]
  bank = data.build_bank(clips, cfg, np.zeros(14, np.float32), np.ones(14, np.float32))
  # Training ends: loop 20 - 5 held out = 15; non-loop min(12 - N, 12 - 3) = 9.
  np.testing.assert_array_equal(bank.train_ends, [15, 9])
  frames = np.asarray(data.sample_windows(bank, jax.random.key(3), 256, cfg.window, cfg.forecast_steps))[..., 0]
  assert frames.shape == (256, 11)
  for row in frames:
    k, idx = int(row[0] // 1000), (row - 1000 * (row[0] // 1000)).astype(int)
    end = idx[7]
    if k == 0:
      np.testing.assert_array_equal(idx, np.mod(np.arange(end - 7, end + 4), 20))
      assert end < 15
    else:
      np.testing.assert_array_equal(idx, np.clip(np.arange(end - 7, end + 4), 0, 11))
      assert end < 9 and end + 3 <= 11
  again = data.sample_windows(bank, jax.random.key(3), 256, cfg.window, cfg.forecast_steps)
  np.testing.assert_array_equal(np.asarray(again)[..., 0], frames)


def test_forecast_loss_is_sum_of_shifted_window_errors(clips):
  # Eq. 3 checked against a loop over i: encode window 0, advance φ by i·f·Δt, decode, compare with window i.
  cfg = TINY.replace(forecast_steps=3)
  mean, std = data.state_statistics(clips, cfg)
  bank = data.build_bank(clips, cfg, mean, std)
  frames = data.sample_windows(bank, jax.random.key(0), 5, cfg.window, cfg.forecast_steps)
  variables = pae.init_variables(cfg, jax.random.key(1))
  steps = jnp.arange(4)
  loss_fn = jax.jit(training.forecast_loss, static_argnames=("config", "train"))
  loss, (_, per_step) = loss_fn(variables["params"], variables["batch_stats"], cfg, frames, jnp.asarray(std), steps,
                                None, train=False)
  module = pae.PeriodicAutoencoder(cfg)
  z = jax.jit(lambda x: module.apply(variables, x, method=module.encode))(frames[:, :cfg.window])
  decode = jax.jit(lambda zi: module.apply(variables, zi, method=module.decode))
  expected = []
  for i in range(4):
    pred = decode(z.replace(phase=z.phase + i * z.frequency * cfg.dt))
    expected.append(np.mean(np.square((np.asarray(pred) - np.asarray(frames[:, i:i + cfg.window])) * std)))
  np.testing.assert_allclose(per_step, expected, rtol=1e-4)
  np.testing.assert_allclose(loss, sum(expected), rtol=1e-4)


def test_training_learns_to_reconstruct(clips):
  cfg = TINY.replace(iterations=250)
  result = rep.train(cfg, clips, progress=False)
  val = data.validation_windows(clips, cfg)
  untrained = rep.init_model(cfg, jax.random.key(cfg.seed)).replace(state_mean=result.model.state_mean,
                                                                    state_std=result.model.state_std)
  before, _ = rep.reconstruction_mae(untrained, val)
  after, _ = rep.reconstruction_mae(result.model, val)
  assert after < 0.7 * before, (before, after)
  assert result.final_step == 250 and len(result.history) == 5
  assert result.history[-1]["val_mae_rad"] == pytest.approx(after, rel=1e-5)
  assert result.timing["iterations_per_s"] > 0


def test_forecast_training_runs(clips):
  cfg = TINY.replace(forecast_steps=4, iterations=3)
  result = rep.train(cfg, clips, progress=False)
  assert result.final_step == 3 and np.isfinite(result.history[-1]["loss"])


def test_forecast_step_subsampling_draws_distinct_steps():
  cfg = TINY.replace(forecast_steps=100, forecast_sample_steps=10)
  steps = np.asarray(training.forecast_steps_for(cfg, jax.random.key(0)))
  assert steps.shape == (10,) and len(set(steps.tolist())) == 10 and steps.min() >= 0 and steps.max() <= 100
  np.testing.assert_array_equal(training.forecast_steps_for(cfg.replace(forecast_sample_steps=0), None),
                                np.arange(101))


def test_killed_run_resumes_to_the_same_parameters(clips, tmp_path):
  cfg = TINY.replace(iterations=12, checkpoint_every=5, val_every=4)
  straight = rep.train(cfg, clips, tmp_path / "straight", progress=False)
  killed = rep.train(cfg, clips, tmp_path / "killed", max_steps=8, progress=False)  # Last checkpoint: step 5.
  assert killed.final_step == 8
  resumed = rep.train(cfg, clips, tmp_path / "killed", progress=False)
  assert resumed.resumed_from == 5 and resumed.final_step == 12 == straight.final_step
  for a, b in zip(jax.tree.leaves(straight.model.variables), jax.tree.leaves(resumed.model.variables)):
    np.testing.assert_array_equal(a, b)
  assert [h["step"] for h in resumed.history] == [4, 8, 12]  # Step 8 once, though validated twice.
  with pytest.raises(ValueError, match="different PAEConfig"):
    rep.train(cfg.replace(learning_rate=1e-2), clips, tmp_path / "killed", progress=False)
  finished = rep.train(cfg, clips, tmp_path / "killed", progress=False)  # Already done: nothing to train.
  assert finished.resumed_from == 12 and finished.timing is not None
