"""Untrained tiny pieces for tests and `--tiny` runs: a tiny PAE, a random brax PPO policy, a bundle of both.

Never a stand-in for the committed models: the experiments say 'tiny, untrained' in their summaries when used.
"""

from typing import Any, Sequence

import jax
import jax.numpy as jnp

from dfm_jax import policy_io, robots
from dfm_jax.inference import bundle as bundle_lib
from dfm_jax.inference.numpy_pae import NumpyPAE


def tiny_pae(seed: int = 0, window: int = 100, hidden: tuple[int, ...] = (8,), channels: int = 8,
             robot: str = robots.DEFAULT_ROBOT) -> Any:
  """rep.init_model with a tiny config for `robot`'s joints and perturbed batch statistics (so BN folding is
  exercised)."""
  from dfm_jax import representation as rep  # pylint: disable=import-outside-toplevel
  spec = robots.load_robot(robot)
  config = rep.PAEConfig(window=window, hidden=hidden, channels=channels, state_dim=spec.num_joints)
  model = rep.init_model(config, jax.random.PRNGKey(seed))
  key = jax.random.PRNGKey(seed + 1)
  stats = jax.tree.map(lambda x: x + 0.2 * jax.random.uniform(key, x.shape), model.variables["batch_stats"])
  return model.replace(variables={"params": model.variables["params"], "batch_stats": stats},
                       state_mean=jnp.asarray(spec.home_qpos, jnp.float32),
                       state_std=jnp.full(spec.num_joints, 0.3, jnp.float32))


def random_policy(observation_size: int, seed: int = 0, hidden: Sequence[int] = (32, 32),
                  action_size: int = robots.load_robot().num_joints) -> tuple[Any, Any]:
  """(brax PPO params (normalizer, policy, value), deterministic inference fn) of an untrained ELU MLP with a
  non-trivial observation normaliser, acting on `action_size` joints (aibo's 14 by default)."""
  from brax.training import acme  # pylint: disable=import-outside-toplevel
  from brax.training.acme import running_statistics  # pylint: disable=import-outside-toplevel
  from brax.training.agents.ppo import networks as ppo_networks  # pylint: disable=import-outside-toplevel
  from dfm_jax.learning import policy as policy_lib  # pylint: disable=import-outside-toplevel
  net = policy_lib.network_factory(tuple(hidden))(observation_size, action_size,
                                                  preprocess_observations_fn=running_statistics.normalize)
  k_pol, k_val, k_norm = jax.random.split(jax.random.PRNGKey(seed), 3)
  normalizer = running_statistics.init_state(acme.specs.Array((observation_size,), jnp.dtype("float32")))
  mean = 0.1 * jax.random.normal(k_norm, (observation_size,))
  normalizer = normalizer.replace(mean=mean, std=jnp.full((observation_size,), 1.5))
  params = (normalizer, net.policy_network.init(k_pol), net.value_network.init(k_val))
  inference = ppo_networks.make_inference_fn(net)(params, deterministic=True)
  return params, inference


def tiny_bundle(dances: Sequence[str] = ("head_bob", "side_sway", "bounce"), seed: int = 0,
                env_config: Any = None) -> tuple[bundle_lib.ControllerBundle, Any, Any]:
  """(bundle, PAE model, brax params) of a tiny untrained PAE + random policy over a few library dances of the env
  config's robot (default aibo)."""
  from dfm_jax.learning.config import DanceEnvConfig  # pylint: disable=import-outside-toplevel
  env_config = env_config or DanceEnvConfig()
  spec = env_config.spec
  model = tiny_pae(seed, robot=spec.name)
  obs_size = policy_io.observation_size("dfm", model.config.channels, spec=spec)
  params, _ = random_policy(obs_size, seed, action_size=spec.num_joints)
  policy = bundle_lib.NumpyPolicy.from_brax_params(params)
  b = bundle_lib.make_bundle(NumpyPAE.from_model(model), policy, env_config,
                             bundle_lib.dance_tracks(dances, spec.name), {"tiny_untrained": True})
  return b, model, params
