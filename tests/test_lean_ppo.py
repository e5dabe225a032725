"""The lean trainer (`ppo.trainer=lean`, lean_ppo.py) on the tiny task, through train_dance like brax's: it learns
(brax's deterministic evaluator before training and after the first epoch), a killed run resumes from its checkpoint
to the planned total, and its policy folder loads like brax's."""

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from brax.envs import base as brax_base
from brax.training.acme import running_statistics, specs

from dfm_jax.experiments import train_dance
from dfm_jax.learning import config as cfg_lib
from dfm_jax.learning import lean_ppo
from dfm_jax.learning import policy as policy_lib
from dfm_jax.learning import train as train_lib

LEAN = ["--tiny", "--conditioning", "deepmimic", "--set", "ppo.trainer=lean"]


@pytest.fixture(scope="module")
def tiny_lean_run(tmp_path_factory, run_in_fresh_process):
  """(run folder, summary after one epoch, summary after resuming to the planned total). In fresh processes, as
  every run of the tiny lean task, so that they share its compiled programs (tests/conftest.py)."""
  out = tmp_path_factory.mktemp("tiny_lean")
  run_in_fresh_process(["-m", "dfm_jax.experiments.train_dance", "--out", str(out), "--max-epochs", "1"] + LEAN, out)
  first = json.loads((out / "summary.json").read_text())
  run_in_fresh_process(["-m", "dfm_jax.experiments.train_dance", "--out", str(out)] + LEAN, out)
  return out, first, json.loads((out / "summary.json").read_text())


@pytest.mark.slow
def test_lean_first_epoch_beats_untrained_policy(tiny_lean_run):
  _, first, _ = tiny_lean_run
  before, after = first["eval_before"], first["eval_after"]
  assert before["episode_length"] == after["episode_length"] == 20.0, first  # No falls: rewards compare.
  assert after["imitation_per_step"] > before["imitation_per_step"] + 0.08, first
  assert after["episode_reward"] > 1.1 * before["episode_reward"], first
  # Episode metrics are averaged on the device over the episodes that ended in the epoch: every one ran 20 steps.
  assert first["episode_length"] == 20.0 and 0.0 < first["imitation_reward"] <= 1.0, first


@pytest.mark.slow
def test_lean_resume_continues_from_the_checkpoint_to_total(tiny_lean_run):
  out, first, resumed = tiny_lean_run
  _, ppo = train_dance.configs("deepmimic", "tiny", None)
  plan = train_lib.plan_epochs(ppo)
  assert first["env_steps"] == plan.epoch_steps and resumed["resumed_from_step"] == plan.epoch_steps
  assert resumed["env_steps"] == plan.total_steps and resumed["complete"]
  assert sorted(int(p.name) for p in (out / "checkpoints").iterdir()) == [
      plan.epoch_steps * (i + 1) for i in range(plan.num_epochs)]
  # The resumed session starts from the first one's policy, not a fresh one.
  assert resumed["eval_before"]["imitation_per_step"] > first["eval_before"]["imitation_per_step"] + 0.05
  assert json.loads((out / train_lib.CONFIG_FILE).read_text())["ppo"]["trainer"] == "lean"


@pytest.mark.slow
def test_lean_policy_folder_loads_like_brax(tiny_lean_run):
  out, _, _ = tiny_lean_run
  policy, env_cfg, meta = policy_lib.load_policy(out / "policy")
  assert env_cfg.conditioning == "deepmimic" and meta["step"] > 0
  params = policy_lib.load_params(out / "policy")
  obs_size = params[0].mean.shape[0]
  action, _ = jax.jit(policy)(np.zeros((3, obs_size), np.float32), jax.random.PRNGKey(0))
  assert action.shape == (3, 14) and np.all(np.isfinite(action)) and np.all(np.abs(action) <= 1.0)


def test_trainer_and_unsupported_options_are_refused():
  with pytest.raises(ValueError, match="PPOConfig.trainer"):
    cfg_lib.PPOConfig(trainer="purejax")
  with pytest.raises(ValueError, match="bootstrap_on_timeout"):
    lean_ppo.make_sgd_fn(None, None, cfg_lib.PPOConfig(trainer="lean", bootstrap_on_timeout=True))


def test_network_precision_reaches_the_networks_matmuls_only_in_the_lean_trainer():
  with pytest.raises(ValueError, match="needs the lean trainer"):
    cfg_lib.PPOConfig(network_precision="tensorfloat32")
  with pytest.raises(ValueError, match="PPOConfig.network_precision"):
    cfg_lib.PPOConfig(trainer="lean", network_precision="bf16")
  network = cfg_lib.NetworkConfig(hidden=(8, 8))
  nets = lean_ppo.make_networks(5, 3, cfg_lib.PPOConfig(), policy_lib.network_factory(network.hidden,
                                                                                     network.init_noise_std))
  params = nets.policy_network.init(jax.random.PRNGKey(0))
  normalizer = running_statistics.init_state(specs.Array((5,), np.dtype("float32")))
  obs = np.zeros((2, 5), np.float32)

  def lowered(precision):  # the policy forward pass as the unroll and the loss trace it
    ppo = cfg_lib.PPOConfig(trainer="lean", network_precision=precision)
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
  ppo = cfg_lib.PPOConfig(trainer="lean", num_envs=num_envs, batch_size=num_envs, num_minibatches=1,
                          unroll_length=length)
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
