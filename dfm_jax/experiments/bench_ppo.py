"""Where a PPO iteration's time goes: brax's training step taken apart, each part jitted and timed on its own.

    python -m dfm_jax.experiments.bench_ppo --out runs/bench_ppo.json --set ppo.num_envs=8192 ppo.batch_size=2048

One iteration of brax's PPO (`ppo/train.py`, `training_step`) is batch_size * num_minibatches / num_envs unrolls of
unroll_length env steps with the policy, then num_updates_per_batch passes of num_minibatches gradient steps, then a
host callback that hands the unroll's episode metrics to brax's logger (`log_training_metrics`, which train.py turns
on for its progress lines and the 0.9 gate). The parts are rebuilt from brax's public pieces (acting.generate_unroll,
ppo_losses.compute_ppo_loss, the adaptive-KL rule, running_statistics) with the run's PPOConfig and nets:
  env_s       the same env steps through the training wrappers, random actions, no policy
  unroll_s    the unroll with the policy (sampling, log-probs, transitions stacked as brax stacks them)
  sgd_s       the gradient steps and the normaliser update at the run's matmul precision (`highest`, as training)
  sgd_tf32_s  the same at TF32 (what the nets would cost if only the MJX physics kept `highest`)
  callback_s  the episode-metrics callback alone, on the unroll's data
  iteration_s the unroll and the gradient steps in one jitted program, no callback: what a PPO loop of our own,
              built from these pieces, would take per iteration
Each is the median of `--repeats` runs after one compiling run. unroll_s + sgd_s + callback_s is the iteration's
modelled cost (`iteration_model_s`); compare it and iteration_s with a measured iteration of brax's loop (`PPO
training env steps/s` in experiments/RESULTS.md: env steps per iteration / rate), and unroll_s with env_s for the
policy's share.
"""

import argparse
import functools
import os
import pathlib
import sys

os.environ.setdefault("XLA_FLAGS", "--xla_gpu_triton_gemm_any=true")
os.environ.setdefault("JAX_DEFAULT_MATMUL_PRECISION", "highest")

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import optax  # noqa: E402
from brax.training import acting, gradients  # noqa: E402
from brax.training import logger as brax_logger  # noqa: E402
from brax.training.acme import running_statistics, specs  # noqa: E402
from brax.training.agents.ppo import losses as ppo_losses  # noqa: E402
from brax.training.agents.ppo import networks as ppo_networks  # noqa: E402
from brax.training.agents.ppo import optimizer as ppo_optimizer  # noqa: E402

from dfm_jax import atomic, overrides  # noqa: E402
from dfm_jax.experiments import timing  # noqa: E402
from dfm_jax.learning import config as cfg_lib  # noqa: E402
from dfm_jax.learning import env as env_lib  # noqa: E402
from dfm_jax.learning import policy as policy_lib  # noqa: E402
from dfm_jax.learning import reference, testing  # noqa: E402

EXTRA_FIELDS = ("truncation", "episode_metrics", "episode_done")  # What brax's training step keeps of each state.


def _sgd_fn(nets: ppo_networks.PPONetworks, ppo: cfg_lib.PPOConfig, optimizer: optax.GradientTransformation):
  """num_updates_per_batch shuffled passes of num_minibatches gradient steps, then the normaliser update."""
  loss = functools.partial(ppo_losses.compute_ppo_loss, ppo_network=nets, entropy_cost=ppo.entropy_cost,
                           discounting=ppo.discounting, reward_scaling=ppo.reward_scaling, gae_lambda=ppo.gae_lambda,
                           clipping_epsilon=ppo.clipping_epsilon, vf_coefficient=ppo.vf_loss_coefficient)
  loss_and_grad = gradients.loss_and_pgrad(loss, pmap_axis_name=None, has_aux=True)

  def minibatch(normalizer, carry, batch):
    opt_state, params, key = carry
    key, key_loss = jax.random.split(key)
    (_, metrics), grads = loss_and_grad(params, normalizer, batch, key_loss)
    if ppo.learning_rate_schedule == "ADAPTIVE_KL":
      opt_state, _ = ppo_optimizer.adaptive_kl_learning_rate(opt_state, metrics["kl_mean"], ppo.desired_kl)
    updates, opt_state = optimizer.update(grads, opt_state)
    return (opt_state, optax.apply_updates(params, updates), key), metrics

  def sgd(opt_state, params, normalizer, data, key):
    def epoch(carry, _):
      opt_state, params, key = carry
      key, key_perm, key_grad = jax.random.split(key, 3)
      shuffled = jax.tree_util.tree_map(
          lambda x: jax.random.permutation(key_perm, x).reshape((ppo.num_minibatches, -1) + x.shape[1:]), data)
      (opt_state, params, _), metrics = jax.lax.scan(functools.partial(minibatch, normalizer),
                                                     (opt_state, params, key_grad), shuffled)
      return (opt_state, params, key), metrics
    (opt_state, params, _), metrics = jax.lax.scan(epoch, (opt_state, params, key), (),
                                                   length=ppo.num_updates_per_batch)
    return opt_state, params, running_statistics.update(normalizer, data.observation), metrics
  return sgd


def bench(env: env_lib.DanceEnv, ppo: cfg_lib.PPOConfig, network: cfg_lib.NetworkConfig, repeats: int) -> dict:
  wrapped = env_lib.wrap_for_training(env, env.config.episode_length)
  num_unrolls = ppo.batch_size * ppo.num_minibatches // ppo.num_envs
  key_env, key_policy, key_value, key_run = jax.random.split(jax.random.PRNGKey(0), 4)
  state = jax.jit(wrapped.reset)(jax.random.split(key_env, ppo.num_envs))
  obs_size = state.obs.shape[-1]
  nets = policy_lib.network_factory(network.hidden, network.init_noise_std)(
      obs_size, env.action_size, preprocess_observations_fn=running_statistics.normalize)
  params = ppo_losses.PPONetworkParams(policy=nets.policy_network.init(key_policy),
                                       value=nets.value_network.init(key_value))
  normalizer = running_statistics.init_state(specs.Array((obs_size,), jnp.dtype("float32")))
  make_policy = ppo_networks.make_inference_fn(nets)
  adam = (optax.inject_hyperparams(optax.adam)(learning_rate=ppo.learning_rate)
          if ppo.learning_rate_schedule == "ADAPTIVE_KL" else optax.adam(ppo.learning_rate))
  optimizer = optax.chain(optax.clip_by_global_norm(ppo.max_grad_norm), adam)
  opt_state = optimizer.init(params)

  @jax.jit
  def env_only(state, key):
    def body(s, k):
      return wrapped.step(s, jax.random.uniform(k, (ppo.num_envs, env.action_size), minval=-1.0, maxval=1.0)), ()
    return jax.lax.scan(body, state, jax.random.split(key, num_unrolls * ppo.unroll_length))[0].obs

  def unroll_with_state(state, normalizer, policy_params, key):
    policy = make_policy((normalizer, policy_params))
    def body(carry, _):
      s, k = carry
      k, k_next = jax.random.split(k)
      s, data = acting.generate_unroll(wrapped, s, policy, k, ppo.unroll_length, extra_fields=EXTRA_FIELDS)
      return (s, k_next), data
    (state, _), data = jax.lax.scan(body, (state, key), (), length=num_unrolls)
    data = jax.tree_util.tree_map(lambda x: jnp.swapaxes(x, 1, 2), data)  # As brax: (batch, unroll_length, ...).
    return state, jax.tree_util.tree_map(lambda x: x.reshape((-1,) + x.shape[2:]), data)

  unroll = jax.jit(lambda *args: unroll_with_state(*args)[1])
  sgd_steps = _sgd_fn(nets, ppo, optimizer)
  sgd = jax.jit(sgd_steps)

  @jax.jit
  def iteration(state, normalizer, params, opt_state, key):
    key_unroll, key_sgd = jax.random.split(key)
    state, data = unroll_with_state(state, normalizer, params.policy, key_unroll)
    opt_state, params, normalizer, _ = sgd_steps(opt_state, params, normalizer, data, key_sgd)
    return state, normalizer, params, opt_state

  def sgd_tf32(*args):  # The precision is part of jit's cache key: under TF32, `sgd` traces and compiles anew.
    with jax.default_matmul_precision("tensorfloat32"):
      return sgd(*args)

  episode_logger = brax_logger.EpisodeMetricsLogger(steps_between_logging=2**62, progress_fn=lambda *_: None)

  @jax.jit
  def callback(data, loss_metrics):
    extras = data.extras["state_extras"]
    jax.debug.callback(episode_logger.update_episode_metrics, extras["episode_metrics"], extras["episode_done"],
                       loss_metrics)
    return data.reward.sum()

  results = {"num_envs": ppo.num_envs, "unrolls_per_iteration": num_unrolls, "unroll_length": ppo.unroll_length,
             "env_steps_per_iteration": num_unrolls * ppo.unroll_length * ppo.num_envs,
             "gradient_steps_per_iteration": ppo.num_updates_per_batch * ppo.num_minibatches, "repeats": repeats}

  def timed(name, fn, *args):  # name ends in "_s"
    first, median = timing.time_calls(fn, *args, repeats=repeats)
    results[name], results[name[:-2] + "_first_run_s"] = median, first
    print(f"  {name:11s} {median * 1e3:9.1f} ms  (first run, with compilation: {first:.1f} s)", flush=True)

  timed("env_s", env_only, state, key_run)
  timed("unroll_s", unroll, state, normalizer, params.policy, key_run)
  data = unroll(state, normalizer, params.policy, key_run)
  timed("sgd_s", sgd, opt_state, params, normalizer, data, key_run)
  timed("sgd_tf32_s", sgd_tf32, opt_state, params, normalizer, data, key_run)
  timed("callback_s", callback, data, sgd(opt_state, params, normalizer, data, key_run)[3])
  timed("iteration_s", iteration, state, normalizer, params, opt_state, key_run)
  results["iteration_model_s"] = results["unroll_s"] + results["sgd_s"] + results["callback_s"]
  for name in ("iteration_model", "iteration"):
    results[name + "_env_steps_per_s"] = results["env_steps_per_iteration"] / results[name + "_s"]
  return results


def main(argv=None) -> int:
  parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
  parser.add_argument("--out", type=pathlib.Path, required=True, help="results file (JSON)")
  parser.add_argument("--repeats", type=int, default=5, help="timed runs of each part after the compiling one")
  parser.add_argument("--conditioning", default="dfm", choices=cfg_lib.CONDITIONINGS)
  parser.add_argument("--clips", type=int, default=170, help="synthetic 600-frame clips in the reference table")
  parser.add_argument("--set", nargs="+", default=[], metavar="SECTION.FIELD=VALUE",
                      help="override any config field (sections env, ppo, network), e.g. ppo.num_envs=8192 "
                           "ppo.batch_size=2048 env.reset_pool_size=256")
  args = parser.parse_args(argv)
  try:
    cfgs = overrides.apply_all({"env": cfg_lib.DanceEnvConfig(conditioning=args.conditioning),
                                "ppo": cfg_lib.PPOConfig(), "network": cfg_lib.NetworkConfig()}, args.set)
  except ValueError as e:
    parser.error(str(e))
  # The lookup's cost does not depend on the table's contents: synthetic clips, stand-in latents (as bench_env).
  table = reference.build_reference_table(testing.synthetic_clips(args.clips, 600), cfgs["env"], model="standin",
                                          rep=testing.standin_representation())
  env = env_lib.DanceEnv(cfgs["env"], table)
  print(f"PPO iteration parts on {jax.devices()[0]}: {cfgs['ppo'].num_envs} envs, "
        f"{cfgs['env'].conditioning} conditioning, reset pool {cfgs['env'].reset_pool_size}", flush=True)
  results = {"device": str(jax.devices()[0]), "overrides": args.set, "env_config": cfgs["env"].to_json(),
             **bench(env, cfgs["ppo"], cfgs["network"], args.repeats)}
  print(f"  modelled iteration {results['iteration_model_s'] * 1e3:.1f} ms = "
        f"{results['iteration_model_env_steps_per_s']:,.0f} env steps/s; one program without the callback "
        f"{results['iteration_s'] * 1e3:.1f} ms = {results['iteration_env_steps_per_s']:,.0f} env steps/s", flush=True)
  atomic.write_json(args.out, results)
  return 0


if __name__ == "__main__":
  sys.exit(main())
