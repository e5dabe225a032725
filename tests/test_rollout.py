"""dfm_jax.learning.rollout on the tiny env: shapes, batching with padding, a scripted per-step reference table (the
transition experiment's) against the same reference read from the env's table, commands and start poses."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from dfm_jax import policy_io
from dfm_jax.experiments import untrained
from dfm_jax.learning import config as cfg_lib
from dfm_jax.learning import policy as policy_lib
from dfm_jax.learning import reference, rollout, tiny

STEPS = 6
CLIPS, STARTS = np.array([0, 1, 1]), np.array([0, 3, 10])


def _saved_random_policy(env, folder, seed):
  """A random policy of 2 x 32 saved as training saves one, and loaded back (a policy_lib.Policy)."""
  params, _ = untrained.random_policy(env.observation_size, seed=seed)
  saved = policy_lib.save_policy(folder, 0, params, env.config, env.observation_size, env.action_size, True, {},
                                 cfg_lib.NetworkConfig(hidden=(32, 32)))
  return policy_lib.load_policy(saved)[0]


@pytest.fixture(scope="module")
def dfm(tiny_dfm_env, tmp_path_factory):
  """(env, policy, progress calls, rollouts of clips CLIPS from frames STARTS in batches of 2, the last padded)."""
  policy = _saved_random_policy(tiny_dfm_env, tmp_path_factory.mktemp("policy"), seed=0)
  calls = []
  result = rollout.rollout(tiny_dfm_env, policy, CLIPS, STEPS, starts=STARTS, batch=2,
                           progress=lambda done, total: calls.append((done, total)))
  return tiny_dfm_env, policy, calls, result


def _commanded(env, state):
  """The command the env holds and observes after a step, with the joints."""
  q, qd = env.joint_state(state.pipeline_state)
  return {"yaw_rate_cmd": state.info["dance"].yaw_rate_cmd, "observed": state.obs[-1], "q": q, "qd": qd}


def test_records_the_reset_state_and_every_step(dfm):
  env, _, calls, (first, steps) = dfm
  assert calls == [(2, 3), (3, 3)]
  assert first["qpos"].shape == (3, 7 + env.action_size) and first["done"].shape == (3,)
  assert steps["qpos"].shape == (3, STEPS, 7 + env.action_size) and steps["done"].shape == (3, STEPS)
  np.testing.assert_array_equal(first["qpos"][:, 7:], np.asarray(env.table.q_ref)[CLIPS, STARTS])
  assert not np.array_equal(steps["qpos"][:, 0], steps["qpos"][:, -1])


def test_policies_of_one_network_share_one_program(dfm, tmp_path):
  """A loaded policy's weights are an argument of the compiled rollout: another policy of the same network runs
  through the same program, with its own weights, and each acts as brax's inference function of its params does."""
  env, policy, _, (_, steps) = dfm
  other = _saved_random_policy(env, tmp_path, seed=1)
  assert other.apply is policy.apply
  programs = rollout._chunk._cache_size()  # pylint: disable=protected-access
  _, other_steps = rollout.rollout(env, other, CLIPS, STEPS, starts=STARTS, batch=2)
  _, again = rollout.rollout(env, policy, CLIPS, STEPS, starts=STARTS, batch=2)
  assert programs >= 1 and rollout._chunk._cache_size() == programs  # pylint: disable=protected-access
  assert not np.allclose(other_steps["qpos"], steps["qpos"])
  np.testing.assert_array_equal(again["qpos"], steps["qpos"])  # the first policy's own weights, not the other's
  obs = jax.random.normal(jax.random.PRNGKey(3), (4, env.observation_size))
  key = jax.random.PRNGKey(0)
  for seed, loaded in ((0, policy), (1, other)):
    brax_inference = untrained.random_policy(env.observation_size, seed=seed)[1]
    np.testing.assert_allclose(loaded(obs, key)[0], brax_inference(obs, key)[0], rtol=1e-6, atol=1e-6)


def test_a_scripted_table_in_one_batch_replays_the_padded_batches(dfm):
  """The transition experiment's path: clip p of a scripted table holds rollout p's q* and reference features at
  control step k; played from the same pose, all in one batch, it gives the q that the env's own table gave in
  batches of 2 with padding."""
  env, policy, _, (_, steps) = dfm
  frames = STARTS[:, None] + np.arange(STEPS + 1)
  at = lambda name: np.asarray(getattr(env.table, name))[CLIPS[:, None], frames]
  latents = np.stack([at(name) for name in ("phase", "frequency", "amplitude", "offset")], axis=2)
  features = policy_io.latent_features(*(jnp.asarray(latents[:, :, i]) for i in range(4)), jnp)  # as the env does
  table = reference.scripted_table(at("q_star"), features, latents)
  pose = (at("q_ref")[:, 0], at("qvel_ref")[:, 0])
  first_s, steps_s = rollout.rollout(env, policy, np.arange(3), STEPS, start_pose=pose, record=rollout.joints_and_done,
                                     table=table)
  np.testing.assert_array_equal(first_s["q"], pose[0])
  np.testing.assert_array_equal(first_s["qd"], pose[1])
  np.testing.assert_array_equal(steps_s["q"], steps["qpos"][:, :, 7:])
  np.testing.assert_array_equal(steps_s["done"], steps["done"])


def test_commands_and_start_poses_reach_the_env():
  env = tiny.tiny_env("dfm", task="locomotion", command_resample_mean_s=float("inf"))
  policy = untrained.random_policy(env.observation_size)[1]
  commands = np.zeros((2, STEPS, 3), np.float32)
  commands[0, :, 0] = 0.4
  commands[1, 3:, 0] = -0.3
  q_ref = np.asarray(env.table.q_ref)[:, 0]
  pose = (q_ref + 0.05, np.full_like(q_ref, 0.2))
  first, steps = rollout.rollout(env, policy, [0, 1], STEPS, commands=commands, start_pose=pose, record=_commanded)
  np.testing.assert_array_equal(first["q"], pose[0])
  np.testing.assert_array_equal(first["qd"], pose[1])
  np.testing.assert_array_equal(steps["yaw_rate_cmd"], commands[..., 0])
  np.testing.assert_array_equal(steps["observed"], commands[..., 0])
  with pytest.raises(ValueError, match="commands"):
    rollout.rollout(env, policy, [0, 1], STEPS, commands=commands[:, 1:])


def test_a_start_from_a_whole_state_replays_the_start_on_joints(dfm):
  """A start pose given as whole MuJoCo states (qpos [nq], qvel [nv], as state_and_done records them) that are the
  env's own placement of a joint pose plays as the start on those joints did; a state recorded mid-rollout is
  taken as it is, root included; a start pose of neither shape is refused."""
  env, policy, _, (first, steps) = dfm
  q0, qd0 = np.asarray(env.table.q_ref)[CLIPS, STARTS], np.asarray(env.table.qvel_ref)[CLIPS, STARTS]
  qpos, qvel = (np.asarray(x) for x in jax.jit(jax.vmap(env.placed_state))(q0, qd0))
  np.testing.assert_array_equal(qpos, first["qpos"])
  first_w, steps_w = rollout.rollout(env, policy, CLIPS, STEPS, starts=STARTS, start_pose=(qpos, qvel),
                                     record=rollout.state_and_done)
  np.testing.assert_array_equal(first_w["qpos"], first["qpos"])
  np.testing.assert_array_equal(steps_w["qpos"], steps["qpos"])
  mid = (steps_w["qpos"][:, 2], steps_w["qvel"][:, 2])
  first_m, _ = rollout.rollout(env, policy, CLIPS, 1, starts=STARTS, start_pose=mid, record=rollout.state_and_done)
  np.testing.assert_array_equal(first_m["qpos"], mid[0])
  np.testing.assert_array_equal(first_m["qvel"], mid[1])
  with pytest.raises(ValueError, match="start_pose"):
    rollout.rollout(env, policy, CLIPS, 1, start_pose=(qpos, qvel[:, :-1]))
