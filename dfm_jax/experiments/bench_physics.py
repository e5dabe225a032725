"""What the physics options cost: physics-only speed of the aibo scene per MJX option set, and how far each moves
the motion from the paper's physics (issue #4: the 1 M env steps/s goal sits above the paper physics' 0.78 M).

    python -m dfm_jax.experiments.bench_physics --out runs/bench_physics.json [--envs 8192] [--steps 100]

Each variant is a set of DanceEnvConfig fields (the ones `train_dance --set env.FIELD=VALUE` takes), so a variant
worth its speed can be trained as it is. For each variant:
  env_steps_per_s   the physics-only rollout of bench_env (n_substeps MJX steps per env step, random-walk PD
                    targets) at --envs, median of --repeats timed runs after a compiling one
  playback_*        open-loop playback of the 170 designed clips from their first frame, PD targets = the
                    designer's reference (what a zero action of the residual policy asks), for --playback-steps
                    control steps: the mean |q - q_paper| over joints, steps and clips before either run's first
                    fall (drift from the paper's physics), the mean |q - q_ref| before the fall (tracking of the
                    reference) and the share of clips that fell (trunk tilt past the env's limit)
"""

import argparse
import os
import sys

from dfm_jax import xla_flags  # before jax: XLA reads XLA_FLAGS once
xla_flags.set_defaults()
os.environ.setdefault("JAX_DEFAULT_MATMUL_PRECISION", "highest")

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402
from mujoco import mjx  # noqa: E402

from dfm_jax import atomic, motion, robots  # noqa: E402
from dfm_jax.experiments import bench_env, cli, timing  # noqa: E402
from dfm_jax.learning import config as cfg_lib  # noqa: E402
from dfm_jax.learning import env as env_lib  # noqa: E402
from dfm_jax.learning import reference  # noqa: E402

# Paper physics first (robots/aibo/scene.xml: implicitfast, Newton, 2 iterations, 400 Hz, 18 contact pairs); then
# each option MJX's performance notes name alone, then all three (MuJoCo Playground's Go1 runs Euler with 1 iteration
# and paw contacts only), then 200 Hz physics (2 substeps per control step instead of the paper's 4).
VARIANTS = {
    "paper": {},
    "iterations_1": {"solver_iterations": 1},
    "euler": {"integrator": "euler"},
    "no_self_collision": {"self_collision_contacts": False},
    "all_three": {"solver_iterations": 1, "integrator": "euler", "self_collision_contacts": False},
    "physics_200hz": {"sim_dt": 0.005},
    # The paper physics on MJX's other backend, MuJoCo Warp (optional: warp-lang), in MJX's default CUDA-graph mode
    # and with staging buffers (MJX's advice where XLA moves buffers between calls).
    "warp": {"physics_impl": "warp"},
    "warp_staged": {"physics_impl": "warp", "warp_graph_mode": "WARP_STAGED"},
}
DEFAULT_VARIANTS = [name for name in VARIANTS if not name.startswith("warp")]  # Warp only when asked for.


def playback(env: env_lib.DanceEnv, steps: int, batch: int = 24) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
  """(q [clips, steps, J], q_ref [clips, steps, J], fallen [clips, steps]): every clip of the table from its
  reference pose at frame 0, the PD targets set to the reference frame by frame (control step k tracks frame k, as
  in DanceEnv.step), physics only; fallen from the trunk's tilt (DanceEnvConfig.tilt_limit_rad) or non-finite qpos.
  `batch` clips per compiled rollout, as evaluate.py (XLA's CPU runtime stalls on all 170 at once)."""
  n, m = env.table.q_ref.shape[0], env.mjx_model
  joints = env.robot.num_joints
  if env.mj_model.nu != joints:
    raise ValueError(f"{env.config.scene_xml}: {env.mj_model.nu} actuators; expected {joints}, one per joint")
  trunk = robots.model_id(env.mj_model, mujoco.mjtObj.mjOBJ_BODY, env.robot.trunk_body, env.config.scene_xml,
                          env.robot.name)
  q_ref = np.asarray(env.table.q_ref)[:, 1:steps + 1]
  batch = min(batch, n)

  @jax.jit
  def run(keys, clip_ids):
    zeros = jnp.zeros(batch, jnp.int32)
    data = jax.vmap(env.reset_to)(keys, clip_ids, zeros, zeros).pipeline_state
    def body(d, target):
      d = d.replace(ctrl=target)
      d = jax.lax.fori_loop(0, env.config.n_substeps, lambda _, x: jax.vmap(mjx.step, (None, 0))(m, x), d)
      tilt = jnp.arccos(jnp.clip(d.xmat[:, trunk, 2, 2], -1.0, 1.0))
      fell = (tilt > env.config.tilt_limit_rad) | ~jnp.all(jnp.isfinite(d.qpos), axis=-1)
      return d, (d.qpos[:, 7:], fell)
    targets = jnp.swapaxes(jnp.asarray(q_ref)[clip_ids], 0, 1)
    return jax.lax.scan(body, data, targets)[1]

  keys = jax.random.split(jax.random.PRNGKey(2), n)
  q, fell = [], []
  for start in range(0, n, batch):
    ids = np.minimum(np.arange(start, start + batch), n - 1)  # The last batch padded with the last clip.
    q_b, fell_b = run(keys[ids], jnp.asarray(ids, jnp.int32))
    q.append(np.swapaxes(np.asarray(q_b), 0, 1)[:n - start])
    fell.append(np.asarray(fell_b).T[:n - start])
  return np.concatenate(q), q_ref, np.cumsum(np.concatenate(fell), axis=1) > 0


def bench_variant(config: cfg_lib.DanceEnvConfig, table: reference.ReferenceTable, args) -> tuple[dict, tuple]:
  env = env_lib.DanceEnv(config, table)
  state = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(0), args.envs))
  first, median = timing.time_calls(bench_env.physics_rollout(env, args.steps), state.pipeline_state,
                                    jax.random.PRNGKey(1), repeats=args.repeats)
  result = {"env_steps_per_s": args.envs * args.steps / median, "physics_steps_per_s":
            args.envs * args.steps * config.n_substeps / median, "compile_s": first - median}
  return result, playback(env, args.playback_steps)


def drift(q: np.ndarray, ended: np.ndarray, q_paper: np.ndarray, ended_paper: np.ndarray) -> float:
  """Mean |q - q_paper| over joints, steps and clips while neither run has fallen."""
  both = ~(ended | ended_paper)
  return float(np.abs(q - q_paper).mean(axis=-1)[both].mean()) if both.any() else float("nan")


def main(argv=None) -> int:
  parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
  cli.add_out(parser, "bench_physics", "results file (JSON)", ".json")
  parser.add_argument("--envs", type=int, default=8192, help="envs of the speed rollout")
  parser.add_argument("--steps", type=int, default=100, help="env steps of the speed rollout")
  parser.add_argument("--repeats", type=int, default=3)
  parser.add_argument("--playback-steps", type=int, default=200, help="control steps (2 s at 100 Hz)")
  parser.add_argument("--variants", nargs="+", default=DEFAULT_VARIANTS, choices=list(VARIANTS))
  parser.add_argument("--robot", default=robots.DEFAULT_ROBOT, choices=sorted(motion.LIBRARIES),
                      help="robots/<name>/: the robot and the library clips it plays back")
  args = parser.parse_args(argv)
  if "paper" not in args.variants:
    parser.error("--variants: expected 'paper' among them (the drift is measured against it)")
  # MJX-JAX unless a variant names Warp: the variants compare options of one backend.
  base = cfg_lib.DanceEnvConfig(conditioning="deepmimic", noise_level=0.0, physics_impl="jax", robot=args.robot)
  clips = motion.library_for(args.robot).all_clips()
  table = reference.build_reference_table(clips, base)
  results = {"device": str(jax.devices()[0]), "robot": args.robot, "envs": args.envs, "steps": args.steps,
             "playback_clips": len(clips), "playback_steps": args.playback_steps, "variants": {}}
  print(f"physics variants on {jax.devices()[0]}: {args.envs} envs x {args.steps} env steps; playback of "
        f"{len(clips)} clips x {args.playback_steps} steps", flush=True)
  rollouts = {}
  for name in ["paper"] + [v for v in args.variants if v != "paper"]:
    config = base.replace(**VARIANTS[name])
    result, rollouts[name] = bench_variant(config, table, args)
    q, q_ref, ended = rollouts[name]
    result.update(changes=VARIANTS[name], n_substeps=config.n_substeps,
                  playback_drift_rad=drift(q, ended, *rollouts["paper"][::2]),
                  playback_tracking_mae_rad=float(np.abs(q - q_ref).mean(axis=-1)[~ended].mean()),
                  playback_fell_share=float(ended[:, -1].mean()))
    result["speedup"] = result["env_steps_per_s"] / results["variants"].get("paper", result)["env_steps_per_s"]
    results["variants"][name] = result
    print(f"  {name:18s} {result['env_steps_per_s']:11,.0f} env steps/s (x{result['speedup']:.2f})  drift "
          f"{result['playback_drift_rad']:.4f} rad  tracking {result['playback_tracking_mae_rad']:.4f} rad  fell "
          f"{result['playback_fell_share']:.2f}  compile {result['compile_s']:.0f} s", flush=True)
    atomic.write_json(args.out, results)  # After each variant: a call cut short keeps what it measured.
  return 0


if __name__ == "__main__":
  sys.exit(main())
