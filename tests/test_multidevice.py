"""Training on several local devices (issue #8), on CPU: subprocesses with 2 host devices, since JAX fixes its device
count at start-up (XLA_FLAGS=--xla_force_host_platform_device_count=N)."""

import csv
import json
import os
import pathlib
import subprocess
import time

import jax
import numpy as np
import pytest

from dfm_jax import representation as rep
from dfm_jax.learning import tiny

ROOT = pathlib.Path(__file__).resolve().parents[1]
TIMEOUT_S = 900
# The tiny PAE's sizes; a few steps (batch 50, Table I's, splits over 2 devices), the loss recorded at each.
TINY_PAE = rep.PAEConfig(window=tiny.TINY_PAE_WINDOW, hidden=tiny.TINY_PAE_HIDDEN, iterations=5, val_every=1,
                         checkpoint_every=5)


@pytest.fixture(scope="module")
def run_on_host_devices(run_in_fresh_process):
  """`run_on_host_devices(args, num_devices)`: `python *args` in a fresh process with that many host CPU devices."""
  def run(args: list[str], num_devices: int) -> subprocess.CompletedProcess:
    env = dict(JAX_PLATFORMS="cpu",
               XLA_FLAGS=f"{os.environ.get('XLA_FLAGS', '')} --xla_force_host_platform_device_count={num_devices}",
               JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="1")
    start = time.perf_counter()
    result = run_in_fresh_process(args, ROOT, env=env, timeout_s=TIMEOUT_S)
    print(f"{' '.join(args[:3])}... on {num_devices} host devices: {time.perf_counter() - start:.1f} s")
    return result
  return run


# Trains the PAEConfig of argv[2] (JSON) on 2 host devices and saves its parameters and losses to argv[1]; also checks
# that the step is partitioned (gradients all-reduced across devices) and that an indivisible batch size is refused.
_TWO_DEVICE_PAE_SCRIPT = """
import json, sys
import jax, jax.numpy as jnp, numpy as np
from dfm_jax import representation as rep
from dfm_jax.learning import tiny
from dfm_jax.representation import data, training
assert jax.local_device_count() == 2, jax.devices()
cfg, clips = rep.PAEConfig.from_json(json.loads(sys.argv[2])), tiny.tiny_clips()
result = rep.train(cfg, clips, progress=False)
leaves = jax.tree.leaves(result.model.variables)
assert all(len(x.sharding.device_set) == 2 for x in leaves), [x.sharding for x in leaves]
assert result.timing["num_devices"] == 2
sharding = training.batch_sharding(cfg)
mean, std = data.state_statistics(clips, cfg)
args = jax.device_put((training.init_train_state(cfg), data.build_bank(clips, cfg, mean, std), std),
                      training._replicated(sharding))
hlo = training._train_step.lower(*args, jnp.uint32(0), training._step_config(cfg), sharding).compile().as_text()
assert "all-reduce" in hlo, "the step is not split over the devices"
try:
  training.batch_sharding(cfg.replace(batch_size=51))
  raise SystemExit("batch_size 51 on 2 devices was accepted")
except ValueError as e:
  assert "PAEConfig.batch_size=51" in str(e) and "2 local devices" in str(e), e
np.savez(sys.argv[1], *[np.asarray(x) for x in leaves], losses=np.array([h["loss"] for h in result.history]))
print("ok")
"""


@pytest.mark.slow
def test_pae_training_on_two_devices_matches_one_device(tmp_path, run_on_host_devices):
  """The batch split over 2 devices gives the 1-device parameters: BatchNorm and the loss see the whole batch."""
  assert jax.local_device_count() == 1  # The in-process reference is the unsharded program.
  out = tmp_path / "two_devices.npz"
  run_on_host_devices(["-c", _TWO_DEVICE_PAE_SCRIPT, str(out), json.dumps(TINY_PAE.to_json())], num_devices=2)
  sharded = np.load(out)
  reference = rep.train(TINY_PAE, tiny.tiny_clips(), progress=False)
  losses = np.array([h["loss"] for h in reference.history])
  assert np.all(np.isfinite(sharded["losses"]))
  np.testing.assert_allclose(sharded["losses"], losses, rtol=1e-4)
  leaves = jax.tree.leaves(reference.model.variables)
  assert len(sharded.files) == len(leaves) + 1 and len(losses) == TINY_PAE.iterations
  # atol: conv biases ahead of a BatchNorm have zero true gradient, so they hold rounding noise that Adam scales up
  # to ~1e-6 (differently for each summation order); a tenth of one Adam step (lr) bounds it.
  for i, leaf in enumerate(leaves):
    np.testing.assert_allclose(sharded[f"arr_{i}"], np.asarray(leaf), rtol=1e-4, atol=0.1 * TINY_PAE.learning_rate)


# On 2 host devices (argv[1]: a run folder): the tiny run through train_dance with its 16 envs split 8 + 8 (and its
# reset pool drawn once per iteration, 4 resets, split 2 + 2), then one SGD step of the trainer under shard_map
# against the 1-device step, and the refusal of an indivisible num_envs.
_TWO_DEVICE_LEAN_SCRIPT = """
import json, sys
import jax, jax.numpy as jnp, numpy as np
from brax.training import types
from brax.training.agents.ppo import losses as ppo_losses
from brax.training.acme import running_statistics, specs
from jax.sharding import PartitionSpec as P
from dfm_jax.experiments import train_dance
from dfm_jax.learning import config as cfg_lib, lean_ppo, policy as policy_lib
assert jax.local_device_count() == 2, jax.devices()
# Without brax's evaluator (a program of its own; tests of train_dance cover it): learning shows in the training
# episodes of the tiny run's two epochs.
assert train_dance.main(["--out", sys.argv[1], "--tiny", "--conditioning", "deepmimic", "--no-eval",
                         "--set", "ppo.run_evals=false"]) == 0

# One pass of one minibatch (entropy off, so the loss key does not matter) on 8 trajectories of 5 steps.
ppo = cfg_lib.PPOConfig(num_envs=8, batch_size=8, num_minibatches=1, num_updates_per_batch=1,
                        entropy_cost=0.0, network_precision="highest")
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
config = json.load(open(sys.argv[1] + "/config.json"))
assert config["env"]["reset_pool_size"] == 4, config["env"]
print("ok")
"""


@pytest.mark.slow
def test_trains_on_two_devices(tmp_path, run_on_host_devices):
  """The trainer splits the envs (and the per-iteration reset pool) over both host devices, learns, reuses its epoch
  program, and its SGD step averages across them."""
  out = tmp_path / "run"
  result = run_on_host_devices(["-c", _TWO_DEVICE_LEAN_SCRIPT, str(out)], num_devices=2)
  assert result.stdout.strip().endswith("ok"), result.stdout[-2000:]
  summary = json.loads((out / "summary.json").read_text())
  assert summary["env_steps"] > 0 and (out / "policy" / "policy_meta.json").exists(), summary
  with (out / "metrics.csv").open() as f:
    rows = list(csv.DictReader(f))
  epochs = [float(row["imitation_per_step"]) for row in rows]
  assert len(epochs) == 2 and epochs[1] > epochs[0] + 0.03, epochs
  # The state that the first epoch returns is placed as the one it took: the second epoch compiles nothing.
  assert float(rows[1]["compile_s"]) < 0.5, rows[1]["compile_s"]
