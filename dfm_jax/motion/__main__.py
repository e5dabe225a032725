"""Command line for the motion library: `python -m dfm_jax.motion {list,export,plot,check,retarget,...} ...`."""

import argparse
import pathlib
import sys

import numpy as np
import tqdm

from dfm_jax import atomic, robots

from dfm_jax.motion import LIBRARIES, io, library_for, processing
from dfm_jax.motion.clip import SPEEDS, WINDOW, MotionError, check_clip, speed_report


def _cmd_list(args) -> int:
  print(f"{'name':26s} {'tag':10s} {'cycle s':>7s}  description")
  for name, tag, cycle_s, description in library_for(args.robot).describe():
    print(f"{name:26s} {tag:10s} {cycle_s:7.2f}  {description}")
  return 0


def _cmd_export(args) -> int:
  out = pathlib.Path(args.out)
  speeds = {"speeds": tuple(args.speeds)} if args.speeds else {}  # The library's own default speeds otherwise.
  clips = library_for(args.robot).all_clips(duration_s=args.duration, **speeds)
  for clip in tqdm.tqdm(clips, desc="export", unit="clip", disable=args.quiet):
    io.save_npz(clip, out / f"{clip.name}_x{clip.speed:g}.npz")
  print(f"wrote {len(clips)} clips to {out}")
  return 0


def _cmd_plot(args) -> int:
  from dfm_jax.motion.plot import plot_clip  # matplotlib only when plotting.
  library = library_for(args.robot)
  if args.name in library.dance_names():
    clip = library.build_clip(args.name, speed=args.speed, duration_s=args.duration)
  elif not pathlib.Path(args.name).suffix:
    raise MotionError(f"{args.name}: not a dance of robot '{args.robot}' (python -m dfm_jax.motion list --robot "
                      f"{args.robot}) nor a .npz/.csv file; expected one of those")
  else:
    clip = io.read(args.name, fps=args.fps, spec=robots.load_robot(args.robot))
    if args.speed != 1.0:
      clip = processing.change_speed(clip, args.speed)
  out = args.out or f"{pathlib.Path(args.name).stem}_x{args.speed:g}.png"  # Next to where it was asked for.
  print(f"wrote {plot_clip(clip, out)}")
  return 0


def _check_flags(args) -> None:
  """Flags are refused where they do not apply, before any file is read (a usage error, exit 2)."""
  files = [pathlib.Path(f) for f in args.files]
  npz = [str(f) for f in files if f.suffix.lower() == ".npz"]
  csvs = [str(f) for f in files if f.suffix.lower() == ".csv"]
  if args.fps is not None and npz:
    raise MotionError(f"{npz[0]}: option '--fps': given, but a .npz carries its own frame rate; expected --fps only "
                      "with .csv files (check .npz and .csv files in separate commands)")
  if args.degrees and npz:
    raise MotionError(f"{npz[0]}: option '--degrees': given, but a .npz stores radians; expected --degrees only "
                      "with .csv files")
  if csvs and args.fps is None:
    raise MotionError(f"{csvs[0]}: option '--fps': not given; expected --fps HZ, the frame rate of the recording "
                      "(CSV files carry none)")
  if args.out and len(files) > 1:
    raise MotionError(f"option '--out': one output file for {len(files)} inputs; expected --out-dir DIR for several "
                      "files (each is written as DIR/<name>.npz)")
  if args.out and pathlib.Path(args.out).is_dir():
    raise MotionError(f"{args.out}: option '--out': an existing directory; expected a file path such as "
                      f"{pathlib.Path(args.out) / (files[0].stem + '.npz')} (or --out-dir {args.out})")
  if args.out_dir and pathlib.Path(args.out_dir).exists() and not pathlib.Path(args.out_dir).is_dir():
    raise MotionError(f"{args.out_dir}: option '--out-dir': an existing file; expected a directory")
  targets = [pathlib.Path(args.out)] if args.out else [pathlib.Path(args.out_dir) / f"{f.stem}.npz" for f in files
                                                       ] if args.out_dir else []
  clash = [str(f) for f in files for t in targets if t.resolve() == f.resolve()]
  if clash:
    raise MotionError(f"{clash[0]}: option '--out'/'--out-dir': would overwrite the input; expected another path")
  if args.out and pathlib.Path(args.out).suffix.lower() != ".npz":
    raise MotionError(f"{args.out}: option '--out': the prepared clip is written as .npz; expected a path ending in "
                      ".npz")
  same = [(f, g) for i, f in enumerate(files) for g in files[i + 1:] if f.stem == g.stem]
  if args.out_dir and same:  # Each input is written as DIR/<stem>.npz: the second would replace the first.
    raise MotionError(f"{same[0][1]}: option '--out-dir': the same name as {same[0][0]}, so both would be written as "
                      f"{pathlib.Path(args.out_dir) / (same[0][0].stem + '.npz')}; expected inputs of distinct names "
                      "(check them in two runs, or rename one)")
  for target in targets[:1]:
    problem = atomic.unwritable(target)
    if problem:
      raise MotionError(f"{target}: option '--out'/'--out-dir': {problem}")


def _changes(raw, fixed) -> str:
  """What prepare did, with the speed factor actually applied (fixed.speed / raw.speed)."""
  parts = []
  if not np.isclose(raw.fps, fixed.fps):
    parts.append(f"resampled {raw.fps:g} -> {fixed.fps:g} fps")
  factor = fixed.speed / raw.speed
  if not np.isclose(factor, 1.0):
    parts.append(f"slowed by speed factor {factor:.3f} ({1 / factor:.3f}x slower; speed field {raw.speed:g} -> "
                 f"{fixed.speed:.3f})")
  if fixed.loop != raw.loop:
    parts.append(f"loop {raw.loop} -> {fixed.loop}")
  parts.append(f"{fixed.num_frames} frames ({fixed.duration_s:.2f} s), qvel derived from qpos")
  return "; ".join(parts)


def _without_factor(problem: str) -> str:
  return problem.split("; playing it at speed factor")[0]


def _hints(raw) -> list[str]:
  out = []
  if not speed_report(raw).ok:
    out.append("--fix-speed slows the clip to fit the servos")
  fps = raw.robot.motion_fps
  if raw.num_frames * fps / raw.fps < WINDOW:
    out.append("a looping clip is tiled to one window when prepared (--out)" if raw.loop else
               "--extend hold|mirror (or --loop, if it loops) makes a short clip one window long")
  if not np.isclose(raw.fps, fps) or out:
    out.append("--out FILE.npz (one file) or --out-dir DIR writes the prepared 100 Hz clip")
  return out


def _check_one(path: pathlib.Path, args) -> bool:
  """Checks (and with --fix-speed/--extend/--out, prepares and re-checks) one file; True if it passed."""
  notes = []
  try:
    raw = io.read(path, fps=args.fps, loop=args.loop, degrees=args.degrees, notes=notes,
                  spec=robots.load_robot(args.robot))
  except MotionError as e:
    print(f"{path}: INVALID: {e}")
    return False
  rep = speed_report(raw)
  # The only speed factor printed is one actually applied (the report's 1 / peak ratio differs slightly from it).
  summary = (f"{raw.num_frames} frames at {raw.fps:g} fps, loop={raw.loop}; peak joint speed {rep.max_ratio:.0%} of "
             f"the servo limit ({rep.worst_joint})")
  for note in notes:
    print(f"  note: {note}")
  problems = check_clip(raw, min_frames=WINDOW)
  out = pathlib.Path(args.out) if args.out else (pathlib.Path(args.out_dir) / f"{path.stem}.npz" if args.out_dir
                                                 else None)
  if not (args.fix_speed or args.extend or out):
    print(f"{path}: {'FAIL' if problems else 'OK'}: {summary}")
    for p in problems:
      print(f"  problem: {_without_factor(p)}")
    for h in _hints(raw) if problems else []:
      print(f"  hint: {h}")
    return not problems
  try:
    fixed = processing.prepare(raw, fix_speed=args.fix_speed, extend_mode=args.extend)
  except MotionError as e:
    print(f"{path}: FAIL: {summary}\n  problem: {e}\n  (nothing written)")
    return False
  remaining = check_clip(fixed)
  if remaining:
    print(f"{path}: FAIL after preparing ({_changes(raw, fixed)}): {summary}")
    for p in remaining:
      print(f"  problem: {_without_factor(p)}")
    print("  (nothing written)")
    return False
  if out is None:
    status = "FAIL" if problems else "OK"
    print(f"{path}: {status}: {summary}")
    for p in problems:
      print(f"  problem: {_without_factor(p)}")
    if problems:
      print(f"  fixable: {_changes(raw, fixed)}; add --out FILE.npz (or --out-dir DIR) to write it")
    return not problems
  io.save_npz(fixed, out)
  print(f"{path}: {'FIXED' if problems else 'OK'}: wrote {out} ({_changes(raw, fixed)}); source: {summary}")
  return True


def _cmd_check(args) -> int:
  from dfm_jax.motion.motion_set import motion_files  # pylint: disable=import-outside-toplevel
  args.files = [f for p in args.files for f in (motion_files(p) if pathlib.Path(p).is_dir() else [p])]
  _check_flags(args)
  results = [_check_one(pathlib.Path(f), args) for f in args.files]
  if len(results) > 1:
    print(f"{sum(results)} of {len(results)} files passed")
  return 0 if all(results) else 1


def _cmd_retarget(args) -> int:
  from dfm_jax.motion import retarget  # pylint: disable=import-outside-toplevel  (scipy only when retargeting)
  out = pathlib.Path(args.out)
  if out.exists() and out.resolve() in (pathlib.Path(args.source).resolve(), pathlib.Path(args.map).resolve()):
    raise MotionError(f"{out}: option '--out': would overwrite the input; expected another path")
  if out.is_dir() or out.suffix.lower() != ".npz":
    raise MotionError(f"{out}: option '--out': expected the robot clip's file path ending in .npz")
  problem = atomic.unwritable(out)
  if problem:
    raise MotionError(f"{out}: option '--out': {problem}")
  notes = []
  spec = robots.load_robot(args.robot)
  clip = retarget.retarget(args.source, retarget.load_mapping(args.map, spec), args.map, notes=notes, robot_spec=spec)
  for note in notes:
    print(f"note: {note}")
  io.save_npz(clip, args.out)
  print(f"wrote {args.out}: {clip.num_frames} frames at {clip.fps:g} fps, loop={clip.loop}; next: python -m "
        f"dfm_jax.motion check {args.out} (--fix-speed, --extend, --out to prepare it)")
  return 0


def _cmd_retarget_example(args) -> int:
  from dfm_jax.motion import retarget  # pylint: disable=import-outside-toplevel
  known = library_for(robots.DEFAULT_ROBOT).dance_names()
  if args.dance not in known:
    raise MotionError(f"option '--dance': found {args.dance!r}; expected one of {', '.join(known)}")
  source, mapping = retarget.write_example(args.out, args.dance)
  print(f"wrote {source} and {mapping}; retarget with: python -m dfm_jax.motion retarget {source} --map {mapping} "
        f"--out {pathlib.Path(args.out) / (args.dance + '.npz')}")
  return 0


def _cmd_gait_example(args) -> int:
  from dfm_jax.motion import gait_example  # pylint: disable=import-outside-toplevel
  out = pathlib.Path(args.out)
  paths = gait_example.write_example(out, seed=args.seed)
  fixed, models = out.parent / f"{out.name}_fixed", out.parent / f"{out.name}_models"
  print(f"wrote {len(paths)} clips to {out} ({', '.join(p.stem for p in paths)}; 60 fps, joint speeds over the "
        f"servo limits); next:\n  python -m dfm_jax.motion check {out} --fix-speed --extend mirror --out-dir {fixed}\n"
        f"  python -m dfm_jax.experiments.encode --motions {fixed} --include-library --finetune --save-models "
        f"{models} --out runs/{out.name}_encode\n  python -m dfm_jax.experiments.train_dance --motions {fixed} "
        f"--include-library --models-dir {models} --out runs/{out.name}_policy")
  return 0


def _seed(value: str) -> int:
  """argparse type of --seed: numpy's generators take non-negative integers only."""
  try:
    seed = int(value)
  except ValueError:
    seed = -1
  if seed < 0:
    raise argparse.ArgumentTypeError(f"found {value!r}; expected a non-negative integer")
  return seed


def build_parser() -> argparse.ArgumentParser:
  parser = argparse.ArgumentParser(prog="python -m dfm_jax.motion", description=__doc__)
  sub = parser.add_subparsers(dest="command", required=True)
  robot_help = "the robot whose library (and joints) the command uses (robots/<name>/robot.json)"
  p = sub.add_parser("list", help="dance names, periodicity tags and descriptions")
  p.add_argument("--robot", default=robots.DEFAULT_ROBOT, choices=sorted(LIBRARIES), help=robot_help)
  p.set_defaults(fn=_cmd_list)
  p = sub.add_parser("export", help="write every dance at every speed as .npz")
  p.add_argument("--robot", default=robots.DEFAULT_ROBOT, choices=sorted(LIBRARIES), help=robot_help)
  p.add_argument("--out", required=True, type=atomic.output_folder)
  p.add_argument("--speeds", type=float, nargs="*", help=f"default: aibo {SPEEDS}, mit_humanoid (1.0,)")
  p.add_argument("--duration", type=float, default=6.0)
  p.add_argument("--quiet", action="store_true")
  p.set_defaults(fn=_cmd_export)
  p = sub.add_parser("plot", help="joint angles of a dance (or a clip file) over time, as PNG")
  p.add_argument("name", help="dance name or a .npz/.csv file")
  p.add_argument("--robot", default=robots.DEFAULT_ROBOT, choices=sorted(LIBRARIES), help=robot_help)
  p.add_argument("--out", type=atomic.output_file, help="PNG file (default: NAME_xSPEED.png in the current folder)")
  p.add_argument("--speed", type=float, default=1.0)
  p.add_argument("--duration", type=float, default=6.0)
  p.add_argument("--fps", type=float, help="frame rate of a .csv file")
  p.set_defaults(fn=_cmd_plot)
  p = sub.add_parser("check", help="validate .npz/.csv clips against the robot, a line per file; exit code 0 if "
                     "all pass (or were fixed and written), 1 if any fails, 2 for a usage error")
  p.add_argument("files", nargs="+", metavar="FILE", help=".npz/.csv files, or folders of them")
  p.add_argument("--fps", type=float, help="frame rate of .csv files (required for .csv; refused for .npz)")
  p.add_argument("--robot", default=robots.DEFAULT_ROBOT, choices=sorted(LIBRARIES),
                 help="the robot the clips are for: its joints, limits and servo speeds (robots/<name>/robot.json)")
  p.add_argument("--loop", action=argparse.BooleanOptionalAction, default=None,
                 help="the clip loops (--loop) or not (--no-loop), overriding a .npz's loop field; CSV default: no")
  p.add_argument("--degrees", action="store_true", help=".csv angles are in degrees (refused for .npz)")
  p.add_argument("--fix-speed", action="store_true", help="slow the clip to fit the servo speed limits")
  p.add_argument("--extend", choices=sorted(processing.EXTEND_MODES),
                 help=f"make a clip shorter than one window ({WINDOW} frames) long enough: tile a loop, hold the "
                 "first and last frames, or mirror (forward then backward)")
  group = p.add_mutually_exclusive_group()
  group.add_argument("--out", help="save the prepared clip (100 Hz, qvel from qpos, fixes applied) as this .npz")
  group.add_argument("--out-dir", help="save each prepared clip as DIR/<file stem>.npz")
  p.set_defaults(fn=_cmd_check)
  p = sub.add_parser("retarget", help="map a motion of another skeleton onto the robot joints (see "
                     "dfm_jax/motion/retarget.py for the mapping file)")
  p.add_argument("source", help=".npz of named channels: [T] angles, [T, 4] quaternions, fps")
  p.add_argument("--map", required=True, help="JSON mapping: robot joint -> source channel, sign, offset, limits")
  p.add_argument("--out", required=True, help="the robot clip (.npz, at the source rate)")
  p.add_argument("--robot", default=robots.DEFAULT_ROBOT, choices=sorted(LIBRARIES), help=robot_help)
  p.set_defaults(fn=_cmd_retarget)
  p = sub.add_parser("retarget-example", help="write the worked example: a library dance as a skeleton + mapping")
  p.add_argument("--out", required=True, type=atomic.output_folder)
  p.add_argument("--dance", default="side_sway")
  p.set_defaults(fn=_cmd_retarget_example)
  p = sub.add_parser("gait-example", help="write an example set of your own: quadruped gaits and one-shots from a "
                     "kinematic model, faster than the servos (see dfm_jax/motion/gait_example.py)")
  p.add_argument("--out", required=True, type=atomic.output_folder)
  p.add_argument("--seed", type=_seed, default=0, help="jitter of strides and phases (the same seed, the same files)")
  p.set_defaults(fn=_cmd_gait_example)
  return parser


def main(argv=None) -> int:
  args = build_parser().parse_args(argv)
  try:
    return args.fn(args)
  except MotionError as e:
    print(f"error: {e}", file=sys.stderr)
    return 2
  except OSError as e:  # what the checks above cannot foresee: a full disk, a read-only file system, no permission
    where = f"{e.filename}: " if e.filename else ""
    print(f"error: {where}{e.strerror or e}; expected files and folders this user can read and write", file=sys.stderr)
    return 2


if __name__ == "__main__":
  sys.exit(main())
