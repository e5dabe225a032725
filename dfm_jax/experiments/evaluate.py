"""Tracking accuracy (DFM Table IV, in simulation): each policy rolled out deterministically on every clip from frame 0
for the whole clip, MAE between the designer's joint positions and the simulated ones over all joints (aibo: 14).

    python -m dfm_jax.experiments.evaluate --out runs/eval                  # committed policies (dfm, fld, deepmimic)
    python -m dfm_jax.experiments.evaluate --policy runs/dfm/policy --clips 5 --out /tmp/eval   # first 5 dances
    python -m dfm_jax.experiments.evaluate --policy runs/dfm/policy --clips head_bob side_sway --speeds 1.0
    python -m dfm_jax.experiments.evaluate --policy runs/mine/policy --motions my_clips/ --out /tmp/eval_mine
    python -m dfm_jax.experiments.evaluate --robot mit_humanoid --policy runs/h/policy --out /tmp/eval_h

With --motions the policies are rolled out on that set (dfm_jax.motion.motion_set): clips of different lengths run
for the longest one, and each clip's MAE and falls count its own frames only (the table's valid_mask). A run trained
on a set of your own beside the library (train_dance --motions ... --include-library) is evaluated at its end on both,
and mae.md gives each group's MAE ("your set", "library") and the set's clips one by one.

Writes mae.md (per speed, per group and overall; per clip in mae.csv), summary.json ({"mae_rad": {policy: value}}) and
fig4_joint_tracking.png (reference, reconstruction and simulated angle for a rear-leg-lift dance, paper Fig. 4).
"""

import argparse
import os
import pathlib
import sys
import time

from dfm_jax import xla_flags  # before jax: XLA reads XLA_FLAGS once
xla_flags.set_defaults()
os.environ.setdefault("JAX_DEFAULT_MATMUL_PRECISION", "highest")

import numpy as np  # noqa: E402

from dfm_jax import atomic, motion, robots  # noqa: E402
from dfm_jax.experiments import cli, compile_cache  # noqa: E402
from dfm_jax.learning import env as env_lib  # noqa: E402
from dfm_jax.learning import policy as policy_lib  # noqa: E402
from dfm_jax.learning import reference  # noqa: E402
from dfm_jax.learning import rollout as rollout_lib  # noqa: E402

ROLLOUT_BATCH = 24  # clips per compiled rollout (envs in one vmap)
# Labels of the clips' groups: a motion set of the user's own and the robot's library.
OWN, LIBRARY = "your set", "library"


def select_clips(clips: list, dances=None, speeds=None, first: str | None = None) -> list:
  """The clips of `dances` (names, or an int N: the first N dances, the figure's dance `first`, default the default
  robot's figures.dance) at `speeds` (None: all)."""
  names = list(dict.fromkeys(c.name for c in clips))
  if isinstance(dances, int):
    first = first or motion.figure_dance(robots.DEFAULT_ROBOT)
    dances = sorted(names, key=lambda n: n != first)[:dances]
  elif dances is not None:
    unknown = sorted(set(dances) - set(names))
    if unknown:
      raise ValueError(f"--clips: unknown dances {unknown}; known: {', '.join(names)}")
  if speeds is not None:
    known = sorted({c.speed for c in clips})
    if set(speeds) - set(known):
      raise ValueError(f"--speeds: found {sorted(set(speeds) - set(known))}; the clips have speeds {known}")
  return [c for c in clips if (dances is None or c.name in dances) and (speeds is None or c.speed in speeds)]


def _inputs(meta: dict, num_clips: int | None, trained_clips: bool = False, motions: list | None = None,
            dances=None, speeds=None, robot: str = robots.DEFAULT_ROBOT):
  """Clips and PAE model as the policy was trained (tiny runs: synthetic clips and the tiny untrained PAE); all
  clips of the robot's library (aibo: 170), or with `trained_clips` the ones the policy was trained on; then
  `select_clips(dances, speeds)` and the first `num_clips` clips."""
  representation = meta.get("representation", "")
  if representation == "tiny-untrained" or all(n.startswith("synthetic_") for n in meta.get("clips", [])):
    from dfm_jax.experiments import train_dance  # pylint: disable=import-outside-toplevel
    clips, model, rep, _ = train_dance.load_inputs(meta["conditioning"], "tiny")
  else:
    library = motion.library_for(robot)
    clips, model, rep = library.all_clips(), None, None
    if trained_clips:
      clips = library.clips_from_labels(meta["clips"])
    if representation:  # DeepMimic's is empty
      from dfm_jax import representation as rep  # pylint: disable=import-outside-toplevel
      model = rep.load_recorded(representation)
  if motions is not None:
    clips = motions
  if dances is not None or speeds is not None:
    clips = select_clips(clips, dances, speeds, motion.figure_dance(robot))
  if num_clips:
    plot = [c for c in clips if getattr(c, "name", "") == motion.figure_dance(robot) and c.speed == 1.0]
    clips = (plot + [c for c in clips if not any(c is p for p in plot)])[:num_clips]  # identity: clips hold arrays
  return clips, model, rep


def evaluation_config(env_cfg, num_frames: int):
  """A policy's env config as Table IV evaluates it: clips of `num_frames` played whole from frame 0, noise off."""
  # Every rollout starts at frame 0, so FLD's held-latent reference is needed for that start only (the training
  # grid of starts would decode a whole clip per start and clip: over an hour for 170 clips on CPU).
  # Table IV's simulator is MJX's JAX physics for every policy, whichever backend trained it (physics_impl).
  # Each clip plays at its own speed: no switches or tempo changes, whatever the policy trained with.
  return env_cfg.replace(noise_level=0.0, episode_length=num_frames - 1, fld_start_stride=num_frames,
                         physics_impl="jax", warp_graph_mode="", switch_rate_hz=0.0, tempo_change_rate_hz=0.0)


def rollout(folder: pathlib.Path, num_clips: int | None = None, trained_clips: bool = False,
            batch: int = ROLLOUT_BATCH, motions: list | None = None, dances=None, speeds=None,
            groups: list[str] | None = None) -> dict:
  """Simulated joints [N, T, J] (and full qpos [N, T, 7 + J]; aibo J = 14) with reference and reconstruction, for
  every clip, noise off, no resets; clips run `batch` at a time (learning.rollout says why). `groups` labels each
  clip of `motions` (OWN or LIBRARY; default: all OWN)."""
  policy, env_cfg, meta = policy_lib.load_policy(folder)
  if motions is not None and groups is not None and len(groups) != len(motions):
    raise ValueError(f"groups: {len(groups)} labels for {len(motions)} clips")
  clips, model, rep = _inputs(meta, num_clips, trained_clips, motions, dances, speeds, env_cfg.robot)
  if motions is not None:
    groups = selected_groups(motions, groups, clips)
    if model is not None:  # the set's clips only: the library's are the model's own
      _quality_gate(model, [c for c, g in zip(clips, groups) if g == OWN], env_cfg.robot,
                    rep.recorded_dir(meta.get("representation", "")))
  num_frames = max(c.qpos.shape[0] for c in clips)
  env_cfg = evaluation_config(env_cfg, num_frames)
  table = reference.build_reference_table(clips, env_cfg, model=model, rep=rep)
  env = env_lib.DanceEnv(env_cfg, table)
  n = len(clips)
  progress = (lambda done, total: print(f"      clips {done}/{total}", flush=True)) if n > batch else None
  first, steps = rollout_lib.rollout(env, policy, np.arange(n), num_frames - 1, batch=batch, progress=progress)
  fld = env_cfg.conditioning == "fld"  # FLD's reference from frame 0 is the held-theta one of start 0.
  q_star = np.asarray(table.fld_q_star[:, 0, :num_frames] if fld else table.q_star)
  mask = np.asarray(reference.valid_mask(table))  # [N, T]; step k ends on frame k + 1.
  fell = ((steps["done"] > 0) & mask[:, 1:]).any(axis=1)
  qpos = np.concatenate([first["qpos"][:, None], steps["qpos"]], axis=1)
  q_sim = qpos[..., qpos.shape[-1] - env.robot.num_joints:]  # the joints follow the free base.
  return {"clips": clips, "qpos": qpos, "q_sim": q_sim, "q_ref": np.asarray(table.q_ref), "q_star": q_star,
          "fell": fell, "mask": mask, "conditioning": env_cfg.conditioning, "robot": env_cfg.robot,
          "groups": groups}


def selected_groups(motions: list, groups: list[str] | None, clips: list) -> list[str]:
  """The labels of `clips`, a selection (maybe reordered: `_inputs`) of `motions`' own clip objects, each labelled
  by `groups` (None: all OWN)."""
  label = {id(c): g for c, g in zip(motions, groups or [OWN] * len(motions))}
  return [label[id(c)] for c in clips]


def print_groups(summary: dict, name: str, print_fn=print) -> None:
  """One line per group of a run's evaluation summary (none for runs on the library alone)."""
  for group, mae in summary.get("mae_rad_by_group", {}).get(name, {}).items():
    print_fn(f"  {group}: tracking MAE {mae:.4f} rad, falls {summary['falls_by_group'][name][group]}")


def _quality_gate(model, clips: list, robot: str, model_dir: pathlib.Path | None) -> None:
  """Prints the motion set's reconstruction error against the model's on its own training clips
  (`encode.quality_gate`), before any rollout compiles."""
  from dfm_jax.experiments.encode import quality_gate  # pylint: disable=import-outside-toplevel
  if not clips:
    return
  warning, line = quality_gate(model, clips, robot, model_dir)
  print(warning or f"      {line}", flush=True)


def mae_tables(results: dict[str, dict]) -> tuple[list[dict], dict[str, float]]:
  """Per-clip rows and the overall MAE per policy (mean |q_ref - q_sim| over joints and frames)."""
  rows, overall = [], {}
  for name, r in results.items():
    mask = r.get("mask", np.ones(r["q_ref"].shape[:2], bool))  # padding of shorter clips counts for nothing.
    err = (np.abs(r["q_ref"] - r["q_sim"]).mean(axis=2) * mask).sum(axis=1) / mask.sum(axis=1)
    overall[name] = float(err.mean())
    groups = r.get("groups") or [""] * len(r["clips"])
    for clip, e, fell, group in zip(r["clips"], err, r["fell"], groups):
      rows.append({"policy": name, "clip": clip.name, "speed": clip.speed, "mae_rad": float(e), "fell": bool(fell),
                   "group": group})
  return rows, overall


def _mean_table(first: str, keys: list, rows: list[dict], names: list[str], field: str) -> list[str]:
  """Markdown rows of the mean MAE per `field` value (one per key) and policy."""
  lines = [f"| {first} | " + " | ".join(names) + " |", "|---|" + "---|" * len(names)]
  for k in keys:
    cells = [np.mean([r["mae_rad"] for r in rows if r["policy"] == n and r[field] == k] or [np.nan]) for n in names]
    lines.append(f"| {k:g} | " if isinstance(k, float) else f"| {k} | ")
    lines[-1] += " | ".join(f"{c:.4f}" for c in cells) + " |"
  return lines


def write_report(out: pathlib.Path, results: dict[str, dict]) -> dict:
  out.mkdir(parents=True, exist_ok=True)
  rows, overall = mae_tables(results)
  atomic.write_csv(out / "mae.csv", rows)
  names = list(results)
  # A set's speeds are each clip's own playback factors, not the library's five: it gets a row per clip instead.
  library_rows = [r for r in rows if r["group"] != OWN]
  own_rows = [r for r in rows if r["group"] == OWN]
  speeds = sorted({r["speed"] for r in library_rows})
  lines = _mean_table("speed" if library_rows else "all clips", speeds, library_rows, names, "speed")
  lines.append("| **all** | " + " | ".join(f"**{overall[n]:.4f}**" for n in names) + " |")
  groups = list(dict.fromkeys(r["group"] for r in rows if r["group"]))
  if own_rows:
    own_clips = list(dict.fromkeys(r["clip"] for r in own_rows))
    lines += ["", *_mean_table("your clip", own_clips, own_rows, names, "clip")]
  if len(groups) > 1:
    lines += ["", *_mean_table("group", groups, rows, names, "group")]
  falls = {n: int(sum(r["fell"] for r in rows if r["policy"] == n)) for n in names}
  first = next(iter(results.values()))
  joints, paper = first["q_ref"].shape[-1], robots.load_robot(first["robot"]).figures.paper_table_iv
  text = (f"# Tracking MAE (rad), designer reference vs simulated joints, all {joints} joints, whole clip\n\n"
          + "\n".join(lines) + f"\n\nClips with a fall: {falls}." + (f" {paper}" if paper else "") + "\n")
  atomic.write(out / "mae.md", text)
  summary = {"mae_rad": overall, "falls": falls, "num_clips": {n: len(r["clips"]) for n, r in results.items()}}
  if groups:
    summary["mae_rad_by_group"] = {n: {g: float(np.mean([r["mae_rad"] for r in rows if r["policy"] == n
                                                         and r["group"] == g])) for g in groups} for n in names}
    summary["falls_by_group"] = {n: {g: int(sum(r["fell"] for r in rows if r["policy"] == n and r["group"] == g))
                                     for g in groups} for n in names}
  atomic.write_json(out / "summary.json", summary)
  _plot(out / "fig4_joint_tracking.png", results)
  print(text)
  return summary


def _plot(path: pathlib.Path, results: dict[str, dict]) -> None:
  import matplotlib  # pylint: disable=import-outside-toplevel
  matplotlib.use("Agg")
  import matplotlib.pyplot as plt  # pylint: disable=import-outside-toplevel
  robot = next(iter(results.values()))["robot"]  # main() evaluates one robot at a time.
  plot_dance, plot_joints = motion.figure_dance(robot), robots.load_robot(robot).figures.tracking_joints
  fig, axes = plt.subplots(len(plot_joints), len(results), figsize=(4 * len(results), 2.5 * len(plot_joints)),
                           squeeze=False)
  for col, (name, r) in enumerate(results.items()):
    spec = robots.load_robot(r["robot"])
    names = [c.name for c in r["clips"]]
    i = names.index(plot_dance) if plot_dance in names else 0
    t = np.arange(r["q_ref"].shape[1]) / spec.motion_fps
    for row, joint in enumerate(plot_joints):
      j = spec.joint_index(joint)
      ax = axes[row, col]
      ax.plot(t, r["q_ref"][i, :, j], label="reference")
      ax.plot(t[:r["q_star"].shape[1]], r["q_star"][i, :, j], label="reconstruction")
      ax.plot(t, r["q_sim"][i, :, j], label="simulated")
      ax.set_title(f"{name}: {names[i]} {joint}", fontsize=8)
      ax.set_xlabel("s")
      ax.set_ylabel("rad")
  for ax in axes.flat:
    ax.legend(fontsize=7)
  fig.tight_layout()
  fig.savefig(path, dpi=100)
  plt.close(fig)


def render_beside_reference(result: dict, out: pathlib.Path, num_clips: int = 2, seconds: float = 3.0,
                            size: tuple[int, int] = (160, 120), fps: float = 25.0) -> list[str]:
  """GIFs of the first `num_clips` rollouts of `rollout` (simulated, left) beside their reference (right), the first
  `seconds` of each, in `out`. Raises viz.gl.RenderUnavailable (one line with the fix) without a GL library."""
  from dfm_jax import viz  # pylint: disable=import-outside-toplevel
  viz.gl.ensure_headless()
  steps = max(2, int(round(seconds * robots.load_robot(result["robot"]).motion_fps)))
  paths = []
  for i, clip in enumerate(result["clips"][:num_clips]):
    frames = viz.render_rollout(result["qpos"][i, :steps], result["q_ref"][i, :steps], fps=fps, size=size,
                                labels=("policy", f"reference {clip.name}"), robot_name=result["robot"])
    paths.append(str(viz.write_gif(frames, out / f"policy_{clip.name}_{clip.speed:g}x.gif", fps=fps)))
  return paths


def end_of_run(run_dir: pathlib.Path, num_clips: int | None = None, gif_clips: int = 2, gif_seconds: float = 3.0,
               gif_size: tuple[int, int] = (160, 120), gif_fps: float = 25.0, print_fn=print,
               motions: list | None = None, groups: list[str] | None = None) -> dict:
  """A finished run's policy (RUN/policy) on the clips it was trained on (the first `num_clips`; None: all; a run
  trained on a motion set passes its clips as `motions`): Table IV MAE (rad) and falls in RUN/eval (see
  `write_report`) and GIFs of the policy beside the reference there; the GIFs are skipped, with the fix printed,
  where no GL library is installed. Returns RUN/eval/summary.json's contents."""
  out = pathlib.Path(run_dir) / "eval"
  t0 = time.time()
  result = rollout(pathlib.Path(run_dir) / "policy", num_clips, trained_clips=motions is None, motions=motions,
                   groups=groups)
  summary = write_report(out, {result["conditioning"]: result})
  from dfm_jax.viz.gl import RenderUnavailable  # pylint: disable=import-outside-toplevel
  try:
    summary["gifs"] = render_beside_reference(result, out, gif_clips, gif_seconds, gif_size, gif_fps)
  except RenderUnavailable as err:  # The numbers stand without the pictures.
    summary["gifs"], summary["gifs_skipped"] = [], str(err)
  summary["wall_s"] = time.time() - t0
  atomic.write_json(out / "summary.json", summary)
  name = result["conditioning"]
  print_fn(f"evaluation of {pathlib.Path(run_dir) / 'policy'} on {summary['num_clips'][name]} of its clips "
           f"({summary['wall_s']:.0f} s): tracking MAE {summary['mae_rad'][name]:.4f} rad, falls "
           f"{summary['falls'][name]} of {summary['num_clips'][name]} clips; table {out / 'mae.md'}")
  print_groups(summary, name, print_fn)
  for path in summary["gifs"]:
    print_fn(f"  video: {path}")
  if summary.get("gifs_skipped"):
    print_fn(f"  videos skipped: {summary['gifs_skipped']}")
  return summary


def main(argv=None) -> int:
  compile_cache.enable()
  parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
  parser.add_argument("--robot", default=robots.DEFAULT_ROBOT, choices=sorted(motion.LIBRARIES),
                      help="the robot whose policies are evaluated (each --policy must be trained for it)")
  parser.add_argument("--policy", type=pathlib.Path, action="append",
                      help="policy folder (repeatable); default: the robot's committed dfm, fld (and aibo's deepmimic)")
  parser.add_argument("--clips", nargs="+", default=None, metavar="DANCE",
                      help="dances to evaluate (at every speed of --speeds), or a count N: the first N dances")
  parser.add_argument("--speeds", nargs="+", type=float, default=None, help="playback speeds (default: all)")
  parser.add_argument("--trained-clips", action="store_true",
                      help="evaluate each policy on the clips it was trained on (default: all 170 clips)")
  cli.add_out(parser, "evaluate")
  cli.add_motion_set(parser)
  args = parser.parse_args(argv)
  committed_dir = policy_lib.committed_dir(args.robot)
  committed = [committed_dir / n for n in ("dfm", "fld", "deepmimic")
               if (committed_dir / n / policy_lib.META_FILE).exists()]
  folders = args.policy or committed
  if not folders and args.robot != robots.DEFAULT_ROBOT:
    parser.error(f"--robot {args.robot}: no committed policies under {committed_dir}; pass --policy DIR/policy from "
                 f"train_dance --robot {args.robot}")
  for folder in folders:  # every folder before the first rollout, so that none fails after minutes of another's
    problem = policy_lib.folder_problem(folder) or cli.wrong_robot_policy("--policy", folder, args.robot)
    if problem:
      parser.error(problem)
  if args.clips and len(args.clips) == 1 and args.clips[0].isdigit():
    args.clips = int(args.clips[0])
  if not args.motions and (args.csv_fps or args.extend):
    parser.error("--csv-fps, --extend: only with --motions PATH...")
  if args.motions and (args.clips or args.trained_clips or args.speeds):
    parser.error("--motions evaluates the whole set: expected no --clips, --speeds or --trained-clips with it")
  motions = cli.load_motion_set(args)
  if not folders:
    raise FileNotFoundError(f"No committed policies under {policy_lib.POLICIES_DIR}; train one with "
                            "python -m dfm_jax.experiments.train_dance and pass --policy DIR/policy")
  results = {}
  for i, folder in enumerate(folders):
    print(f"[{i + 1}/{len(folders)}] rolling out {folder} ...", flush=True)
    t0 = time.time()
    try:
      r = rollout(folder, None, args.trained_clips, motions=motions, dances=args.clips, speeds=args.speeds)
    except (ValueError, FileNotFoundError) as e:  # a damaged policy, or the PAE its metadata names is gone
      cli.fail(str(e))
    name = folder.name if folder.name != "policy" else f"{r['conditioning']}:{folder.parent.name}"
    print(f"      {name}: {len(r['clips'])} clips x {r['q_sim'].shape[1]} frames in {time.time() - t0:.0f} s",
          flush=True)
    results[name] = r
  write_report(args.out, results)
  return 0


if __name__ == "__main__":
  sys.exit(main())
