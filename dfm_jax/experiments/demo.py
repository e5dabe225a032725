"""The demo (`make demo`): videos of aibo dancing and the paper-style figures, from the committed artefacts, on CPU.

    python -m dfm_jax.experiments.demo --out runs/demo
    python -m dfm_jax.experiments.demo --robot mit_humanoid          # the humanoid's gaits and its DFM policy
    python -m dfm_jax.experiments.demo --policy runs/train_dance-<stamp>/policy  # your own policy
    python -m dfm_jax.experiments.demo --motions my_clips/ --models-dir models/mine --policy runs/mine/policy

Always: the designer's reference dances played kinematically (GIF). With the committed representation models
(dfm_jax/representation/models/): Figs. 4-6 of the representation (reconstruction, latents, frequency vs speed).
With the committed DFM dance policy (dfm_jax/learning/policies/dfm/, or `--policy DIR`) as well: the policy dancing
each clip beside its reference (GIF), a latent transition between two dances (GIF), Fig. 4 with the policy's joint
angles and Fig. 7 (head joint velocities through a transition). With --motions the videos and Figs. 4-5 show your
clips instead of library dances (the transition: your first two clips), encoded by the PAE of --models-dir. Anything
missing is listed under `skipped` in summary.json with the command that produces it. The policy runs in its own env
config with noise off; `--set env.FIELD=VALUE` changes it after that, and the effective one is written to config.json.
"""

import argparse
import pathlib
import sys
import time

from dfm_jax import xla_flags  # before jax: XLA reads XLA_FLAGS once
xla_flags.set_defaults()
from dfm_jax import viz  # noqa: E402  before mujoco: it picks the headless GL backend

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from dfm_jax import atomic, motion, overrides, readers, robots  # noqa: E402
from dfm_jax.experiments import cli  # noqa: E402

ENCODE_COMMAND = ("python -m dfm_jax.experiments.encode --out runs/encode --save-models "
                  "dfm_jax/representation/models")


def parse_args(argv=None) -> argparse.Namespace:
  p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
  cli.add_out(p, "demo")
  p.add_argument("--robot", default=robots.DEFAULT_ROBOT, choices=sorted(motion.LIBRARIES),
                 help="robots/<name>/: the robot, its library and its committed PAE and DFM policy")
  p.add_argument("--policy", type=pathlib.Path, default=None,
                 help="a DFM policy folder, e.g. a train_dance run's DIR/policy (default: the committed one)")
  p.add_argument("--dances", nargs="+", default=None,
                 help="library clips to show (default: robot.json's figures.demo_dances)")
  p.add_argument("--seconds", type=float, default=4.0, help="length of each video")
  p.add_argument("--size", default="320x240", help="WIDTHxHEIGHT of one video panel")
  p.add_argument("--fps", type=float, default=25.0, help="video frame rate (GIF: 25 or 50 are exact)")
  p.add_argument("--tiny", action="store_true", help="smoke test: tiny videos, one dance")
  p.add_argument("--models-dir", type=pathlib.Path, default=None,
                 help="the PAE of DIR/dfm and DIR/fld, as `encode --save-models DIR` writes it (default: committed)")
  cli.add_motion_set(p)
  p.add_argument("--set", nargs="+", default=[], metavar="SECTION.FIELD=VALUE",
                 help="override any DanceEnvConfig field of the policy's env (after noise off), e.g. "
                      "env.noise_level=1 (section: env)")
  args = p.parse_args(argv)
  from dfm_jax.learning.config import DanceEnvConfig  # pylint: disable=import-outside-toplevel
  try:  # The policy's config loads later; names, values and the config's checks are tried on the defaults now.
    overrides.apply_all({"env": DanceEnvConfig()}, args.set)
  except ValueError as e:
    p.error(str(e))
  if args.motions and args.dances is not None:
    p.error("--motions shows your clips: expected no --dances with it")
  args.dances = list(motion.figure_dances(args.robot, "demo_dances")) if args.dances is None else args.dances
  if not args.motions and (args.csv_fps or args.extend):
    p.error("--csv-fps, --extend: only with --motions PATH...")
  problem = args.models_dir is not None and cli.missing_models(args.models_dir, ("dfm", "fld"))
  if problem:
    p.error(problem)
  names = motion.library_for(args.robot).dance_names()
  unknown = [d for d in args.dances if d not in names]
  if unknown:
    p.error(f"--dances: unknown {unknown}; known for {args.robot}: {', '.join(names)}")
  try:
    args.size = tuple(int(v) for v in args.size.lower().split("x"))
    assert len(args.size) == 2 and min(args.size) > 0
  except (ValueError, AssertionError):
    p.error(f"--size: found {args.size!r}; expected WIDTHxHEIGHT, e.g. 320x240")
  if args.policy is not None and not (args.policy / "policy_meta.json").exists():
    p.error(f"--policy: no policy folder at {args.policy} (no policy_meta.json); pass a train_dance run's DIR/policy")
  problem = args.policy is not None and cli.wrong_robot_policy("--policy", args.policy, args.robot)
  if problem:
    p.error(problem)
  if args.tiny:
    args.dances, args.seconds, args.size, args.fps = args.dances[:1], 0.4, (64, 48), 10.0
  return args


def _save_figure(fig, path: pathlib.Path) -> pathlib.Path:
  tmp = path.with_name(f".{path.name}.tmp.png")
  fig.savefig(tmp, dpi=110)
  plt.close(fig)
  tmp.replace(path)
  return path


def demo_clips(args) -> tuple[list, tuple]:
  """(the clips to show, the transition's pair of clips): the user's set with --motions (its first two clips, or the
  robot's figures.demo_transition for a set of one), else the library dances of --dances."""
  library = motion.library_for(args.robot)
  clips = cli.load_motion_set(args, "[demo] ")
  if clips is None:
    clips = [library.build_clip(n) for n in args.dances]
  elif args.tiny:
    clips = clips[:1]
  pair = (tuple(clips[:2]) if args.motions and len(clips) >= 2 else
          tuple(library.build_clip(n) for n in motion.figure_dances(args.robot, "demo_transition")))
  return clips, pair


def render_references(args, clips, out: pathlib.Path) -> list[str]:
  """Kinematic playback of each clip (no policy, no physics): the first thing to look at."""
  paths = []
  for clip in clips:
    frames = viz.render_clip(clip, fps=args.fps, size=args.size, duration_s=args.seconds)
    paths.append(str(viz.write_gif(frames, out / f"reference_{clip.name}.gif", fps=args.fps)))
    print(f"[demo] {paths[-1]} ({len(frames)} frames)", flush=True)
  return paths


def load_representation(models_dir: pathlib.Path | None = None, robot: str = robots.DEFAULT_ROBOT):
  from dfm_jax import representation as rep  # pylint: disable=import-outside-toplevel
  if models_dir is not None:
    return {name: rep.load_model(models_dir / name) for name in ("dfm", "fld")}
  return {name: rep.load_committed(rep.committed_name(name, robot)) for name in ("dfm", "fld")}


def representation_figures(models, out: pathlib.Path, clip=None, robot: str = robots.DEFAULT_ROBOT) -> list[str]:
  """Figs. 4-6 of the representation stage, drawn by the encode experiment's own plotting code: Figs. 4-5 on `clip`
  (default robot.json's figures.dance, aibo: rear_leg_alternate), Fig. 6 on its figures.speed_dance (aibo:
  head_bob)."""
  from dfm_jax.experiments import encode  # pylint: disable=import-outside-toplevel
  library = motion.library_for(robot)
  spec = robots.load_robot(robot)
  clip = clip if clip is not None else library.build_clip(motion.figure_dance(spec))
  data = encode.frequency_vs_speed(models, library, motion.figure_dance(spec, "speed_dance"))
  return [str(encode.plot_reconstruction(models, clip, out, spec.figures.reconstruction_joints, spec.joint_names)),
          str(encode.plot_latents(models, clip, out)), str(encode.plot_frequency_vs_speed(data, out))]


def plot_policy_tracking(result, clip_name: str, out: pathlib.Path, robot: str = robots.DEFAULT_ROBOT) -> pathlib.Path:
  """Fig. 4 with the policy: reference (blue), reconstruction q* (orange), simulated joint angle (green)."""
  spec = robots.load_robot(robot)
  joints, names = spec.figures.reconstruction_joints, spec.joint_names
  t = np.arange(result.qpos.shape[0]) / result.fps
  fig, axes = plt.subplots(len(joints), 1, figsize=(9, 2.2 * len(joints)), sharex=True)
  for ax, joint in zip(axes, joints):
    j = names.index(joint)
    ax.plot(t, result.q_ref[:, j], color="tab:blue", label="reference")
    ax.plot(t, result.q_star[:, j], color="tab:orange", label="DFM reconstruction q*")
    ax.plot(t, result.joint_qpos[:, j], color="tab:green", label="policy (simulated)")
    ax.set_ylabel(f"{joint} [rad]")
  for ax in axes:  # A legend on every panel: each reads on its own.
    ax.legend(loc="upper right", fontsize=8)
  mae = float(result.tracking_error().mean())
  axes[0].set_title(f"{clip_name}: DFM policy tracking, MAE {mae:.3f} rad over all joints")
  axes[-1].set_xlabel("time [s]")
  return _save_figure(fig, out / "fig4_policy_tracking.png")


def plot_transition(result, switch_s: float, names: tuple[str, str], out: pathlib.Path,
                    robot: str = robots.DEFAULT_ROBOT) -> pathlib.Path:
  """Fig. 7: velocities of the transition experiment's measured joints (robot.json's figures.transition) through
  A -> B (aibo: head pitch and yaw); reference switched hard vs DFM policy (latent blend)."""
  t = np.arange(result.qpos.shape[0]) / result.fps
  spec = robots.load_robot(robot)
  joint_names, joints = spec.joint_names, spec.figures.transition.joints
  fig, axes = plt.subplots(len(joints), 1, figsize=(9, 2.25 * len(joints)), sharex=True, squeeze=False)
  axes = axes[:, 0]
  for ax, joint in zip(axes, joints):
    j = joint_names.index(joint)
    ax.plot(t, np.gradient(result.q_ref[:, j], 1 / result.fps), color="tab:gray", label="reference, hard switch")
    ax.plot(t, np.gradient(result.joint_qpos[:, j], 1 / result.fps), color="tab:green",
            label="DFM policy, latent transition")
    ax.axvspan(0, switch_s, color="tab:blue", alpha=0.08)
    ax.axvspan(switch_s, t[-1], color="tab:red", alpha=0.08)
    ax.set_ylabel(f"{joint} [rad/s]")
  for ax in axes:  # A legend on every panel: each reads on its own.
    ax.legend(loc="upper right", fontsize=8)
  axes[0].set_title(f"{names[0]} (blue) -> {names[1]} (red) at {switch_s:g} s")
  axes[-1].set_xlabel("time [s]")
  return _save_figure(fig, out / "fig7_transition.png")


def policy_outputs(args, models, clips, pair, out: pathlib.Path) -> dict[str, list[str]]:
  """The DFM policy (committed, or --policy) dancing each clip and a transition (videos), Figs. 4 and 7."""
  from dfm_jax.learning.env import DanceEnv  # pylint: disable=import-outside-toplevel
  from dfm_jax.learning.reference import build_reference_table  # pylint: disable=import-outside-toplevel
  from dfm_jax.viz import rollout as ro  # pylint: disable=import-outside-toplevel
  if args.policy is None:
    policy, env_config, _ = ro.load_committed_policy("dfm", args.robot)
  else:
    from dfm_jax.learning import policy as policy_lib  # pylint: disable=import-outside-toplevel
    policy, env_config, _ = policy_lib.load_policy(args.policy)
    if env_config.conditioning != "dfm":  # The latent transition below is DFM's; evaluate takes any policy.
      cli.fail(f"--policy: {args.policy} is a {env_config.conditioning} policy; the demo shows DFM policies "
               f"(python -m dfm_jax.experiments.evaluate --policy {args.policy} evaluates any)")
  env_config = overrides.apply_all({"env": env_config.replace(noise_level=0.0)}, args.set)["env"]
  atomic.write_json(out / "config.json", {"env": env_config.to_json(), "overrides": args.set})
  spec = robots.load_robot(args.robot)
  steps = int(round(args.seconds * spec.motion_fps))
  env = DanceEnv(env_config, build_reference_table(clips, env_config, models["dfm"]))
  videos, figures = [], []
  for i, name in enumerate(c.name for c in clips):
    result = ro.rollout(env, policy, clip=i, num_steps=steps)
    frames = viz.render_rollout(result.qpos, result.q_ref, fps=args.fps, size=args.size,
                                labels=("DFM policy", "reference"), robot_name=args.robot)
    videos.append(str(viz.write_gif(frames, out / f"policy_{name}.gif", fps=args.fps)))
    print(f"[demo] {videos[-1]}: tracking MAE {result.tracking_error().mean():.3f} rad, "
          f"fell: {bool(result.done.any())}", flush=True)
    if i == 0:
      figures.append(str(plot_policy_tracking(result, name, out, args.robot)))
  switch_s = max(args.seconds / 2, 0.1)
  table = ro.transition_table(models["dfm"], pair[0], pair[1], switch_s, duration_s=args.seconds + 0.02)
  result = ro.rollout(DanceEnv(env_config, table), policy, clip=0, num_steps=steps)
  frames = viz.render_rollout(result.qpos, result.q_ref, fps=args.fps, size=args.size,
                              labels=("DFM policy", "reference (hard switch)"), robot_name=args.robot)
  videos.append(str(viz.write_gif(frames, out / f"transition_{pair[0].name}_to_{pair[1].name}.gif", fps=args.fps)))
  figures.append(str(plot_transition(result, switch_s, (pair[0].name, pair[1].name), out, args.robot)))
  return {"videos": videos, "figures": figures}


def main(argv=None) -> dict:
  args = parse_args(argv)
  clips, pair = demo_clips(args)  # A bad motion file ends the demo here, before its folder exists.
  try:
    backend = viz.gl.ensure_headless()
  except viz.gl.RenderUnavailable as e:
    cli.fail(str(e))
  try:  # before the output folder: a damaged PAE folder ends the demo here (a missing one skips what needs it)
    models, missing = load_representation(args.models_dir, args.robot), None
  except readers.FileFormatError as e:
    cli.fail(str(e))
  except FileNotFoundError as err:
    models, missing = None, err
  out = args.out.absolute()
  out.mkdir(parents=True, exist_ok=True)
  start = time.perf_counter()
  print(f"[demo] output folder {out}; renderer {backend}", flush=True)
  summary = {"videos": render_references(args, clips, out), "figures": [], "skipped": []}
  if missing is not None:
    summary["skipped"].append({"what": "representation Figs. 4-6, and everything with the policy (it needs them)",
                               "why": str(missing), "command": ENCODE_COMMAND})
    from dfm_jax.viz import rollout as ro  # pylint: disable=import-outside-toplevel
    if not (ro.committed_policy_dir("dfm", args.robot) / "policy_meta.json").exists():
      summary["skipped"].append({"what": "policy videos (dances and transition), Fig. 4 with the policy, Fig. 7",
                                 "why": f"no committed DFM policy at {ro.committed_policy_dir('dfm', args.robot)}",
                                 "command": ro.TRAIN_COMMAND})
  if models is not None:
    summary["figures"] += representation_figures(models, out, clips[0] if args.motions else None, args.robot)
    try:
      extra = policy_outputs(args, models, clips, pair, out)
      summary["videos"] += extra["videos"]
      summary["figures"] += extra["figures"]
    except FileNotFoundError as err:
      from dfm_jax.viz.rollout import TRAIN_COMMAND  # pylint: disable=import-outside-toplevel
      summary["skipped"].append({"what": "policy videos (dances and transition), Fig. 4 with the policy, Fig. 7",
                                 "why": str(err), "command": TRAIN_COMMAND})
  summary.update(wall_s=time.perf_counter() - start, renderer=viz.gl.active_backend(),
                 command=" ".join(sys.argv) if argv is None else " ".join(["demo", *argv]))
  atomic.write_json(out / "summary.json", summary)
  for item in summary["skipped"]:
    print(f"[demo] SKIPPED {item['what']}:\n         {item['why']}\n         produce it with: {item['command']}")
  print(f"[demo] {len(summary['videos'])} videos, {len(summary['figures'])} figures in {summary['wall_s']:.0f} s; "
        f"list: {out / 'summary.json'}")
  return summary


if __name__ == "__main__":
  main()
