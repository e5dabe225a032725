"""The lean trainer (`ppo.trainer=lean`, lean_ppo.py) on the tiny task, through train_dance like brax's: it learns
(brax's deterministic evaluator before training and after the first epoch), a killed run resumes from its checkpoint
to the planned total, and its policy folder loads like brax's."""

import json
import os
import subprocess
import sys

import jax
import numpy as np
import pytest
from brax.training.acme import running_statistics, specs

from dfm_jax.experiments import train_dance
from dfm_jax.learning import config as cfg_lib
from dfm_jax.learning import lean_ppo
from dfm_jax.learning import policy as policy_lib
from dfm_jax.learning import train as train_lib

LEAN = ["--tiny", "--conditioning", "deepmimic", "--set", "ppo.trainer=lean"]


@pytest.fixture(scope="module")
def tiny_lean_run(tmp_path_factory):
  """(run folder, summary after one epoch, summary after resuming to the planned total)."""
  out = tmp_path_factory.mktemp("tiny_lean")
  assert train_dance.main(["--out", str(out), "--max-epochs", "1"] + LEAN) == 0
  first = json.loads((out / "summary.json").read_text())
  assert train_dance.main(["--out", str(out)] + LEAN) == 0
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


# On 2 host devices (argv[1]: a run folder): the tiny run with its 16 envs split 8 + 8, then one SGD step of the lean
# trainer under shard_map against the 1-device step, and the refusal of an indivisible num_envs.
_TWO_DEVICE_SCRIPT = """
import sys
import jax, jax.numpy as jnp, numpy as np
from brax.training import types
from brax.training.agents.ppo import losses as ppo_losses
from brax.training.acme import running_statistics, specs
from jax.sharding import PartitionSpec as P
from dfm_jax.experiments import train_dance
from dfm_jax.learning import config as cfg_lib, lean_ppo, policy as policy_lib
assert jax.local_device_count() == 2, jax.devices()
assert train_dance.main(["--out", sys.argv[1], "--max-epochs", "1", "--tiny", "--conditioning", "deepmimic",
                         "--set", "ppo.trainer=lean"]) == 0

# One pass of one minibatch (entropy off, so the loss key does not matter) on 8 trajectories of 5 steps.
ppo = cfg_lib.PPOConfig(trainer="lean", num_envs=8, batch_size=8, num_minibatches=1, num_updates_per_batch=1,
                        entropy_cost=0.0)
nets = lean_ppo.make_networks(5, 3, ppo, policy_lib.network_factory((8, 8), 1.0))
optimizer = lean_ppo.make_optimizer(ppo)
k = jax.random.split(jax.random.PRNGKey(0), 8)
rows, T = 8, 5
params = ppo_losses.PPONetworkParams(policy=nets.policy_network.init(k[6]), value=nets.value_network.init(k[7]))
normalizer = running_statistics.init_state(specs.Array((5,), jnp.dtype("float32")))
observation = jax.random.normal(k[0], (rows, T, 5))
# The first half was acted by the current policy (KL 0: adaptive KL would raise the learning rate), the second by a
# distant one (it would lower it): only their average gives both devices one learning rate.
behaviour = nets.policy_network.apply(normalizer, params.policy, observation).at[rows // 2:].add(3.0)
data = types.Transition(
    observation=observation, action=jnp.tanh(jax.random.normal(k[1], (rows, T, 3))),
    reward=jax.random.uniform(k[2], (rows, T)), discount=jnp.ones((rows, T)),
    next_observation=jax.random.normal(k[3], (rows, T, 5)),
    extras={"policy_extras": {"raw_action": jax.random.normal(k[4], (rows, T, 3)),
                              "log_prob": -jax.random.uniform(k[5], (rows, T)),
                              "distribution_params": behaviour},
            "state_extras": {"truncation": jnp.zeros((rows, T))}})
args = (optimizer.init(params), params, normalizer)
one_device = jax.jit(lean_ppo.make_sgd_fn(nets, optimizer, ppo))
# Each device returns its own copy of the parameters, optimiser state and normaliser (stacked along a new axis 0).
copies = lambda *a: jax.tree.map(lambda x: x[None], lean_ppo.make_sgd_fn(nets, optimizer, ppo,
                                                                         lean_ppo.DEVICE_AXIS)(*a)[:3])
on_two = jax.jit(lean_ppo.per_device(copies, in_specs=(P(), P(), P(), P(lean_ppo.DEVICE_AXIS), P()),
                                     out_specs=P(lean_ppo.DEVICE_AXIS)))
close = lambda a, b: jax.tree.all(jax.tree.map(lambda x, y: np.allclose(x, y, rtol=1e-5, atol=1e-6), a, b))
device = lambda tree, i: jax.tree.map(lambda x: x[i], tree)
statistics = lambda n: (n.mean, n.std)
# Each device holding a copy of the batch takes the step one device takes on it.
twice = jax.tree.map(lambda x: jnp.concatenate([x, x]), data)
reference, got = one_device(*args, data, k[0]), device(on_two(*args, twice, k[0]), 0)
assert close(got[:2], reference[:2]) and close(statistics(got[2]), statistics(reference[2]))
# Two different halves: both devices end with the same parameters, optimiser state and normaliser (the averages),
# the normaliser counts the whole batch, and the step is neither half's alone.
both = on_two(*args, data, k[0])
split = device(both, 0)
assert close(split, device(both, 1))
whole = running_statistics.update(normalizer, data.observation)
assert close(statistics(split[2]), statistics(whole)) and int(split[2].count) == int(whole.count) == rows * T
half = one_device(*args, jax.tree.map(lambda x: x[:rows // 2], data), k[0])
assert not close(split[1], half[1])

try:
  lean_ppo.check_devices(ppo.replace(num_envs=15, batch_size=15))
  raise SystemExit("num_envs 15 on 2 devices was accepted")
except ValueError as e:
  assert "PPOConfig.num_envs = 15" in str(e) and "2 local devices" in str(e), e
print("ok")
"""


@pytest.mark.slow
def test_lean_trains_on_two_devices(tmp_path):
  """The lean trainer splits the envs over both host devices, learns, and its SGD step averages across them."""
  out = tmp_path / "run"
  env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=2", JAX_PLATFORMS="cpu")
  result = subprocess.run([sys.executable, "-c", _TWO_DEVICE_SCRIPT, str(out)], env=env, capture_output=True,
                          text=True, timeout=900)
  assert result.returncode == 0 and result.stdout.strip().endswith("ok"), result.stdout[-2000:] + result.stderr[-4000:]
  summary = json.loads((out / "summary.json").read_text())
  assert summary["env_steps"] > 0 and (out / "policy" / "policy_meta.json").exists(), summary
  before, after = summary["eval_before"], summary["eval_after"]
  assert after["imitation_per_step"] > before["imitation_per_step"] + 0.05, summary
