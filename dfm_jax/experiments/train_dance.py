"""Train a dance-imitation policy (DFM, or the FLD / DeepMimic baselines) on all 170 clips.

    python -m dfm_jax.experiments.train_dance --out runs/dfm                 # GPU: 8192 envs, MJX-Warp if installed
    python -m dfm_jax.experiments.train_dance --out runs/fld --conditioning fld
    python -m dfm_jax.experiments.train_dance --out /tmp/t --tiny            # tests: a tiny learnable task
    python -m dfm_jax.experiments.train_dance --out runs/mine --motions my_clips/ --include-library \
        --models-dir models/mine                                              # your own motion set
    python -m dfm_jax.experiments.train_dance --out runs/h --robot mit_humanoid --models-dir runs/encode_h/models

With --motions the policy imitates that set (plus the library with --include-library), encoded by the PAE of
--models-dir (from `encode --motions ... --save-models DIR`) or the committed one; the set's reconstruction error is
checked against the PAE's on its own training clips (the library, for the committed one) before any compute, and a
warning names the clips the PAE encodes badly.

With no GPU it runs a CPU-sized configuration (10 clips at speed 1.0, 32 envs) and says so. Re-running with the
same --out resumes from the last checkpoint; re-running a finished run reports it and leaves its folder untouched.
Writes DIR/summary.json, then evaluates the policy on its clips (Table IV MAE in rad, falls) and renders it beside
the reference: DIR/eval/ (mae.md, summary.json, GIFs). --out defaults to runs/train_dance-<UTC timestamp>.
"""

import argparse
import json
import os
import pathlib
import sys

from dfm_jax import xla_flags  # before jax: XLA reads XLA_FLAGS once
xla_flags.set_defaults()
# The physics in full float32, as MuJoCo Playground keeps it.
os.environ.setdefault("JAX_DEFAULT_MATMUL_PRECISION", "highest")

import jax  # noqa: E402
import numpy as np  # noqa: E402

from dfm_jax import motion, overrides, readers, robots  # noqa: E402
from dfm_jax.experiments import cli, compile_cache, evaluate  # noqa: E402
from dfm_jax.learning import config as cfg_lib  # noqa: E402
from dfm_jax.learning import reference, tiny, train  # noqa: E402


# --tiny task: hold an offset pose (knees +0.2 rad, head +0.3 rad) with small sines on top, from the home-pose
# action base (target = home + 0.25 a), so the untrained policy is measurably off and a known action fixes it.
TINY_TASK_OFFSET = np.array([0.0, 0.0, 0.2] * 4 + [0.3, 0.3])
TINY_TASK_AMPLITUDE = 0.1


def configs(conditioning: str, mode: str, num_timesteps: int | None,
            robot: str = robots.DEFAULT_ROBOT) -> tuple[cfg_lib.DanceEnvConfig, cfg_lib.PPOConfig]:
  """'gpu': FLD's PPO at 8192 envs, 36.8 M steps in 17 epochs; 'cpu': about 23 min on 2 cores; 'tiny': a learnable task
  in seconds for tests (fixed lr, no adaptive KL: on 16 envs the first epoch's KL estimate is noise and collapses the
  lr)."""
  env = cfg_lib.DanceEnvConfig(conditioning=conditioning, robot=robot)
  ppo = cfg_lib.PPOConfig()
  # GPU: the fastest configuration measured to learn as well as FLD's 4096 envs (RESULTS.md, "PPO training").
  if mode == "gpu":
    ppo = ppo.replace(num_timesteps=36_765_696, num_envs=8192, batch_size=2048, num_evals=18)
  elif mode == "cpu":
    env = env.replace(episode_length=200, fld_start_stride=50)
    ppo = ppo.replace(num_timesteps=1_500_000, num_envs=32, batch_size=8, unroll_length=24, episode_length=200,
                      num_evals=11)
  elif mode == "tiny":
    env = tiny.tiny_env_config(conditioning, action_mode="home", action_scale=0.5)  # FLD's scale for "home".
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


def load_inputs(conditioning: str, mode: str, robot: str = robots.DEFAULT_ROBOT,
                models_dir: pathlib.Path | None = None):
  """(clips, PAE model or None, representation API or None, representation name). The PAE: `models_dir`/<conditioning>
  as `encode --save-models DIR` writes it (representation name 'path:<folder>'), else the robot's committed one."""
  if mode == "tiny":
    clips = tiny.synthetic_clips(tiny.TINY_NUM_CLIPS, tiny.TINY_NUM_FRAMES, TINY_TASK_AMPLITUDE,
                                    TINY_TASK_OFFSET)
    if conditioning == "deepmimic":
      return clips, None, None, ""
    from dfm_jax import representation as rep  # pylint: disable=import-outside-toplevel
    return clips, tiny.tiny_pae_model(), rep, "tiny-untrained"
  clips = motion.library_for(robot).all_clips()
  if mode == "cpu":
    clips = [c for c in clips if c.speed == 1.0][:10]
  if conditioning == "deepmimic":
    return clips, None, None, ""
  from dfm_jax import representation as rep  # pylint: disable=import-outside-toplevel
  if models_dir is not None:
    # Absolute, so that the policy finds its PAE from any folder (evaluate, transitions, export_bundle).
    folder = (models_dir / conditioning).absolute()
    return clips, rep.load_model(folder), rep, f"path:{folder}"
  name = rep.committed_name(conditioning, robot)
  return clips, rep.load_committed(name), rep, f"committed:{name}"


def motion_inputs(args, clips, model, rep_name: str, conditioning: str):
  """(clips, rows, model, representation name) for --motions: the user's set (plus `clips` with --include-library),
  the table rows that training draws from (`cli.library_mix`), and the quality-gate warning, printed before anything
  compiles."""
  from dfm_jax.experiments.encode import quality_gate  # pylint: disable=import-outside-toplevel
  user = cli.load_motion_set(args)
  if model is not None:
    from dfm_jax import representation as rep  # pylint: disable=import-outside-toplevel
    warning, line = quality_gate(model, user, getattr(args, "robot", robots.DEFAULT_ROBOT), rep.recorded_dir(rep_name))
    print(warning or f"{line}: fine", flush=True)
  rows = cli.library_mix(args, len(user), len(clips))
  return user + (list(clips) if args.include_library else []), rows, model, rep_name


# End-of-run evaluation per configuration: clips (None: all the run trained on) and the GIFs (clips, s, size, fps),
# small on CPU, where rendering is software (OSMesa) and the rollout shares the 2 cores.
END_EVAL = {"tiny": dict(num_clips=None, gif_clips=1, gif_seconds=0.2, gif_size=(64, 48), gif_fps=10.0),
            "cpu": dict(num_clips=2, gif_clips=2, gif_seconds=3.0, gif_size=(160, 120), gif_fps=25.0),
            "gpu": dict(num_clips=None, gif_clips=2, gif_seconds=4.0, gif_size=(320, 240), gif_fps=25.0)}


def evaluate_run(out: pathlib.Path, mode: str, motions: list | None = None, groups: list[str] | None = None) -> dict:
  """RUN/eval/ for a complete run: kept when it is newer than the run's summary (a finished run re-run), else
  written by `evaluate.end_of_run`."""
  summary, done = out / "summary.json", out / "eval" / "summary.json"
  if done.exists() and done.stat().st_mtime >= summary.stat().st_mtime:
    result = json.loads(done.read_text())
    name = next(iter(result["mae_rad"]))
    print(f"evaluation (already done, {done}): tracking MAE {result['mae_rad'][name]:.4f} rad, falls "
          f"{result['falls'][name]} of {result['num_clips'][name]} clips")
    evaluate.print_groups(result, name)
    for path in result.get("gifs", []):
      print(f"  video: {path}")
    return result
  return evaluate.end_of_run(out, **END_EVAL[mode], motions=motions, groups=groups)


def main(argv=None) -> int:
  compile_cache.enable()
  parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
  cli.add_out(parser, "train_dance", "run folder (resumed if it exists)")
  parser.add_argument("--conditioning", default="dfm", choices=cfg_lib.CONDITIONINGS)
  parser.add_argument("--robot", default=robots.DEFAULT_ROBOT, choices=sorted(motion.LIBRARIES),
                      help="robots/<name>/: the env's robot and its motion library")
  parser.add_argument("--models-dir", type=pathlib.Path, default=None,
                      help="the PAE of DIR/<conditioning> for dfm/fld, as `encode --save-models DIR` writes it (a "
                           "motion set's or another robot's); default: the robot's committed models")
  parser.add_argument("--tiny", action="store_true", help="synthetic clips, tiny untrained PAE (tests)")
  parser.add_argument("--cpu", action="store_true", help="the CPU-sized configuration even on a GPU")
  parser.add_argument("--num-timesteps", type=int, default=None)
  parser.add_argument("--max-epochs", type=int, default=None, help="stop after this many epochs (tests)")
  parser.add_argument("--time-limit", type=float, default=None, metavar="SECONDS",
                      help="stop after the last epoch expected to end within this time (resume to go on)")
  parser.add_argument("--no-eval", action="store_true", help="skip the end-of-run evaluation and videos")
  parser.add_argument("--set", nargs="+", default=[], metavar="SECTION.FIELD=VALUE",
                      help="override any config field, e.g. ppo.num_envs=8192 ppo.batch_size=2048 env.action_scale=0.3 "
                           "network.hidden=512,256 (sections: env, ppo, network)")
  m = cli.add_motion_set(parser)
  cli.add_library_mix(m, "imitate")
  args = parser.parse_args(argv)
  if not args.motions and (args.include_library or args.csv_fps or args.extend):
    parser.error("--include-library, --csv-fps, --extend: only with --motions PATH...")
  cli.check_library_mix(parser, args)
  if args.robot != robots.DEFAULT_ROBOT and args.tiny:
    parser.error(f"--robot {args.robot}: --tiny's synthetic clips are aibo's; use its library")
  if args.conditioning != "deepmimic" and args.models_dir is None and not args.tiny:
    from dfm_jax.representation import checkpoint  # pylint: disable=import-outside-toplevel
    committed = checkpoint.committed_dir(args.robot)
    if not (committed / args.conditioning / "config.json").is_file():
      parser.error(f"--robot {args.robot} --conditioning {args.conditioning}: no committed PAE at "
                   f"{committed / args.conditioning}; pass --models-dir DIR from python -m "
                   f"dfm_jax.experiments.encode --robot {args.robot} --save-models DIR")
  if args.models_dir is not None and args.conditioning == "deepmimic":
    parser.error("--models-dir: DeepMimic conditioning uses no PAE (the policy sees the reference frames); leave it "
                 "out, or pass --conditioning dfm or fld")
  problem = args.models_dir is not None and cli.missing_models(args.models_dir, (args.conditioning,))
  if problem:
    parser.error(problem)
  mode = "tiny" if args.tiny else ("cpu" if args.cpu or jax.default_backend() == "cpu" else "gpu")
  if mode == "cpu" and not args.cpu:
    # Measured on 2 idle cores, cold compilation cache: 23 min in all (experiments/RESULTS.md, "CPU scale").
    print("No GPU found: running the CPU-sized configuration (10 clips at speed 1.0, 32 envs; about 23 min on 2 "
          "idle cores, more on a busy machine); the paper-scale run needs a GPU.")

  try:
    env_cfg, ppo = configs(args.conditioning, mode, args.num_timesteps, args.robot)
    env_cfg, ppo, network = apply_overrides(env_cfg, ppo, network_config(mode), args.set)
  except ValueError as e:  # A bad --set value or name, or a field out of its range (cfg_lib.ConfigError).
    parser.error(str(e))
  try:
    train.check_config(env_cfg, ppo)  # Before the inputs load and the PAE compiles.
    clips, model, rep, rep_name = load_inputs(env_cfg.conditioning, mode, env_cfg.robot, args.models_dir)
    rows, groups = None, None
    if args.motions:
      num_library = len(clips) if args.include_library else 0
      clips, rows, model, rep_name = motion_inputs(args, clips, model, rep_name, env_cfg.conditioning)
      groups = [evaluate.OWN] * (len(clips) - num_library) + [evaluate.LIBRARY] * num_library
    table = reference.build_reference_table(clips, env_cfg, model=model, rep=rep)
    labels = [motion.library.clip_label(c) for c in clips]
    if rows is not None and len(rows) != len(clips):  # Episodes draw table rows uniformly: a repeated row, more often.
      table, labels = reference.select_clips(table, rows), [labels[i] for i in rows]
    live = None
    if env_cfg.live_reference:  # Switches and tempo changes play the library's dances as the runtime does.
      from dfm_jax.learning import live_reference  # pylint: disable=import-outside-toplevel
      live = live_reference.from_library(model, robot=env_cfg.robot)
    summary = train.train(args.out, env_cfg, ppo, table, labels, rep_name,
                          max_epochs=args.max_epochs, network=network, time_limit_s=args.time_limit, live=live)
  except (cfg_lib.ConfigError, train.TrainingError, readers.FileFormatError) as e:  # a damaged --models-dir too
    print(f"error: {e}", file=sys.stderr)
    return 2
  if summary.get("complete") and not args.no_eval:
    evaluate_run(args.out.resolve(), mode, clips if args.motions else None, groups)
  return 0


if __name__ == "__main__":
  sys.exit(main())
