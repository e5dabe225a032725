"""Dance env on CPU: shapes, finite values, the 89-wide observation, each conditioning mode, falls, the reference
table, the full-reset wrapper and the evaluation envs' hold-when-done wrapper.

Compile budget: one jitted program per conditioning mode (DFM: reset, then 3 steps of it and its flip as one batch;
FLD: reset + step; DeepMimic: the training wrappers' reset + 2 steps), all on `tiny.tiny_env` so other files' programs
hit the persistent cache."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from brax.envs.wrappers import training as brax_training

from dfm_jax import representation as rep
from dfm_jax import robot
from dfm_jax.learning import config as cfg_lib
from dfm_jax.learning import env as env_lib
from dfm_jax.learning import reference, tiny

UPSIDE_DOWN = jnp.array([0.0, 1.0, 0.0, 0.0])  # Quaternion: 180 deg about x.


@pytest.fixture(scope="module")
def dfm_rollout(tiny_dfm_env):
  """(env, reset state, state after 3 zero-action steps, the reset state turned upside down after 3 steps), one
  compile: both run as one batch of two, so the program holds one step."""
  env = tiny_dfm_env

  @jax.jit
  def run(key):
    state = env.reset(key)
    data = state.pipeline_state
    flipped = state.replace(pipeline_state=data.replace(qpos=data.qpos.at[2].set(0.3).at[3:7].set(UPSIDE_DOWN)))
    step = jax.vmap(lambda s: env.step(s, jnp.zeros(14)))
    both = jax.lax.fori_loop(0, 3, lambda _, s: step(s), jax.tree.map(lambda *x: jnp.stack(x), state, flipped))
    return (state,) + tuple(jax.tree.map(lambda x, i=i: x[i], both) for i in range(2))

  return (env,) + run(jax.random.key(1))


def test_observation_width_is_89():
  # Table II: 14 + 14 + 14 + 4 + 3 + 5 * 8 = 89.
  assert env_lib.observation_size("dfm") == 89
  assert env_lib.observation_size("fld") == 89
  assert env_lib.observation_size("deepmimic") == 49 + 16


def test_reset_and_step_shapes_finite(dfm_rollout):
  env, state, stepped, _ = dfm_rollout
  assert state.obs.shape == (89,) and env.observation_size == 89 and env.action_size == 14
  assert float(state.done) == 0.0
  # Starts on the reference pose: joints equal q_ref at the start frame, lowest paw on the floor.
  info = state.info["dance"]
  np.testing.assert_allclose(state.pipeline_state.qpos[7:], env.table.q_ref[info.clip, info.start], atol=1e-6)
  assert np.all(np.isfinite(stepped.obs)) and np.isfinite(float(stepped.reward))
  assert int(stepped.info["dance"].step) == 3 and float(stepped.done) == 0.0
  assert set(stepped.metrics) == {f"reward/{n}" for n in env_lib.REWARD_TERMS}
  assert 0.0 < float(stepped.metrics["reward/joint_pos_imitation"]) <= 1.0


def test_observation_layout(dfm_rollout):
  env, state, _, _ = dfm_rollout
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
  np.testing.assert_allclose(obs[73:81], env.table.amplitude[info.clip, frame], atol=1e-6)
  np.testing.assert_allclose(obs[81:89], env.table.offset[info.clip, frame], atol=1e-6)


def test_fall_terminates(dfm_rollout):
  _, _, _, flipped = dfm_rollout
  assert float(flipped.done) == 1.0


def test_fld_reset_and_step():
  env = tiny.tiny_env("fld")
  state = jax.jit(lambda key: env.step(env.reset(key), jnp.zeros(14)))(jax.random.key(4))
  assert state.obs.shape == (89,) and np.all(np.isfinite(state.obs)) and float(state.done) == 0.0
  info = state.info["dance"]
  # FLD starts on the grid and holds theta: the reference is the precomputed held-theta one, one step in.
  assert int(info.start) == int(env.table.fld_starts[info.fld_start]) and int(info.start) in (0, 40, 80)
  phase, freq, amp, off = reference.fld_latents_at(env.table.fld_latents0[info.clip, info.fld_start], 2,
                                                   env.config.ctrl_dt)
  np.testing.assert_allclose(state.obs[49:57], np.sin(2 * np.pi * phase), atol=1e-5)
  np.testing.assert_allclose(state.obs[65:89], np.concatenate([freq, amp, off]), atol=1e-6)


def test_deepmimic_observation_and_target():
  """DeepMimic: q* = q_ref, and the observation carries q_ref and the clip phase of the next frame (no compile:
  the mode's physics is the same program as the others'; its reset/step run in the wrapper and training tests)."""
  env = tiny.tiny_env("deepmimic")
  np.testing.assert_array_equal(env.table.q_star, env.table.q_ref)
  info = env_lib.DanceInfo(rng=jax.random.key(0), clip=jnp.int32(1), start=jnp.int32(118), fld_start=jnp.int32(0),
                           step=jnp.int32(0), last_action=jnp.zeros(14), last_qvel=jnp.zeros(14),
                           air_time=jnp.zeros(4), last_contact=jnp.ones(4, bool), yaw_rate_cmd=jnp.float32(0.0),
                           head_cmd=jnp.zeros(2))
  ref = np.asarray(env._reference_obs(info))  # pylint: disable=protected-access
  assert ref.shape == (16,)
  np.testing.assert_allclose(ref[:14], env.table.q_ref[1, 119])  # next target frame: 118 + 1
  np.testing.assert_allclose(ref[14:], [np.sin(2 * np.pi * 119 / 120), np.cos(2 * np.pi * 119 / 120)], atol=1e-6)


def test_fld_table_matches_propagation():
  clips, model = tiny.tiny_clips(), tiny.tiny_pae_model()
  config = cfg_lib.DanceEnvConfig(conditioning="fld", episode_length=10, fld_start_stride=60)
  table = reference.build_reference_table(clips, config, model=model)
  assert table.fld_q_star.shape == (2, 2, 11, 14)
  lat = rep.encode_clip(model, clips[1].qpos, True)
  rolled = rep.propagate(lat[60], 11, config.ctrl_dt)
  np.testing.assert_allclose(table.fld_q_star[1, 1], rep.reconstruct(model, rolled), atol=1e-5)
  phase, freq, _, _ = reference.fld_latents_at(table.fld_latents0[1, 1], 7, config.ctrl_dt)
  np.testing.assert_allclose(phase, rolled.phase[7], atol=1e-5)
  np.testing.assert_allclose(freq, rolled.frequency[7], atol=1e-6)


def test_frame_index_loops_or_holds():
  clip = tiny.synthetic_clips(1, 120)[0]
  table = reference.build_reference_table([clip, tiny.SyntheticClip("hold", clip.qpos, clip.qvel, loop=False)],
                                          cfg_lib.DanceEnvConfig(conditioning="deepmimic"))
  assert int(reference.frame_index(table, 0, 125)) == 5
  assert int(reference.frame_index(table, 1, 125)) == 119


def test_bad_config_names_field():
  with pytest.raises(ValueError, match="conditioning"):
    cfg_lib.DanceEnvConfig(conditioning="dmp")
  with pytest.raises(ValueError, match="unknown DanceEnvConfig fields"):
    cfg_lib.DanceEnvConfig.from_json({"episode_lenght": 3}, source="x.json")
  with pytest.raises(ValueError, match="init_noise_std"):
    cfg_lib.NetworkConfig(init_noise_std=0.0)
  with pytest.raises(ValueError, match="DanceEnvConfig.head_action_gain"):
    cfg_lib.DanceEnvConfig(head_action_gain=0.0)


def test_joint_targets_scale_the_head_by_its_gain(tiny_dfm_env):
  """target = clip(q* + scale * action) per joint; head_action_gain widens only the head joints' scale (no compile:
  the mapping alone, which DanceEnv.step and the transition rollouts both call)."""
  base = tiny_dfm_env
  wide = env_lib.DanceEnv(base.config.replace(head_action_gain=2.4), base.table)
  head = np.isin(robot.JOINT_NAMES, robot.HEAD_JOINTS)
  assert head.sum() == 2
  q_star, action = robot.HOME_QPOS.astype(np.float32), np.full(14, 0.5, np.float32)
  scale = base.config.action_scale
  np.testing.assert_allclose(base.joint_targets(q_star, action),
                             np.clip(q_star + 0.5 * scale, robot.JOINT_LOWER, robot.JOINT_UPPER), atol=1e-6)
  np.testing.assert_allclose(wide.joint_targets(q_star, action),
                             np.clip(q_star + 0.5 * scale * np.where(head, 2.4, 1.0), robot.JOINT_LOWER,
                                     robot.JOINT_UPPER), atol=1e-6)
  far = np.asarray(wide.joint_targets(robot.JOINT_UPPER.astype(np.float32), np.ones(14, np.float32)))
  np.testing.assert_allclose(far, robot.JOINT_UPPER, atol=1e-6)  # Clipped to the joint limits.


def test_saved_config_from_another_checkout_finds_this_robot(tmp_path):
  saved = cfg_lib.DanceEnvConfig().to_json() | {"scene_xml": "/elsewhere/clone/robots/aibo/scene.xml"}
  assert cfg_lib.DanceEnvConfig.from_json(saved).scene_xml == str(robot.SCENE_XML)
  own = tmp_path / "scene.xml"  # A scene outside any robots/ folder, or one that exists, is kept as saved.
  own.write_text("<mujoco/>")
  for path in (str(own), "/nowhere/scene.xml"):
    assert cfg_lib.DanceEnvConfig.from_json(saved | {"scene_xml": path}).scene_xml == path


@pytest.fixture(scope="module")
def evaluation_envs_run():
  """The DeepMimic tiny env, auto-reset and held (auto_reset False, train.py's evaluator env), each under brax's
  EvalWrapper over the training wrappers with a 2-step time limit, for 3 random actions from one reset: one program
  for the full-reset and the hold-when-done tests."""
  env = tiny.tiny_env("deepmimic")
  held_env = env_lib.DanceEnv(env.config.replace(auto_reset=False), env.table)
  actions = 0.5 * jax.random.normal(jax.random.key(2), (3, 2, 14))  # The time limit ends both episodes at step 2.

  @jax.jit
  def run(keys):
    out = []
    for e in (env, held_env):
      wrapped = brax_training.EvalWrapper(env_lib.wrap_for_training(e, episode_length=2))

      def body(state, action, wrapped=wrapped):
        state = wrapped.step(state, action)
        dance = state.info["dance"]
        return state, (state.pipeline_state.qpos, state.done, dance.step, dance.start, dance.clip, state.obs)

      first = wrapped.reset(keys)
      out.append((first,) + jax.lax.scan(body, first, actions))
    return out

  return env, held_env, run(jax.random.split(jax.random.key(5), 2))


def test_full_reset_wrapper_restarts_on_done(evaluation_envs_run):
  env, _, ((first, _, (qpos, done, step, start, clip, obs)), _) = evaluation_envs_run
  # The second step hits the time limit and resets each env to a fresh clip/time.
  np.testing.assert_array_equal(np.asarray(first.info["steps"]), 0)  # No pool: no staggered time limits.
  assert np.all(np.asarray(done[1]) == 1.0)
  assert np.all(np.asarray(step[1]) == 0)
  assert not np.array_equal(np.asarray(start[1]), np.asarray(first.info["dance"].start))
  np.testing.assert_allclose(qpos[1][:, 7:], env.table.q_ref[clip[1], start[1]], atol=1e-6)
  np.testing.assert_array_equal(np.asarray(obs[1][:, 28:42]), 0.0)  # fresh episodes: last action reset


def test_evaluation_envs_hold_their_final_state_and_give_the_auto_reset_metrics(evaluation_envs_run):
  """auto_reset False (train.py's evaluator env): an ended env keeps its last state, and brax's EvalWrapper, which
  counts each env's first episode only, reports what it reports over FullResetWrapper."""
  _, held_env, ((_, reset_last, (reset_qpos, *_)), (_, held_last, (qpos, done, step, *_))) = evaluation_envs_run
  assert isinstance(env_lib.wrap_for_training(held_env, 2), env_lib.HoldWhenDoneWrapper)
  np.testing.assert_array_equal(np.asarray(done[1:]), 1.0)
  np.testing.assert_array_equal(np.asarray(qpos[2]), np.asarray(qpos[1]))  # Held after the end...
  np.testing.assert_array_equal(np.asarray(step[2]), np.asarray(step[1]))
  assert not np.allclose(reset_qpos[2], qpos[2])  # ...where the auto-reset env started a new episode.
  jax.tree.map(lambda a, b: np.testing.assert_allclose(a, b, rtol=1e-6, atol=1e-6),
               reset_last.info["eval_metrics"], held_last.info["eval_metrics"])
  assert float(held_last.info["eval_metrics"].episode_steps.min()) == 2.0


def test_reset_pool_staggers_time_limits_and_restarts_ended_envs_from_the_pool():
  """reset_pool_size P: time limits spread over the steps, and the envs that end on a step share P fresh resets,
  each on its reference pose, with a random stream of its own."""
  env = tiny.tiny_env("deepmimic")
  env = env_lib.DanceEnv(env.config.replace(reset_pool_size=2, reset_pool_refill="step"), env.table)
  num_envs, length = 8, 3
  wrapped = env_lib.wrap_for_training(env, episode_length=length)
  state = jax.jit(wrapped.reset)(jax.random.split(jax.random.key(3), num_envs))
  first_steps = np.asarray(state.info["steps"])
  assert set(first_steps) <= set(range(length)) and len(set(first_steps)) > 1
  step = jax.jit(lambda s: wrapped.step(s, jnp.zeros((num_envs, 14))))
  ends = np.zeros(num_envs, int)
  for k in range(length):
    before = state.info["dance"]
    state = step(state)
    done, dance = np.asarray(state.done) > 0.5, state.info["dance"]
    np.testing.assert_array_equal(done, first_steps == length - 1 - k)  # Each env's time limit, none fell.
    ends += done
    np.testing.assert_array_equal(np.asarray(dance.step), np.where(done, 0, np.asarray(before.step) + 1))
    np.testing.assert_array_equal(np.asarray(dance.start)[~done], np.asarray(before.start)[~done])
    restarts = {(int(c), int(s)) for c, s in zip(np.asarray(dance.clip)[done], np.asarray(dance.start)[done])}
    assert len(restarts) <= 2
    np.testing.assert_allclose(state.pipeline_state.qpos[done, 7:], env.table.q_ref[dance.clip, dance.start][done],
                               atol=1e-6)
    keys = np.asarray(jax.random.key_data(dance.rng)).reshape(num_envs, -1)  # Typed keys: jax.random.key above.
    assert len({k.tobytes() for k in keys}) == num_envs
  np.testing.assert_array_equal(ends, 1)


def test_reset_pool_drawn_once_per_iteration_serves_the_ends_in_turn():
  """reset_pool_refill 'iteration': the P fresh resets are drawn at reset and by refill_reset_pool only; the k-th
  env to end since then takes reset k mod P, with a random stream of its own; a refill draws P new ones."""
  base = tiny.tiny_env("deepmimic")
  env = env_lib.DanceEnv(base.config.replace(reset_pool_size=3, reset_pool_refill="iteration"), base.table)
  num_envs, length, pool_size = 8, 3, 3
  wrapped = env_lib.wrap_for_training(env, episode_length=length)

  @jax.jit
  def run(keys):  # One program: reset, `length` steps, then a refill.
    def body(state, _):
      state = wrapped.step(state, jnp.zeros((num_envs, 14)))
      dance = state.info["dance"]
      return state, (state.done, state.obs, dance.clip, dance.start, state.pipeline_state.qpos,
                     state.info["reset_pool_used"], jax.random.key_data(dance.rng))
    first = wrapped.reset(keys)
    last, trace = jax.lax.scan(body, first, length=length)
    return first.info["reset_pool"], trace, last, wrapped.refill_reset_pool(last)

  pool, trace, last, refilled = jax.device_get(run(jax.random.split(jax.random.key(3), num_envs)))
  assert pool[1].shape == (pool_size, env.observation_size)
  used = 0
  for done, obs, clip, start, qpos, count, keys in zip(*trace):  # Staggered limits: each env ends once, 8 ends.
    done = done > 0.5
    slots = (used + np.cumsum(done) - 1)[done] % pool_size  # More ends than resets: the pool wraps.
    np.testing.assert_array_equal(obs[done], pool[1][slots])
    np.testing.assert_array_equal(clip[done], pool[2].clip[slots])
    np.testing.assert_array_equal(start[done], pool[2].start[slots])
    np.testing.assert_allclose(qpos[done, 7:], env.table.q_ref[clip, start][done], atol=1e-6)
    used += int(done.sum())
    np.testing.assert_array_equal(count, used)
    assert len({k.tobytes() for k in keys.reshape(num_envs, -1)}) == num_envs
  assert used == num_envs
  np.testing.assert_array_equal(last.info["reset_pool"][1], pool[1])  # Steps never redraw it.
  np.testing.assert_array_equal(refilled.info["reset_pool_used"], 0)
  assert refilled.info["reset_pool"][1].shape == pool[1].shape
  assert not np.allclose(refilled.info["reset_pool"][1], pool[1])
  np.testing.assert_array_equal(refilled.obs, last.obs)  # The envs themselves: untouched.


def test_reset_pool_refill_options_are_checked():
  with pytest.raises(ValueError, match="DanceEnvConfig.reset_pool_refill"):
    cfg_lib.DanceEnvConfig(reset_pool_size=8, reset_pool_refill="epoch")
  with pytest.raises(ValueError, match="DanceEnvConfig.reset_pool_size: found -1"):
    cfg_lib.DanceEnvConfig(reset_pool_size=-1)
