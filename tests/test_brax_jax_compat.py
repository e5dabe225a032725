"""brax 0.14.2's ppo.train runs on this jax once dfm_jax.learning.brax_jax_compat is imported."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from dfm_jax.learning import brax_jax_compat


def test_replicates_on_a_leading_device_axis():
  tree = {"w": np.arange(6.0).reshape(2, 3), "step": 3}
  devices = jax.local_devices()
  out = brax_jax_compat.device_put_replicated(tree, devices)
  assert out["w"].shape == (len(devices), 2, 3)
  np.testing.assert_array_equal(np.asarray(out["w"][0]), tree["w"])
  assert int(out["step"][0]) == 3
  assert jax.device_put_replicated is not None  # installed (or original kept)
  # pmap consumes it as replicated input.
  summed = jax.pmap(lambda t: t["w"].sum())(out)
  assert float(summed[0]) == pytest.approx(15.0)


def test_mesh_axis_matches_brax_pmap_axis():
  """Outputs of brax's pmapped epoch carry its axis name; the replicated input must too, or epoch 2 recompiles."""
  from brax.training.agents.ppo import train as ppo
  assert brax_jax_compat.PMAP_AXIS == ppo._PMAP_AXIS_NAME  # pylint: disable=protected-access
  out = brax_jax_compat.device_put_replicated(np.zeros(2), jax.local_devices())
  assert out.sharding.mesh.axis_names == (ppo._PMAP_AXIS_NAME,)  # pylint: disable=protected-access


@pytest.mark.slow
def test_tiny_ppo_train_runs_and_learns():
  """A 1-D point must move to the origin: reward -x^2. PPO must raise the eval reward."""
  from brax.envs.base import Env, State
  from brax.training.agents.ppo import networks as ppo_networks
  from brax.training.agents.ppo import train as ppo

  class PointEnv(Env):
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
      return State(pipeline_state=None, obs=x, reward=jnp.zeros(()), done=jnp.zeros(()), metrics={}, info={})

    def step(self, state, action):
      x = jnp.clip(state.obs + 0.1 * action, -2.0, 2.0)
      return state.replace(obs=x, reward=-jnp.sum(x**2), done=jnp.zeros(()))

  rewards = []
  make_policy, params, _ = ppo.train(
      environment=PointEnv(), num_timesteps=60_000, episode_length=20, num_envs=32, batch_size=32,
      num_minibatches=4, unroll_length=8, num_updates_per_batch=2, learning_rate=3e-3, entropy_cost=1e-3,
      discounting=0.9, num_evals=3, num_eval_envs=32, seed=0,
      network_factory=functools.partial(ppo_networks.make_ppo_networks, policy_hidden_layer_sizes=(16,),
                                        value_hidden_layer_sizes=(16,)),
      progress_fn=lambda step, metrics: rewards.append(float(metrics["eval/episode_reward"])))
  assert len(rewards) == 3 and all(np.isfinite(rewards))
  assert rewards[-1] > rewards[0] + 0.5, rewards
  policy = make_policy(params, deterministic=True)
  action, _ = policy(jnp.array([1.0]), jax.random.PRNGKey(0))
  assert float(action[0]) < 0.0  # pushes a positive x back towards 0


_TWO_DEVICE_SCRIPT = """
import jax, jax.numpy as jnp, numpy as np
from dfm_jax.learning import brax_jax_compat
assert jax.local_device_count() == 2, jax.devices()
out = jax.device_put_replicated({"w": jnp.arange(3.0)}, jax.local_devices())
assert out["w"].shape == (2, 3) and len(out["w"].addressable_shards) == 2
assert [s.device for s in out["w"].addressable_shards] == jax.local_devices()
total = jax.pmap(lambda t: jax.lax.psum(t["w"].sum(), "d"), axis_name="d")(out)
assert np.allclose(np.asarray(total), [6.0, 6.0]), total
print("ok")
"""


def test_replicates_over_two_host_devices():
  """brax pmaps over all local devices: the shim must give one shard per device (issue #8, on CPU)."""
  import os
  import subprocess
  import sys
  env = dict(os.environ, JAX_PLATFORMS="cpu",
             XLA_FLAGS=f"{os.environ.get('XLA_FLAGS', '')} --xla_force_host_platform_device_count=2")
  result = subprocess.run([sys.executable, "-c", _TWO_DEVICE_SCRIPT], env=env, capture_output=True, text=True,
                          timeout=120)
  assert result.returncode == 0 and "ok" in result.stdout, result.stderr[-2000:]
