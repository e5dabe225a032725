"""The trainer's pieces (lean_ppo.py) at the smallest sizes: network precision reaching the networks' matmuls only,
the normaliser's types, the reset pool's refill once per unroll, and the finite-value check. That it learns, resumes
and writes loadable policies is tested on the tiny task in test_train_dance.py (one run, shared)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from brax.envs import base as brax_base
from brax.training.acme import running_statistics, specs

from dfm_jax.learning import config as cfg_lib
from dfm_jax.learning import lean_ppo
from dfm_jax.learning import policy as policy_lib


def test_non_finite_losses_gradients_and_parameters_are_named():
  params = [{"w": np.ones(3, np.float32)}, {"step": np.int32(2)}]
  assert lean_ppo.non_finite({"total_loss": np.float32(1.0), "grad_norm": np.float32(3.0)}, params) == []
  bad = lean_ppo.non_finite({"total_loss": np.float32(np.nan), "grad_norm": np.float32(np.inf)},
                            [{"w": np.array([1.0, np.nan], np.float32)}])
  assert bad == ["total_loss", "grad_norm", "parameters"]
  assert "in the epoch ending at env step 12,800" in str(lean_ppo.NonFiniteError(12_800, bad))


def test_network_precision_reaches_the_networks_matmuls_only():
  network = cfg_lib.NetworkConfig(hidden=(8, 8))
  nets = lean_ppo.make_networks(5, 3, cfg_lib.PPOConfig(), policy_lib.network_factory(network.hidden,
                                                                                     network.init_noise_std))
  params = nets.policy_network.init(jax.random.PRNGKey(0))
  normalizer = running_statistics.init_state(specs.Array((5,), np.dtype("float32")))
  obs = np.zeros((2, 5), np.float32)

  def lowered(precision):  # the policy forward pass as the unroll and the loss trace it
    ppo = cfg_lib.PPOConfig(network_precision=precision)
    forward = lean_ppo.at_network_precision(nets.policy_network.apply, ppo)
    return jax.jit(forward).lower(normalizer, params, obs).as_text()
  tf32, highest = lowered("tensorfloat32"), lowered("highest")
  assert tf32.count("precision = [HIGH, HIGH]") == 3, tf32  # TF32 is XLA's HIGH: all three layers
  assert "precision = [HIGHEST, HIGHEST]" in highest and "[HIGH, HIGH]" not in highest


def test_fresh_normaliser_has_the_types_that_an_epoch_returns():
  """brax's evaluator is traced on the params before training and after each epoch: equal types, one trace."""
  fresh = lean_ppo.fresh_normalizer(5)
  trained = jax.jit(running_statistics.update)(fresh, np.ones((3, 5), np.float32))  # as an epoch returns it
  types = lambda tree: jax.tree.map(jax.typeof, jax.device_get(tree))  # shape, dtype and weak type of each leaf
  assert types(fresh) == types(trained)
  assert types(fresh) != types(running_statistics.init_state(specs.Array((5,), np.dtype("float32"))))  # brax's


class _RefillCountingEnv:
  """A batched stand-in env for the unroll: obs = steps since the last refill_reset_pool; info counts refills."""

  def step(self, state, action):
    since = state.info["since_refill"] + 1
    return state.replace(obs=since[:, None].astype(jnp.float32) + 0.0 * action[:, :1],
                         info={**state.info, "since_refill": since})

  def refill_reset_pool(self, state):
    return state.replace(info={**state.info, "refills": state.info["refills"] + 1,
                               "since_refill": jnp.zeros_like(state.info["since_refill"])})


def test_lean_unroll_refills_the_reset_pool_once_before_its_steps():
  """An env with refill_reset_pool (FullResetWrapper with env.reset_pool_refill=iteration) gets it called once per
  unroll, before the unroll's first step."""
  num_envs, length = 2, 3
  ppo = cfg_lib.PPOConfig(num_envs=num_envs, batch_size=num_envs, num_minibatches=1, unroll_length=length)
  zeros = jnp.zeros(num_envs)
  state = brax_base.State(pipeline_state=None, obs=jnp.full((num_envs, 1), 7.0), reward=zeros, done=zeros,
                          metrics={}, info={"truncation": zeros, "episode_metrics": {}, "episode_done": zeros,
                                            "refills": jnp.zeros(num_envs, jnp.int32),
                                            "since_refill": jnp.full(num_envs, 7, jnp.int32)})
  nets = lean_ppo.make_networks(1, 1, ppo, policy_lib.network_factory((4,), 1.0))
  unroll = jax.jit(lean_ppo.make_unroll_fn(_RefillCountingEnv(), nets, ppo))
  normalizer, params = lean_ppo.fresh_normalizer(1), nets.policy_network.init(jax.random.PRNGKey(0))
  after, data = unroll(state, normalizer, params, jax.random.PRNGKey(1))
  np.testing.assert_array_equal(np.asarray(after.info["refills"]), 1)
  # The transitions (num_envs x length) see the steps counted from the refill: 1, 2, 3 (7 before it).
  np.testing.assert_array_equal(np.asarray(data.next_observation)[..., 0], [[1, 2, 3]] * num_envs)
  again, _ = unroll(after, normalizer, params, jax.random.PRNGKey(2))
  np.testing.assert_array_equal(np.asarray(again.info["refills"]), 2)


class _PointEnv(brax_base.Env):
  """A 1-D point that must move to the origin: reward -x^2 (episodes of brax's EpisodeWrapper)."""

  @property
  def observation_size(self):
    return 1

  @property
  def action_size(self):
    return 1

  @property
  def backend(self):
    return "none"

  def reset(self, rng):
    x = jax.random.uniform(rng, (1,), minval=-1.0, maxval=1.0)
    return brax_base.State(pipeline_state=None, obs=x, reward=jnp.zeros(()), done=jnp.zeros(()), metrics={},
                           info={})

  def step(self, state, action):
    x = jnp.clip(state.obs + 0.1 * action, -2.0, 2.0)
    return state.replace(obs=x, reward=-jnp.sum(x**2), done=jnp.zeros(()))


def test_trainer_learns_a_point_task_reuses_its_programs_and_stops_on_non_finite_values():
  """lean_ppo.train end to end on a stand-in env (seconds to compile): the evaluation reward rises, a second run
  with the same program key compiles nothing and learns alike, and a learning rate of 1e6 stops with NonFiniteError
  before the diverged params reach on_epoch."""
  from brax.envs.wrappers import training as brax_wrappers  # pylint: disable=import-outside-toplevel
  ppo = cfg_lib.PPOConfig(num_timesteps=40_000, episode_length=20, num_envs=32, batch_size=32, num_minibatches=4,
                          unroll_length=8, num_updates_per_batch=2, learning_rate=3e-3, entropy_cost=1e-3,
                          discounting=0.9, learning_rate_schedule="NONE", num_evals=3, num_eval_envs=32,
                          run_evals=True)
  factory = policy_lib.network_factory((16,), 1.0)
  wrap = lambda env, episode_length, action_repeat: brax_wrappers.wrap(env, episode_length, action_repeat)

  def run(config, key="point"):
    seen, lines = [], []
    lean_ppo.train(_PointEnv(), wrap, factory, config, lambda step, params, m: seen.append((step, m)),
                   log=lines.append, program_key=key)
    return seen, lines
  seen, lines = run(ppo)
  step = cfg_lib.plan_epochs(ppo).epoch_steps
  assert [s for s, _ in seen] == [0, step, 2 * step] and lines[0].startswith("compiling the training epoch")
  rewards = [m["eval/episode_reward"] for _, m in seen]
  assert rewards[-1] > rewards[0] + 0.5, rewards
  assert all(np.isfinite(m["training/grad_norm"]) for _, m in seen[1:])
  again, lines = run(ppo)
  assert lines == ["training epoch compiled earlier in this process: reusing it"]
  np.testing.assert_allclose([m["eval/episode_reward"] for _, m in again], rewards, rtol=1e-4)
  seen = []
  with pytest.raises(lean_ppo.NonFiniteError, match=f"in the epoch ending at env step {step:,d}") as error:
    lean_ppo.train(_PointEnv(), wrap, factory, ppo.replace(learning_rate=1e6, max_grad_norm=1e9),
                   lambda step, params, m: seen.append(step), log=lambda _: None, program_key="point")
  assert seen == [0] and error.value.step == step  # The evaluation before training only.


class _TargetEnv(_PointEnv):
  """_PointEnv moving to the target its table holds, with DanceEnv's with_table: the table an input, not a constant."""

  def __init__(self, table):
    self.table = table

  def with_table(self, table):
    return _TargetEnv(table)

  def step(self, state, action):
    x = jnp.clip(state.obs + 0.1 * action, -2.0, 2.0)
    return state.replace(obs=x, reward=-jnp.sum((x - self.table) ** 2), done=jnp.zeros(()))


def test_the_epoch_takes_the_envs_table_as_an_argument():
  """make_training_fns' epoch reads the env's table from its argument: one compiled program serves two tables of one
  shape, each giving its own rewards, and the table's values are no constant of the program."""
  from brax.envs.wrappers import training as brax_wrappers  # pylint: disable=import-outside-toplevel
  ppo = cfg_lib.PPOConfig(episode_length=4, num_envs=8, batch_size=8, num_minibatches=2, unroll_length=4,
                          num_updates_per_batch=1, learning_rate_schedule="NONE")
  nets = lean_ppo.make_networks(1, 1, ppo, policy_lib.network_factory((8,), 1.0))
  optimizer = lean_ppo.make_optimizer(ppo)
  wrap = lambda env, episode_length, action_repeat: brax_wrappers.wrap(env, episode_length, action_repeat)
  target = jnp.array([0.123456], jnp.float32)
  reset, epoch, arrays = lean_ppo.make_training_fns(_TargetEnv(target), wrap, nets, optimizer, ppo, iterations=1)
  assert arrays is target
  state = lean_ppo.init_state(lambda keys: reset(keys, arrays), nets, optimizer, ppo, jax.random.PRNGKey(0))
  lowered = jax.jit(epoch).lower(state, arrays)
  assert "0.123456" not in lowered.as_text()
  compiled = lowered.compile()
  rewards = [float(compiled(state, jnp.array([t], jnp.float32))[2]["episode/sum_reward"]) for t in (0.0, 1.5)]
  assert rewards[1] < rewards[0] < 0.0, rewards
  assert lean_ppo.env_arrays(_PointEnv())[0] == ()  # an env without a table: nothing to pass
