"""Dance env on CPU: shapes, finite values, the 89-wide observation, each conditioning mode, falls, the reference
table and the full-reset wrapper. One compiled env per mode (module-scoped)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from dfm_jax import representation as rep
from dfm_jax.learning import config as cfg_lib
from dfm_jax.learning import env as env_lib
from dfm_jax.learning import reference, testing


@pytest.fixture(scope="module")
def tiny_model():
  return rep.init_model(rep.PAEConfig(window=16, hidden=(8,)), jax.random.key(0))


@pytest.fixture(scope="module")
def clips():
  return testing.synthetic_clips(2, 120)


def _make(conditioning, clips, model, **changes):
  config = cfg_lib.DanceEnvConfig(conditioning=conditioning, episode_length=30, fld_start_stride=40, **changes)
  table = reference.build_reference_table(clips, config, model=model)
  env = env_lib.DanceEnv(config, table)
  return env, jax.jit(env.reset), jax.jit(env.step)


@pytest.fixture(scope="module")
def dfm_env(clips, tiny_model):
  return _make("dfm", clips, tiny_model)


def test_observation_width_is_89():
  # Table II: 14 + 14 + 14 + 4 + 3 + 5 * 8 = 89.
  assert env_lib.observation_size("dfm") == 89
  assert env_lib.observation_size("fld") == 89
  assert env_lib.observation_size("deepmimic") == 49 + 16


def test_reset_and_step_shapes_finite(dfm_env):
  env, reset, step = dfm_env
  state = reset(jax.random.key(1))
  assert state.obs.shape == (89,) and env.observation_size == 89 and env.action_size == 14
  assert float(state.done) == 0.0
  # Starts on the reference pose: joints equal q_ref at the start frame, lowest paw on the floor.
  info = state.info["dance"]
  np.testing.assert_allclose(state.pipeline_state.qpos[7:], env.table.q_ref[info.clip, info.start], atol=1e-6)
  for _ in range(3):
    state = step(state, jnp.zeros(14))
  assert np.all(np.isfinite(state.obs)) and np.isfinite(float(state.reward))
  assert int(state.info["dance"].step) == 3
  assert set(state.metrics) == {f"reward/{n}" for n in env_lib.REWARD_TERMS}
  assert 0.0 < float(state.metrics["reward/joint_pos_imitation"]) <= 1.0


def test_observation_layout(dfm_env):
  env, reset, _ = dfm_env
  state = reset(jax.random.key(2))
  info = state.info["dance"]
  obs = np.asarray(state.obs)
  # q within Table II noise 0.01 of the true joints; last action zero; gravity ~ (0, 0, -1) upright.
  np.testing.assert_allclose(obs[:14], state.pipeline_state.qpos[7:], atol=0.0101)
  np.testing.assert_array_equal(obs[28:42], 0.0)
  np.testing.assert_allclose(obs[46:49], [0, 0, -1], atol=0.06)
  # sin/cos of the next frame's latent phase, then f, a, b.
  frame = int(reference.frame_index(env.table, info.clip, info.start + 1))
  phase = np.asarray(env.table.phase[info.clip, frame])
  np.testing.assert_allclose(obs[49:57], np.sin(2 * np.pi * phase), atol=1e-5)
  np.testing.assert_allclose(obs[57:65], np.cos(2 * np.pi * phase), atol=1e-5)
  np.testing.assert_allclose(obs[65:73], env.table.frequency[info.clip, frame], atol=1e-6)


def test_fall_terminates(dfm_env):
  env, reset, step = dfm_env
  state = reset(jax.random.key(3))
  data = state.pipeline_state
  upside_down = data.qpos.at[2].set(0.3).at[3:7].set(jnp.array([0.0, 1.0, 0.0, 0.0]))
  state = state.replace(pipeline_state=data.replace(qpos=upside_down))
  state = step(state, jnp.zeros(14))
  assert float(state.done) == 1.0


@pytest.mark.parametrize("conditioning", ["fld", "deepmimic"])
def test_other_conditionings_reset_and_step(conditioning, clips, tiny_model):
  env, reset, step = _make(conditioning, clips, tiny_model)
  state = step(reset(jax.random.key(4)), jnp.zeros(14))
  assert state.obs.shape == (env_lib.observation_size(conditioning),)
  assert np.all(np.isfinite(state.obs)) and float(state.done) == 0.0
  if conditioning == "deepmimic":  # q* = q_ref: the imitation target is the designer's frame.
    np.testing.assert_array_equal(env.table.q_star, env.table.q_ref)
  else:  # FLD starts on the grid and holds theta.
    assert int(state.info["dance"].start) in (0, 40, 80)


def test_fld_table_matches_propagation(clips, tiny_model):
  config = cfg_lib.DanceEnvConfig(conditioning="fld", episode_length=10, fld_start_stride=60)
  table = reference.build_reference_table(clips, config, model=tiny_model)
  assert table.fld_q_star.shape == (2, 2, 11, 14)
  lat = rep.encode_clip(tiny_model, clips[1].qpos, True)
  rolled = rep.propagate(lat[60], 11, config.ctrl_dt)
  np.testing.assert_allclose(table.fld_q_star[1, 1], rep.reconstruct(tiny_model, rolled), atol=1e-5)
  phase, freq, _, _ = reference.fld_latents_at(table.fld_latents0[1, 1], 7, config.ctrl_dt)
  np.testing.assert_allclose(phase, rolled.phase[7], atol=1e-5)
  np.testing.assert_allclose(freq, rolled.frequency[7], atol=1e-6)


def test_frame_index_loops_or_holds():
  clip = testing.synthetic_clips(1, 120)[0]
  table = reference.build_reference_table([clip, testing.SyntheticClip("hold", clip.qpos, clip.qvel, loop=False)],
                                          cfg_lib.DanceEnvConfig(conditioning="deepmimic"))
  assert int(reference.frame_index(table, 0, 125)) == 5
  assert int(reference.frame_index(table, 1, 125)) == 119


def test_bad_config_names_field():
  with pytest.raises(ValueError, match="conditioning"):
    cfg_lib.DanceEnvConfig(conditioning="dmp")
  with pytest.raises(ValueError, match="unknown DanceEnvConfig fields"):
    cfg_lib.DanceEnvConfig.from_json({"episode_lenght": 3}, source="x.json")


def test_full_reset_wrapper_restarts_on_done(dfm_env):
  env, _, _ = dfm_env
  wrapped = env_lib.wrap_for_training(env, episode_length=2)
  reset, step = jax.jit(wrapped.reset), jax.jit(wrapped.step)
  state = reset(jax.random.split(jax.random.key(5), 2))
  starts = [np.asarray(state.info["dance"].start)]
  for _ in range(2):  # the second step hits the time limit and resets each env to a fresh clip/time
    state = step(state, jnp.zeros((2, 14)))
  assert np.all(np.asarray(state.done) == 1.0)
  assert np.all(np.asarray(state.info["dance"].step) == 0)
  assert not np.array_equal(np.asarray(state.info["dance"].start), starts[0])
  np.testing.assert_allclose(state.pipeline_state.qpos[:, 7:],
                             env.table.q_ref[state.info["dance"].clip, state.info["dance"].start], atol=1e-6)
