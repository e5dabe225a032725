"""Train a dance-imitation policy (DFM, or the FLD / DeepMimic baselines) on all 170 clips.

    python -m dfm_jax.experiments.train_dance --out runs/dfm                 # GPU: full run (one 10-minute call)
    python -m dfm_jax.experiments.train_dance --out runs/fld --conditioning fld
    python -m dfm_jax.experiments.train_dance --out /tmp/t --tiny            # tests: a tiny learnable task
    python -m dfm_jax.experiments.train_dance --out runs/h --robot mit_humanoid --pae runs/encode_h/models/dfm

With no GPU it runs a CPU-sized configuration (10 clips at speed 1.0, 32 envs) and says so. Re-running with the
same --out resumes from the last checkpoint. Writes DIR/summary.json.
"""

import argparse
import os
import pathlib
import sys

from dfm_jax import xla_flags  # before jax: XLA reads XLA_FLAGS once
xla_flags.set_defaults()
os.environ.setdefault("JAX_DEFAULT_MATMUL_PRECISION", "highest")  # TF32 hurts RL stability (MuJoCo Playground).

import jax  # noqa: E402
import numpy as np  # noqa: E402

from dfm_jax import motion, overrides, robots  # noqa: E402
from dfm_jax.experiments import compile_cache  # noqa: E402
from dfm_jax.learning import config as cfg_lib  # noqa: E402
from dfm_jax.learning import reference, testing, train  # noqa: E402


# --tiny task: hold an offset pose (knees +0.2 rad, head +0.3 rad) with small sines on top, from the home-pose
# action base (target = home + 0.25 a), so the untrained policy is measurably off and a known action fixes it.
TINY_TASK_OFFSET = np.array([0.0, 0.0, 0.2] * 4 + [0.3, 0.3])
TINY_TASK_AMPLITUDE = 0.1


def configs(conditioning: str, mode: str, num_timesteps: int | None,
            robot: str = robots.DEFAULT_ROBOT) -> tuple[cfg_lib.DanceEnvConfig, cfg_lib.PPOConfig]:
  """'gpu': paper/FLD defaults; 'cpu': ~15 min on 2 cores; 'tiny': a learnable task in seconds for tests
  (fixed lr, no adaptive KL: on 16 envs the first epoch's KL estimate is noise and collapses the lr)."""
  env = cfg_lib.DanceEnvConfig(conditioning=conditioning, robot=robot)
  ppo = cfg_lib.PPOConfig()
  if mode == "cpu":
    env = env.replace(episode_length=200, fld_start_stride=50)
    ppo = ppo.replace(num_timesteps=1_500_000, num_envs=32, batch_size=8, unroll_length=24, episode_length=200,
                      num_evals=11)
  elif mode == "tiny":
    env = testing.tiny_env_config(conditioning, action_mode="home", action_scale=0.5)  # FLD's scale for "home".
    ppo = ppo.replace(num_timesteps=12_800, num_envs=16, batch_size=4, num_minibatches=4, unroll_length=10,
                      num_updates_per_batch=8, learning_rate=3e-3, learning_rate_schedule="NONE",
                      episode_length=env.episode_length, num_evals=3, run_evals=True, num_eval_envs=16)
  if num_timesteps is not None:
    ppo = ppo.replace(num_timesteps=num_timesteps)
  return env, ppo


def network_config(mode: str) -> cfg_lib.NetworkConfig:
  """Paper nets except in tiny runs (2 x 32, initial std 0.5: fast on CPU, exploration fits the 0.25 rad scale)."""
  return cfg_lib.NetworkConfig(hidden=(32, 32), init_noise_std=0.5) if mode == "tiny" else cfg_lib.NetworkConfig()


def apply_overrides(env: cfg_lib.DanceEnvConfig, ppo: cfg_lib.PPOConfig, network: cfg_lib.NetworkConfig,
                    assignments: list[str]) -> tuple[cfg_lib.DanceEnvConfig, cfg_lib.PPOConfig,
                                                     cfg_lib.NetworkConfig]:
  """`--set` assignments on the three sections; env.episode_length alone also sets PPO's (they must agree)."""
  cfgs = overrides.apply_all({"env": env, "ppo": ppo, "network": network}, assignments)
  env, ppo, network = cfgs["env"], cfgs["ppo"], cfgs["network"]
  fields = {a.partition("=")[0].strip() for a in assignments}
  if "env.episode_length" in fields and "ppo.episode_length" not in fields:
    ppo = ppo.replace(episode_length=env.episode_length)
  return env, ppo, network


def load_inputs(conditioning: str, mode: str, robot: str = robots.DEFAULT_ROBOT, pae: pathlib.Path | None = None):
  """(clips, PAE model or None, representation API or None, representation name). The PAE: the one saved in
  `pae` (representation name 'path:<pae>'), else aibo's committed one."""
  if mode == "tiny":
    clips = testing.synthetic_clips(testing.TINY_NUM_CLIPS, testing.TINY_NUM_FRAMES, TINY_TASK_AMPLITUDE,
                                    TINY_TASK_OFFSET)
    if conditioning == "deepmimic":
      return clips, None, None, ""
    from dfm_jax import representation as rep  # pylint: disable=import-outside-toplevel
    return clips, testing.tiny_pae_model(), rep, "tiny-untrained"
  clips = motion.library_for(robot).all_clips()
  if mode == "cpu":
    clips = [c for c in clips if c.speed == 1.0][:10]
  if conditioning == "deepmimic":
    return clips, None, None, ""
  from dfm_jax import representation as rep  # pylint: disable=import-outside-toplevel
  if pae is not None:
    return clips, rep.load_model(pae), rep, f"path:{pae}"
  return clips, rep.load_committed(conditioning), rep, f"committed:{conditioning}"


def init_distributed() -> None:
  """jax.distributed.initialize() before any other JAX call, so brax's ppo.train spans every process's devices.
  jax reads JAX_COORDINATOR_ADDRESS itself; JAX_NUM_PROCESSES and JAX_PROCESS_ID are read here (on SLURM and other
  clusters jax detects all three when they are unset)."""
  env = {k: os.environ.get(k) for k in ("JAX_NUM_PROCESSES", "JAX_PROCESS_ID")}
  jax.distributed.initialize(num_processes=int(env["JAX_NUM_PROCESSES"]) if env["JAX_NUM_PROCESSES"] else None,
                             process_id=int(env["JAX_PROCESS_ID"]) if env["JAX_PROCESS_ID"] else None)
  print(f"jax.distributed: process {jax.process_index()} of {jax.process_count()}, "
        f"{jax.local_device_count()} local / {jax.device_count()} devices")


def main(argv=None) -> int:
  compile_cache.enable()
  parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
  parser.add_argument("--out", required=True, type=pathlib.Path, help="run folder (resumed if it exists)")
  parser.add_argument("--conditioning", default="dfm", choices=cfg_lib.CONDITIONINGS)
  parser.add_argument("--robot", default=robots.DEFAULT_ROBOT, choices=sorted(motion.LIBRARIES),
                      help="robots/<name>/: the env's robot and its motion library")
  parser.add_argument("--pae", type=pathlib.Path, default=None,
                      help="PAE model folder for dfm/fld (encode --save-models DIR writes DIR/dfm, DIR/fld); default: "
                           "aibo's committed model")
  parser.add_argument("--tiny", action="store_true", help="synthetic clips, tiny untrained PAE (tests)")
  parser.add_argument("--cpu", action="store_true", help="the CPU-sized configuration even on a GPU")
  parser.add_argument("--num-timesteps", type=int, default=None)
  parser.add_argument("--max-epochs", type=int, default=None, help="stop after this many epochs (tests)")
  parser.add_argument("--time-limit", type=float, default=None, metavar="SECONDS",
                      help="stop after the last epoch expected to end within this time (resume to go on)")
  parser.add_argument("--distributed", action="store_true",
                      help="multi-host run: jax.distributed.initialize() from JAX_COORDINATOR_ADDRESS, "
                           "JAX_NUM_PROCESSES, JAX_PROCESS_ID (see experiments/MULTI_GPU.md)")
  parser.add_argument("--set", nargs="+", default=[], metavar="SECTION.FIELD=VALUE",
                      help="override any config field, e.g. ppo.num_envs=8192 ppo.batch_size=2048 env.action_scale=0.3 "
                           "network.hidden=512,256 (sections: env, ppo, network)")
  args = parser.parse_args(argv)
  if args.robot != robots.DEFAULT_ROBOT and args.tiny:
    parser.error(f"--robot {args.robot}: --tiny's synthetic clips are aibo's; use --cpu")
  if args.robot != robots.DEFAULT_ROBOT and args.conditioning != "deepmimic" and args.pae is None:
    parser.error(f"--robot {args.robot} --conditioning {args.conditioning}: the committed PAE is aibo's; pass --pae "
                 f"DIR/{args.conditioning} from python -m dfm_jax.experiments.encode --robot {args.robot} "
                 "--save-models DIR")
  if args.distributed:
    init_distributed()
  mode = "tiny" if args.tiny else ("cpu" if args.cpu or jax.default_backend() == "cpu" else "gpu")
  if mode == "cpu" and not args.cpu:
    print("No GPU found: running the CPU-sized configuration (10 clips at speed 1.0, 32 envs, ~15 min on 2 "
          "cores); the paper-scale run needs a GPU.")
  env_cfg, ppo = configs(args.conditioning, mode, args.num_timesteps, args.robot)
  try:
    env_cfg, ppo, network = apply_overrides(env_cfg, ppo, network_config(mode), args.set)
  except ValueError as e:
    parser.error(str(e))
  clips, model, rep, rep_name = load_inputs(env_cfg.conditioning, mode, env_cfg.robot, args.pae)
  table = reference.build_reference_table(clips, env_cfg, model=model, rep=rep)
  train.train(args.out, env_cfg, ppo, table, [motion.library.clip_label(c) for c in clips], rep_name,
              max_epochs=args.max_epochs, network=network, time_limit_s=args.time_limit)
  return 0


if __name__ == "__main__":
  sys.exit(main())
