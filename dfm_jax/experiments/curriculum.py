"""Multi-task dancing (DFM, Motion Learning): encode -> imitate until the imitation reward passes 0.9 -> a locomotion or
gaze curriculum resumed from the imitation policy, then an evaluation sweep. `locomotion.py` and `gaze.py` call
`main` with their task.

Run folder: `1_imitation/` and `2_<task>/` (each a `train.py` run folder: config, metrics, TensorBoard, checkpoints,
policy, summary), `eval/` (see `task_eval.py`) and `summary.json` (`yaw_rate_rmse` or `head_angle_rmse_rad`, and
`imitation_mae_rad`). Re-running with the same --out resumes at the stage and step where the run stopped: stage 1
resumes until it passed the gate or trained its whole budget, stage 2 resumes from its own checkpoints.

The representation is the committed one (`dfm_jax/representation/models`, trained by `experiments.encode`), or
`--from-policy DIR` skips stage 1 and starts the curriculum from an existing imitation policy (e.g. the committed
dance policy or a `train_dance` run's `policy/`).
"""

import argparse
import json
import os
import pathlib
import sys
import time

from dfm_jax import xla_flags  # before jax: XLA reads XLA_FLAGS once
xla_flags.set_defaults()
os.environ.setdefault("JAX_DEFAULT_MATMUL_PRECISION", "highest")

import jax  # noqa: E402

from dfm_jax import atomic, motion, overrides, readers, robots  # noqa: E402
from dfm_jax.experiments import cli, compile_cache, task_eval, train_dance  # noqa: E402
from dfm_jax.learning import config as cfg_lib  # noqa: E402
from dfm_jax.learning import policy as policy_lib  # noqa: E402
from dfm_jax.learning import reference, train  # noqa: E402

IMITATION_GATE = train.IMITATION_GOAL  # DFM: task rewards are introduced once imitation passes 0.9.
SUMMARY_KEY = {"locomotion": "yaw_rate_rmse", "gaze": "head_angle_rmse_rad"}
UNITS = {"locomotion": "rad/s", "gaze": "rad"}  # Of SUMMARY_KEY's figure.
CURRICULUM_STEPS = {"gpu": 60_000_000, "cpu": 1_000_000, "tiny": 12_800}


def _stage_done(folder: pathlib.Path) -> dict | None:
  """The imitation stage's summary if it passed the gate or trained its whole budget, else None (resume it)."""
  path = folder / "summary.json"
  if not path.exists():
    return None
  summary = readers.read_json(path)
  passed = summary.get("imitation_reward", float("nan")) >= IMITATION_GATE
  return summary if (passed or summary.get("complete")) else None


def _finished(out: pathlib.Path, task: str) -> dict | None:
  """The run's summary.json if it was written after its curriculum stage completed (the whole chain is done)."""
  final, stage2 = out / "summary.json", out / f"2_{task}" / "summary.json"
  if train.finished_summary(stage2.parent) is None or not final.exists():
    return None
  return json.loads(final.read_text()) if final.stat().st_mtime >= stage2.stat().st_mtime else None


def inputs_for(meta: dict, conditioning: str, mode: str = "", robot: str = robots.DEFAULT_ROBOT):
  """Clips and PAE model of an imitation policy of `robot` (its own clip list when it names library clips)."""
  if mode == "tiny" or all(n.startswith("synthetic_") for n in meta.get("clips", [])):
    return train_dance.load_inputs(conditioning, "tiny")
  clips = motion.library_for(robot).clips_from_labels(meta["clips"])
  rep_name = meta.get("representation", "")
  if conditioning == "deepmimic":
    return clips, None, None, ""
  from dfm_jax import representation as rep  # pylint: disable=import-outside-toplevel
  return clips, rep.load_recorded(rep_name), rep, rep_name


def run_chain(task: str, out: pathlib.Path, mode: str, conditioning: str = "dfm",
              from_policy: pathlib.Path | None = None, imitation_steps: int | None = None,
              curriculum_steps: int | None = None, assignments: tuple[str, ...] = (),
              time_limit_s: float | None = None, robot: str = robots.DEFAULT_ROBOT) -> pathlib.Path:
  """Stages 1 and 2 (see the module docstring) for `robot` (a --from-policy's own); returns the curriculum policy
  folder."""
  t0 = time.time()
  out.mkdir(parents=True, exist_ok=True)
  print(f"run folder: {out.resolve()}  ({task} curriculum, {mode} configuration, robot {robot})")
  env_cfg, ppo = train_dance.configs(conditioning, mode, imitation_steps, robot)
  stage1 = out / "1_imitation"
  meta = None
  imitation_policy = stage1 / "policy"
  if from_policy is not None:  # The curriculum keeps the imitation policy's env (its observation and clips).
    _, env_cfg, meta = policy_lib.load_policy(from_policy)
    imitation_policy = pathlib.Path(from_policy)
    print(f"stage 1 skipped: starting from the imitation policy {imitation_policy}")
  env_cfg, ppo, network = train_dance.apply_overrides(env_cfg, ppo, train_dance.network_config(mode),
                                                     list(assignments))
  clips, model, rep, rep_name = (inputs_for(meta, env_cfg.conditioning, mode, env_cfg.robot) if meta else
                                 train_dance.load_inputs(env_cfg.conditioning, mode, env_cfg.robot))
  names = [motion.library.clip_label(c) for c in clips]
  if from_policy is None and _stage_done(stage1) is None:
    print(f"stage 1: dance imitation until the imitation reward passes {IMITATION_GATE}")
    table = reference.build_reference_table(clips, env_cfg, model=model, rep=rep)
    train.train(stage1, env_cfg, ppo, table, names, rep_name, network=network, time_limit_s=time_limit_s,
                stop_at_imitation=IMITATION_GATE)
    if _stage_done(stage1) is None:
      raise SystemExit(f"stage 1 stopped before the gate (see {stage1 / 'summary.json'}); run the same command "
                       "again to resume it")
  gate = _stage_done(stage1) if from_policy is None else None
  if gate is not None and gate["imitation_reward"] < IMITATION_GATE:
    print(f"warning: stage 1 trained its whole budget at imitation reward {gate['imitation_reward']:.3f} < "
          f"{IMITATION_GATE}; the curriculum starts anyway")

  cur_cfg = stage2_env_config(env_cfg, task, assignments)
  steps = curriculum_steps if curriculum_steps is not None else CURRICULUM_STEPS[mode]
  cur_ppo = ppo.replace(num_timesteps=steps, episode_length=cur_cfg.episode_length)
  table = reference.build_reference_table(clips, cur_cfg, model=model, rep=rep)
  init = policy_lib.extend_observation(policy_lib.load_params(imitation_policy), cur_cfg.command_size)
  network = _network_of(imitation_policy, network)
  remaining = None if time_limit_s is None else max(time_limit_s - (time.time() - t0), 1.0)
  print(f"stage 2: {task} curriculum (Table III scales), resumed from {imitation_policy}")
  train.train(out / f"2_{task}", cur_cfg, cur_ppo, table, names, rep_name, network=network,
              time_limit_s=remaining, init_params=init)
  return out / f"2_{task}" / "policy"


def stage2_env_config(imitation: cfg_lib.DanceEnvConfig, task: str,
                      assignments: tuple[str, ...] = ()) -> cfg_lib.DanceEnvConfig:
  """The curriculum's env (`curriculum_env_config`), with the `--set env.*` assignments applied again on top, so
  that what the user set explicitly wins over the curriculum's own settings (Table III scales, the gaze head gain)."""
  env_assignments = [a for a in assignments if a.strip().startswith("env.")]
  return overrides.apply_all({"env": cfg_lib.curriculum_env_config(imitation, task)}, env_assignments)["env"]


def _network_of(policy_folder: pathlib.Path, default: cfg_lib.NetworkConfig) -> cfg_lib.NetworkConfig:
  """The imitation policy's layer sizes (brax's saved network config), so its params fit the curriculum net."""
  saved = readers.read_json(pathlib.Path(policy_folder) / "ppo_network_config.json")
  hidden = saved.get("network_factory_kwargs", {}).get("policy_hidden_layer_sizes")
  return default.replace(hidden=tuple(int(h) for h in hidden)) if hidden else default


def _robot(parser: argparse.ArgumentParser, args, task: str) -> str:
  """The run's robot: --robot, else that of the first policy folder given, else aibo; refuses policies of another
  robot, and a robot the task or --tiny cannot take, before anything loads."""
  given = [(flag, folder) for flag, folder in (("--from-policy", args.from_policy), ("--policy", args.policy),
                                                ("--baseline", args.baseline)) if folder is not None]
  robot = args.robot or (policy_lib.trained_robot(given[0][1]) if given else robots.DEFAULT_ROBOT)
  for flag, folder in given:
    problem = cli.wrong_robot_policy(flag, folder, robot)
    if problem:
      parser.error(problem)
  if args.tiny and robot != robots.DEFAULT_ROBOT:
    parser.error(f"--robot {robot}: --tiny's synthetic clips are aibo's; drop --tiny (--cpu is the small size)")
  if task == "gaze" and not robots.load_robot(robot).head_joints:
    parser.error(f"--robot {robot}: the gaze task commands the head, and robots/{robot}/robot.json lists no "
                 "head_joints; run python -m dfm_jax.experiments.locomotion for this robot")
  return robot


def main(task: str, argv=None) -> int:
  compile_cache.enable()
  parser = argparse.ArgumentParser(
      prog=f"python -m dfm_jax.experiments.{task}",
      description=f"DFM {task} curriculum: imitate until imitation reward 0.9, then {task} while dancing, then "
                  "evaluate (see dfm_jax/experiments/curriculum.py).")
  cli.add_out(parser, task, "run folder (re-run it to resume)")
  parser.add_argument("--conditioning", default="dfm", choices=cfg_lib.CONDITIONINGS)
  parser.add_argument("--robot", default=None, choices=sorted(motion.LIBRARIES),
                      help=f"robots/<name>/ (default {robots.DEFAULT_ROBOT}, or --from-policy's robot)")
  parser.add_argument("--tiny", action="store_true", help="synthetic clips and tiny nets (tests, seconds)")
  parser.add_argument("--cpu", action="store_true", help="the CPU-sized configuration even on a GPU")
  parser.add_argument("--from-policy", type=pathlib.Path, default=None,
                      help="skip stage 1: start the curriculum from this imitation policy folder")
  parser.add_argument("--imitation-steps", type=int, default=None, help="stage 1 env-step budget")
  parser.add_argument("--curriculum-steps", type=int, default=None, help="stage 2 env-step budget")
  parser.add_argument("--time-limit", type=float, default=None, metavar="SECONDS",
                      help="stop training (resumably) so that both stages end within this time")
  parser.add_argument("--eval-only", action="store_true",
                      help=f"evaluate the committed {task} policy (or --policy) against the committed dance policy")
  parser.add_argument("--policy", type=pathlib.Path, default=None, help="with --eval-only: the policy to evaluate")
  parser.add_argument("--baseline", type=pathlib.Path, default=None,
                      help="imitation-only policy to compare with (default: the run's stage 1 or the committed dfm)")
  parser.add_argument("--eval-clips", type=int, default=None, help="clips in the evaluation sweep (default 10)")
  parser.add_argument("--no-eval", action="store_true", help="train only (evaluate later with --eval-only)")
  parser.add_argument("--set", nargs="+", default=[], metavar="SECTION.FIELD=VALUE",
                      help="override any config field (sections env, ppo, network), e.g. ppo.num_envs=2048")
  args = parser.parse_args(argv)
  robot = _robot(parser, args, task)
  try:
    env_cfg, ppo = train_dance.configs(args.conditioning, "tiny" if args.tiny else "cpu", None, robot)
    train_dance.apply_overrides(env_cfg, ppo, train_dance.network_config("cpu"), args.set)
  except ValueError as e:
    parser.error(str(e))
  mode = "tiny" if args.tiny else ("cpu" if args.cpu or jax.default_backend() == "cpu" else "gpu")
  if mode == "cpu" and not args.cpu and not args.eval_only:
    print("No GPU found: running the CPU-sized configuration (10 clips at speed 1.0, 32 envs); the paper-scale "
          "run needs a GPU.")
  if args.eval_only:
    policy = args.policy or policy_lib.committed_dir(robot) / task
    baseline = args.baseline or policy_lib.committed_dir(robot) / "dfm"
    flag = robots.robot_flag(robot)
    if not (policy / policy_lib.META_FILE).exists():
      parser.error(f"--eval-only: no policy at {policy}; train one with python -m dfm_jax.experiments.{task}{flag} "
                   "--out DIR and pass --policy DIR/2_<task>/policy")
  elif _finished(args.out, task) is not None:
    result = _finished(args.out, task)
    print(f"run folder {args.out.resolve()} already finished (summary.json): {SUMMARY_KEY[task]} "
          f"{result[SUMMARY_KEY[task]]:.3f} {UNITS[task]}, imitation MAE {result['imitation_mae_rad']:.4f} rad; "
          "nothing trained, nothing written. A new --out starts another run")
    return 0
  else:
    try:
      policy = run_chain(task, args.out, mode, args.conditioning, args.from_policy, args.imitation_steps,
                         args.curriculum_steps, tuple(args.set), args.time_limit, robot)
    except (cfg_lib.ConfigError, train.TrainingError) as e:
      print(f"error: {e}", file=sys.stderr)
      return 2
    baseline = args.baseline or args.from_policy or args.out / "1_imitation" / "policy"
    if args.no_eval:
      print(f"trained: {policy}; evaluate with --eval-only --policy {policy} --baseline {baseline}")
      return 0
  result = task_eval.evaluate(task, policy, baseline, args.out / "eval", args.eval_clips)
  summary = {SUMMARY_KEY[task]: result[SUMMARY_KEY[task]], "imitation_mae_rad": result["imitation_mae_rad"],
             "task": task, "policy": str(policy), "baseline": str(baseline), "eval": result}
  for stage in ("1_imitation", f"2_{task}"):
    path = args.out / stage / "summary.json"
    if path.exists():
      summary[stage] = readers.read_json(path)
  atomic.write_json(args.out / "summary.json", summary)
  print(f"{SUMMARY_KEY[task]} {summary[SUMMARY_KEY[task]]:.3f} {UNITS[task]}, imitation MAE "
        f"{summary['imitation_mae_rad']:.4f} rad; results: {args.out.resolve()}/summary.json, figures in "
        f"{(args.out / 'eval').resolve()}")
  return 0
