"""The env's physics backends: contacts read through contact sensors (checked against MuJoCo's own contact list), and
MJX-Warp (DanceEnvConfig.physics_impl = "warp", the optional warp-lang package) against MJX-JAX on the same steps,
through the training wrappers' resets. Warp runs here on the CPU (slowly: its kernels compile once, about a minute)."""

import importlib.util
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from mujoco import mjx

import robot_poses
from dfm_jax.learning import env as env_lib
from dfm_jax.learning import tiny, train
from dfm_jax.learning.config import PPOConfig

pytestmark = pytest.mark.slow


def test_self_collisions_and_falls_read_the_contact_sensors_as_mujoco_sees_the_contacts():
  """Each selfcol_* / fall_* sensor is named like its contact pair (tests/test_robot.py); the env's reading of the
  sensors in MJX equals MuJoCo's own contact list, standing and with crossed legs and the trunk on the floor."""
  env = tiny.tiny_env("deepmimic")
  model = env.mj_model
  selfcol = [model.sensor(i).name for i in range(model.nsensor) if model.sensor(i).name.startswith("selfcol_")]
  assert len(selfcol) == 12  # the env's order
  forward = jax.jit(mjx.forward)
  standing = robot_poses.home_data(model)
  crossed = robot_poses.held_at(model, robot_poses.crossed_left_legs(), height=0.04)
  for data in (standing, crossed):
    d = forward(env.mjx_model, mjx.put_data(model, data))
    touching = robot_poses.touching_pairs(model, data)
    np.testing.assert_array_equal(np.asarray(env.self_collisions(d)), [name in touching for name in selfcol])
    assert bool(env.fall_contact(d)) == any(name.startswith("fall_") for name in touching)
  assert not robot_poses.touching_pairs(model, standing) & {"selfcol_FL_RL_shank_shank", "fall_trunk"}  # Both cases
  assert {"selfcol_FL_RL_shank_shank", "fall_trunk"} <= robot_poses.touching_pairs(model, crossed)  # are there.


def test_bad_physics_impl_and_missing_warp_name_the_field(monkeypatch):
  with pytest.raises(ValueError, match="physics_impl"):
    tiny.tiny_env_config(physics_impl="bullet")
  with pytest.raises(ValueError, match="warp_graph_mode"):
    tiny.tiny_env_config(warp_graph_mode="FAST")
  monkeypatch.setitem(sys.modules, "warp", None)  # import warp raises ImportError
  with pytest.raises(ValueError, match="pip install warp-lang"):
    env_lib.put_model(tiny.tiny_env("deepmimic").mj_model, "warp")


def test_training_refuses_more_envs_than_the_warp_contact_buffer_holds(tmp_path):
  cfg = tiny.tiny_env_config("deepmimic", physics_impl="warp", warp_max_envs=8)
  ppo = PPOConfig(num_envs=16, batch_size=16, episode_length=cfg.episode_length)
  with pytest.raises(ValueError, match="warp_max_envs=16"):
    train.train(tmp_path / "run", cfg, ppo, table=None, clip_names=[])


requires_warp = pytest.mark.skipif(importlib.util.find_spec("warp") is None,
                                   reason="physics_impl='warp' needs warp-lang (the test extra installs it)")


def _rollout(impl: str, steps: int, pool: int, refill: str = "step", num_envs: int = 4, length: int = 3):
  """`steps` wrapped training steps of `num_envs` tiny DeepMimic envs (time limit `length`) on backend `impl`; with
  the pool drawn per iteration, each step is an iteration (refill, then step)."""
  base = tiny.tiny_env("deepmimic")
  env = env_lib.DanceEnv(base.config.replace(physics_impl=impl, warp_max_envs=num_envs, reset_pool_size=pool,
                                             reset_pool_refill=refill), base.table)
  wrapped = env_lib.wrap_for_training(env, episode_length=length)
  actions = 0.5 * jax.random.normal(jax.random.key(4), (steps, num_envs, 14))

  @jax.jit
  def run(keys):
    def body(state, action):
      state = wrapped.step(wrapped.refill_reset_pool(state), action)
      return state, (state.pipeline_state.qpos, state.reward, state.done, state.info["dance"].clip,
                     state.info["dance"].start, state.obs[:, 42:46])
    return jax.lax.scan(body, wrapped.reset(keys), actions)[1]

  return env, [np.asarray(x) for x in run(jax.random.split(jax.random.key(6), num_envs))]


@requires_warp
@pytest.mark.parametrize("pool, refill", [(0, "step"), (2, "step"), (2, "iteration")])
def test_warp_steps_like_jax_and_resets_ended_envs_the_same_way(pool, refill):
  """Same keys and actions on both backends: the first step agrees to a fraction of a mrad (two float32 Newton
  solves stopped at 2 iterations), later steps stay within a few hundredths of a rad, time limits end the same
  episodes, and ended envs restart (full reset, or the reset pool drawn per step or per iteration) on the same clip
  and frame, on its reference pose."""
  steps = 7
  _, (q_jax, r_jax, done_jax, clip_jax, start_jax, contact_jax) = _rollout("jax", steps, pool, refill)
  env, (q_warp, r_warp, done_warp, clip_warp, start_warp, contact_warp) = _rollout("warp", steps, pool, refill)
  np.testing.assert_allclose(q_warp[0], q_jax[0], atol=5e-4)
  np.testing.assert_allclose(r_warp[0], r_jax[0], atol=1e-4)
  np.testing.assert_array_equal(contact_warp[0], contact_jax[0])  # paw switches in the observation
  assert np.abs(q_warp - q_jax).max() < 0.05, np.abs(q_warp - q_jax).max(axis=(1, 2))
  np.testing.assert_array_equal(done_warp, done_jax)
  assert done_warp.sum() >= 4  # Time limits ended episodes, so resets ran.
  np.testing.assert_array_equal(clip_warp, clip_jax)
  np.testing.assert_array_equal(start_warp, start_jax)
  ended = done_warp > 0.5
  np.testing.assert_allclose(q_warp[ended][:, 7:], env.table.q_ref[clip_warp[ended], start_warp[ended]], atol=1e-5)
