"""bench_ppo, by one smoke call at a tiny size on CPU: every part of the trainer's iteration runs, and the iteration's
accounting (unrolls, env steps, gradient steps, modelled time) follows from the PPO config."""

import math

import pytest

from dfm_jax.learning import config as cfg_lib


@pytest.mark.slow
def test_bench_ppo_parts_run_and_add_up(tiny_dfm_env):
  from dfm_jax.experiments import bench_ppo  # pylint: disable=import-outside-toplevel
  ppo = cfg_lib.PPOConfig(num_envs=8, batch_size=4, num_minibatches=4, unroll_length=5, num_updates_per_batch=2,
                          episode_length=tiny_dfm_env.config.episode_length)
  r = bench_ppo.bench(tiny_dfm_env, ppo, cfg_lib.NetworkConfig(hidden=(16, 16)), repeats=1)
  assert r["unrolls_per_iteration"] == 2  # batch_size * num_minibatches / num_envs
  assert r["env_steps_per_iteration"] == 2 * 5 * 8
  assert r["gradient_steps_per_iteration"] == 2 * 4
  for part in ("env_s", "unroll_s", "sgd_s", "sgd_highest_s", "iteration_s"):
    assert math.isfinite(r[part]) and r[part] > 0, part
  assert r["iteration_model_s"] == pytest.approx(r["unroll_s"] + r["sgd_s"])
  assert r["iteration_model_env_steps_per_s"] == pytest.approx(80 / r["iteration_model_s"])
  assert r["iteration_env_steps_per_s"] == pytest.approx(80 / r["iteration_s"])
