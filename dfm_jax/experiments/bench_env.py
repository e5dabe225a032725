"""Env throughput: physics-only rollouts with random actions, and the full step with reference lookup.

    python -m dfm_jax.experiments.bench_env --out runs/bench_env.json [--envs 1024 4096 8192] [--steps 200]
    python -m dfm_jax.experiments.bench_env --out runs/bench_env.json --set env.sim_dt=0.005 env.action_mode=home

Physics-only = 4 MJX substeps with random PD targets; full = DanceEnv.step (table lookup, rewards, obs) through the
training wrappers (EpisodeWrapper, Vmap, full reset); no-reset = the same without the full-reset wrapper (ended
episodes step on), so full vs no-reset is the cost of computing a fresh reset for every env at every step; pool = the
full step with `--reset-pool` fresh resets per step shared among the ended envs (DanceEnvConfig.reset_pool_size);
iteration pool = the full step with `--iteration-pool` fresh resets drawn once per `--unroll-length` steps, as the
trainer draws them once per PPO iteration (DanceEnvConfig.reset_pool_refill = "iteration"; it runs
steps // unroll-length such stretches).
Env steps/s = envs * steps / wall-clock of the timed scan.
The effective DanceEnvConfig is saved in the results file under "env_config".
"""

import argparse
import json
import os
import sys

from dfm_jax import xla_flags  # before jax: XLA reads XLA_FLAGS once
xla_flags.set_defaults()
os.environ.setdefault("JAX_DEFAULT_MATMUL_PRECISION", "highest")

import jax  # noqa: E402
from mujoco import mjx  # noqa: E402

from dfm_jax import atomic, overrides, robots  # noqa: E402
from dfm_jax.experiments import cli, timing  # noqa: E402
from dfm_jax.learning import config as cfg_lib  # noqa: E402
from dfm_jax.learning import env as env_lib  # noqa: E402
from dfm_jax.learning import reference, tiny  # noqa: E402


def physics_rollout(env: env_lib.DanceEnv, steps: int):
  """jitted (batched mjx.Data, key) -> qpos after `steps` env steps of n_substeps MJX steps each; the PD targets
  take a random walk (U(-0.3, 0.3) rad per step), so the solver works harder than at rest."""
  m = env.mjx_model

  @jax.jit
  def physics(data, key):
    def body(d, k):
      ctrl = jax.random.uniform(k, d.ctrl.shape, minval=-0.3, maxval=0.3) + d.ctrl
      d = d.replace(ctrl=ctrl)
      d = jax.lax.fori_loop(0, env.config.n_substeps, lambda _, x: jax.vmap(mjx.step, (None, 0))(m, x), d)
      return d, ()
    return jax.lax.scan(body, data, jax.random.split(key, steps))[0].qpos
  return physics


def bench(env: env_lib.DanceEnv, num_envs: int, steps: int, reset_pool: int, iteration_pool: int,
          unroll_length: int) -> dict:
  length = env.config.episode_length
  batched = env_lib.wrap_for_training(env, length).env  # EpisodeWrapper inside VmapWrapper, no auto-reset.
  # Each column's own auto-reset, whatever the config's reset pool settings.
  wrapped = env_lib.FullResetWrapper(batched, 0, length)
  pooled = env_lib.FullResetWrapper(batched, reset_pool, length)
  iteration_pooled = env_lib.FullResetWrapper(batched, iteration_pool, length, refill_per_iteration=True)
  keys = jax.random.split(jax.random.PRNGKey(0), num_envs)
  state = jax.jit(wrapped.reset)(keys)
  physics = physics_rollout(env, steps)

  def rollout(step, stretches=1, length=steps, refill=lambda s: s):
    """`stretches` x `length` env steps of `step` with random actions, `refill` before each stretch, jitted."""
    @jax.jit
    def run(state, key):
      def body(s, k):
        return step(s, jax.random.uniform(k, (num_envs, env.action_size), minval=-1.0, maxval=1.0)), ()

      def stretch(s, k):
        return jax.lax.scan(body, refill(s), jax.random.split(k, length))[0], ()
      return jax.lax.scan(stretch, state, jax.random.split(key, stretches))[0].obs
    return run

  # The full step, and the same without the full-reset wrapper (what the per-step fresh reset costs).
  full, no_reset, pool = rollout(wrapped.step), rollout(wrapped.env.step), rollout(pooled.step)
  stretches = max(steps // unroll_length, 1)
  iteration = rollout(iteration_pooled.step, stretches, unroll_length, iteration_pooled.refill_reset_pool)

  key = jax.random.PRNGKey(1)
  compile_p, t_p = timing.time_calls(physics, state.pipeline_state, key)
  compile_f, t_f = timing.time_calls(full, state, key)
  compile_n, t_n = timing.time_calls(no_reset, state, key)
  compile_r, t_r = timing.time_calls(pool, state, key)
  compile_i, t_i = timing.time_calls(iteration, jax.jit(iteration_pooled.reset)(keys), key)
  return {"num_envs": num_envs, "steps": steps, "reset_pool": reset_pool, "iteration_pool": iteration_pool,
          "iteration_steps": stretches * unroll_length,
          "physics_env_steps_per_s": num_envs * steps / t_p, "full_env_steps_per_s": num_envs * steps / t_f,
          "no_reset_env_steps_per_s": num_envs * steps / t_n, "pool_env_steps_per_s": num_envs * steps / t_r,
          "iteration_pool_env_steps_per_s": num_envs * stretches * unroll_length / t_i,
          "physics_compile_s": compile_p, "full_compile_s": compile_f, "no_reset_compile_s": compile_n,
          "pool_compile_s": compile_r, "iteration_pool_compile_s": compile_i}


def main(argv=None) -> int:
  parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
  cli.add_out(parser, "bench_env", "results file (JSON)", ".json")
  parser.add_argument("--envs", type=int, nargs="+", default=[1024, 4096, 8192])
  parser.add_argument("--steps", type=int, default=200)
  parser.add_argument("--reset-pool", type=int, default=256, help="fresh resets per step for the pool figure")
  parser.add_argument("--iteration-pool", type=int, default=2048,
                      help="fresh resets per --unroll-length steps for the iteration-pool figure")
  parser.add_argument("--unroll-length", type=int, default=24,
                      help="steps between refills: one PPO iteration's (unroll_length x unrolls per iteration)")
  parser.add_argument("--conditioning", default="dfm", choices=cfg_lib.CONDITIONINGS)
  parser.add_argument("--robot", default=robots.DEFAULT_ROBOT, choices=robots.known_robots(),
                      help="robots/<name>/: the env's robot (its synthetic clips follow its joints)")
  parser.add_argument("--set", nargs="+", default=[], metavar="SECTION.FIELD=VALUE",
                      help="override any DanceEnvConfig field after --conditioning, e.g. env.sim_dt=0.005 "
                           "env.reward_scales.torque=0 (section: env)")
  args = parser.parse_args(argv)
  try:
    config = overrides.apply_all({"env": cfg_lib.DanceEnvConfig(conditioning=args.conditioning,
                                                               robot=args.robot)}, args.set)["env"]
  except ValueError as e:
    parser.error(str(e))
  config, physics = cfg_lib.resolve_physics_impl(config)
  print(physics)
  # Lookup cost does not depend on the table's contents: 170 synthetic 600-frame clips, stand-in latents.
  table = reference.build_reference_table(tiny.synthetic_clips(170, 600, spec=config.spec), config,
                                          model="standin", rep=tiny.standin_representation(spec=config.spec))
  env = env_lib.DanceEnv(config, table)
  results = {"device": str(jax.devices()[0]), "conditioning": config.conditioning, "env_config": config.to_json(),
             "overrides": args.set, "runs": []}
  for n in args.envs:
    results["runs"].append(bench(env, n, args.steps, args.reset_pool, args.iteration_pool, args.unroll_length))
    print(json.dumps(results["runs"][-1]))
  atomic.write_json(args.out, results)
  return 0


if __name__ == "__main__":
  sys.exit(main())
