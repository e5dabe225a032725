"""Where a PPO iteration's time goes: brax's training step taken apart, each part jitted and timed on its own.

    python -m dfm_jax.experiments.bench_ppo --out runs/bench_ppo.json --set ppo.num_envs=8192 ppo.batch_size=2048

One iteration of brax's PPO (`ppo/train.py`, `training_step`) is batch_size * num_minibatches / num_envs unrolls of
unroll_length env steps with the policy, then num_updates_per_batch passes of num_minibatches gradient steps, then a
host callback that hands the unroll's episode metrics to brax's logger (`log_training_metrics`, which train.py turns
on for its progress lines and the 0.9 gate). The parts are lean_ppo's, which rebuilds brax's step from brax's public
pieces (acting.generate_unroll, ppo_losses.compute_ppo_loss, the adaptive-KL rule, running_statistics), with the
run's PPOConfig and nets:
  env_s       the same env steps through the training wrappers, random actions, no policy (with
              `env.reset_pool_refill=iteration`, after the pool's refill, as in the unroll)
  unroll_s    the unroll with the policy (sampling, log-probs, transitions stacked as brax stacks them)
  sgd_s       the gradient steps and the normaliser update at the run's network precision (`ppo.network_precision`,
              `highest` unless set; the unroll's policy and iteration_s use it too)
  sgd_tf32_s  the same with `ppo.network_precision=tensorfloat32` (TF32 nets; the MJX physics keeps `highest`)
  callback_s  the episode-metrics callback alone, on the unroll's data
  iteration_s one iteration of the lean trainer (`ppo.trainer=lean`, lean_ppo.py): the unroll and the gradient
              steps in one jitted program, episode metrics summed on the device, no callback
Each is the median of `--repeats` runs after one compiling run. unroll_s + sgd_s + callback_s is the iteration's
modelled cost (`iteration_model_s`); compare it and iteration_s with a measured iteration of brax's loop (`PPO
training env steps/s` in experiments/RESULTS.md: env steps per iteration / rate), and unroll_s with env_s for the
policy's share.
"""

import argparse
import os
import pathlib
import sys

from dfm_jax import xla_flags  # before jax: XLA reads XLA_FLAGS once
xla_flags.set_defaults()
os.environ.setdefault("JAX_DEFAULT_MATMUL_PRECISION", "highest")

import jax  # noqa: E402
from brax.training import logger as brax_logger  # noqa: E402

from dfm_jax import atomic, overrides  # noqa: E402
from dfm_jax.experiments import cli, timing  # noqa: E402
from dfm_jax.learning import config as cfg_lib  # noqa: E402
from dfm_jax.learning import env as env_lib  # noqa: E402
from dfm_jax.learning import lean_ppo  # noqa: E402
from dfm_jax.learning import policy as policy_lib  # noqa: E402
from dfm_jax.learning import reference, testing  # noqa: E402


def bench(env: env_lib.DanceEnv, ppo: cfg_lib.PPOConfig, network: cfg_lib.NetworkConfig, repeats: int) -> dict:
  wrapped = env_lib.wrap_for_training(env, env.config.episode_length)
  num_unrolls = ppo.batch_size * ppo.num_minibatches // ppo.num_envs
  key_env, key_run = jax.random.split(jax.random.PRNGKey(0))
  nets = lean_ppo.make_networks(env.observation_size, env.action_size, ppo,
                                policy_lib.network_factory(network.hidden, network.init_noise_std))
  optimizer = lean_ppo.make_optimizer(ppo)
  state = lean_ppo.init_state(wrapped, nets, optimizer, ppo, key_env)

  refill = lean_ppo.reset_pool_refill(wrapped)

  @jax.jit
  def env_only(state, key):
    def body(s, k):
      return wrapped.step(s, jax.random.uniform(k, (ppo.num_envs, env.action_size), minval=-1.0, maxval=1.0)), ()
    state = refill(state)  # Once per iteration, as lean_ppo's unroll does.
    return jax.lax.scan(body, state, jax.random.split(key, num_unrolls * ppo.unroll_length))[0].obs

  unroll_fn = lean_ppo.make_unroll_fn(wrapped, nets, ppo)
  unroll = jax.jit(lambda *args: unroll_fn(*args)[1])
  sgd = jax.jit(lean_ppo.make_sgd_fn(nets, optimizer, ppo))
  iteration = jax.jit(lean_ppo.make_epoch_fn(wrapped, nets, optimizer, ppo, iterations=1))

  # What `ppo.network_precision=tensorfloat32` runs (a lean-trainer option, hence the trainer set with it).
  sgd_tf32 = jax.jit(lean_ppo.make_sgd_fn(nets, optimizer, ppo.replace(trainer="lean",
                                                                       network_precision="tensorfloat32")))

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

  params, normalizer, opt_state = state.params, state.normalizer, state.opt_state
  timed("env_s", env_only, state.env_state, key_run)
  timed("unroll_s", unroll, state.env_state, normalizer, params.policy, key_run)
  data = unroll(state.env_state, normalizer, params.policy, key_run)
  timed("sgd_s", sgd, opt_state, params, normalizer, data, key_run)
  timed("sgd_tf32_s", sgd_tf32, opt_state, params, normalizer, data, key_run)
  timed("callback_s", callback, data, sgd(opt_state, params, normalizer, data, key_run)[3])
  timed("iteration_s", iteration, state)
  results["iteration_model_s"] = results["unroll_s"] + results["sgd_s"] + results["callback_s"]
  for name in ("iteration_model", "iteration"):
    results[name + "_env_steps_per_s"] = results["env_steps_per_iteration"] / results[name + "_s"]
  return results


def main(argv=None) -> int:
  parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
  cli.add_out(parser, "bench_ppo", "results file (JSON)", ".json")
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
