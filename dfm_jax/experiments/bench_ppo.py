"""Where a PPO iteration's time goes: the trainer's iteration (lean_ppo.py) taken apart, each part jitted and timed
on its own.

    python -m dfm_jax.experiments.bench_ppo --out runs/bench_ppo.json --set ppo.num_envs=8192 ppo.batch_size=2048

One PPO iteration is batch_size * num_minibatches / num_envs unrolls of unroll_length env steps with the policy, then
num_updates_per_batch passes of num_minibatches gradient steps. The parts are lean_ppo's, with the run's PPOConfig,
nets and env (physics and reset pool resolved as train.py resolves them):
  env_s         the same env steps through the training wrappers, random actions, no policy (after the reset
                pool's refill, as in the unroll)
  unroll_s      the unroll with the policy (sampling, log-probs, transitions stacked as brax stacks them)
  sgd_s         the gradient steps and the normaliser update at the run's `ppo.network_precision` (TF32 unless set)
  sgd_highest_s the same with `ppo.network_precision=highest` (full float32 nets)
  iteration_s   one whole iteration as the trainer runs it: the unroll and the gradient steps in one jitted program
Each is the median of `--repeats` runs after one compiling run. unroll_s + sgd_s is the iteration's modelled cost
(`iteration_model_s`); compare it with iteration_s, and unroll_s with env_s for the policy's share.
"""

import argparse
import os
import sys

from dfm_jax import xla_flags  # before jax: XLA reads XLA_FLAGS once
xla_flags.set_defaults()
os.environ.setdefault("JAX_DEFAULT_MATMUL_PRECISION", "highest")

import jax  # noqa: E402

from dfm_jax import atomic, overrides, robots  # noqa: E402
from dfm_jax.experiments import cli, timing  # noqa: E402
from dfm_jax.learning import config as cfg_lib  # noqa: E402
from dfm_jax.learning import env as env_lib  # noqa: E402
from dfm_jax.learning import lean_ppo  # noqa: E402
from dfm_jax.learning import policy as policy_lib  # noqa: E402
from dfm_jax.learning import reference, tiny, train  # noqa: E402


def bench(env: env_lib.DanceEnv, ppo: cfg_lib.PPOConfig, network: cfg_lib.NetworkConfig, repeats: int) -> dict:
  wrapped = env_lib.wrap_for_training(env, env.config.episode_length)
  num_unrolls = ppo.batch_size * ppo.num_minibatches // ppo.num_envs
  key_env, key_run = jax.random.split(jax.random.PRNGKey(0))
  nets = lean_ppo.make_networks(env.observation_size, env.action_size, ppo,
                                policy_lib.network_factory(network.hidden, network.init_noise_std))
  optimizer = lean_ppo.make_optimizer(ppo)
  state = lean_ppo.init_state(jax.jit(wrapped.reset), nets, optimizer, ppo, key_env)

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
  # As the trainer builds it (lean_ppo.train): the table an argument of the program, not a constant.
  _, epoch, arrays = lean_ppo.make_training_fns(env, env_lib.wrap_for_training, nets, optimizer, ppo, 1)
  iteration = jax.jit(epoch)

  sgd_highest = jax.jit(lean_ppo.make_sgd_fn(nets, optimizer, ppo.replace(network_precision="highest")))

  results = {"num_envs": ppo.num_envs, "unrolls_per_iteration": num_unrolls, "unroll_length": ppo.unroll_length,
             "env_steps_per_iteration": num_unrolls * ppo.unroll_length * ppo.num_envs,
             "gradient_steps_per_iteration": ppo.num_updates_per_batch * ppo.num_minibatches, "repeats": repeats}

  def timed(name, fn, *args):  # name ends in "_s"
    first, median = timing.time_calls(fn, *args, repeats=repeats)
    results[name], results[name[:-2] + "_first_run_s"] = median, first
    print(f"  {name:13s} {median * 1e3:9.1f} ms  (first run, with compilation: {first:.1f} s)", flush=True)

  params, normalizer, opt_state = state.params, state.normalizer, state.opt_state
  timed("env_s", env_only, state.env_state, key_run)
  timed("unroll_s", unroll, state.env_state, normalizer, params.policy, key_run)
  data = unroll(state.env_state, normalizer, params.policy, key_run)
  timed("sgd_s", sgd, opt_state, params, normalizer, data, key_run)
  timed("sgd_highest_s", sgd_highest, opt_state, params, normalizer, data, key_run)
  timed("iteration_s", iteration, state, arrays)
  results["iteration_model_s"] = results["unroll_s"] + results["sgd_s"]
  for name in ("iteration_model", "iteration"):
    results[name + "_env_steps_per_s"] = results["env_steps_per_iteration"] / results[name + "_s"]
  return results


def main(argv=None) -> int:
  parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
  cli.add_out(parser, "bench_ppo", "results file (JSON)", ".json")
  parser.add_argument("--repeats", type=int, default=5, help="timed runs of each part after the compiling one")
  parser.add_argument("--conditioning", default="dfm", choices=cfg_lib.CONDITIONINGS)
  parser.add_argument("--robot", default=robots.DEFAULT_ROBOT, choices=robots.known_robots(),
                      help="robots/<name>/: the env's robot (its synthetic clips follow its joints)")
  parser.add_argument("--clips", type=int, default=170, help="synthetic 600-frame clips in the reference table")
  parser.add_argument("--set", nargs="+", default=[], metavar="SECTION.FIELD=VALUE",
                      help="override any config field (sections env, ppo, network), e.g. ppo.num_envs=8192 "
                           "ppo.batch_size=2048 env.reset_pool_size=256")
  args = parser.parse_args(argv)
  try:
    cfgs = overrides.apply_all({"env": cfg_lib.DanceEnvConfig(conditioning=args.conditioning, robot=args.robot),
                                "ppo": cfg_lib.PPOConfig(), "network": cfg_lib.NetworkConfig()}, args.set)
    env_cfg, physics = train.check_config(cfgs["env"], cfgs["ppo"])
  except ValueError as e:
    parser.error(str(e))
  print(physics)
  # The lookup's cost does not depend on the table's contents: synthetic clips, stand-in latents (as bench_env).
  table = reference.build_reference_table(tiny.synthetic_clips(args.clips, 600, spec=env_cfg.spec), env_cfg,
                                          model="standin", rep=tiny.standin_representation(spec=env_cfg.spec))
  env = env_lib.DanceEnv(env_cfg, table)
  print(f"PPO iteration parts on {jax.devices()[0]}: {cfgs['ppo'].num_envs} envs, "
        f"{env_cfg.conditioning} conditioning, reset pool {env_cfg.reset_pool_size}", flush=True)
  results = {"device": str(jax.devices()[0]), "overrides": args.set, "env_config": env_cfg.to_json(),
             **bench(env, cfgs["ppo"], cfgs["network"], args.repeats)}
  print(f"  modelled iteration {results['iteration_model_s'] * 1e3:.1f} ms = "
        f"{results['iteration_model_env_steps_per_s']:,.0f} env steps/s; one program "
        f"{results['iteration_s'] * 1e3:.1f} ms = {results['iteration_env_steps_per_s']:,.0f} env steps/s", flush=True)
  atomic.write_json(args.out, results)
  return 0


if __name__ == "__main__":
  sys.exit(main())
