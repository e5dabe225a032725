"""Command line for the motion library: `python -m dfm_jax.motion {list,export,plot,check} ...`."""

import argparse
import pathlib
import sys

import tqdm

from dfm_jax.motion import io, library, processing
from dfm_jax.motion.clip import SPEEDS, WINDOW, MotionError, check_clip, speed_report


def _cmd_list(args) -> int:
  print(f"{'name':22s} {'tag':10s} {'cycle s':>7s}  description")
  for name in library.dance_names():
    d = library.get(name)
    print(f"{name:22s} {d.tag:10s} {d.cycle_s:7.2f}  {d.description}")
  return 0


def _cmd_export(args) -> int:
  out = pathlib.Path(args.out)
  speeds = tuple(args.speeds) if args.speeds else SPEEDS
  clips = library.all_clips(speeds=speeds, duration_s=args.duration)
  for clip in tqdm.tqdm(clips, desc="export", unit="clip", disable=args.quiet):
    io.save_npz(clip, out / f"{clip.name}_x{clip.speed:g}.npz")
  print(f"wrote {len(clips)} clips to {out}")
  return 0


def _cmd_plot(args) -> int:
  from dfm_jax.motion.plot import plot_clip  # matplotlib only when plotting.
  if args.name in library.dance_names():
    clip = library.build_clip(args.name, speed=args.speed, duration_s=args.duration)
  else:
    clip = io.load(args.name, fps=args.fps, target_fps=None, min_frames=2)
    if args.speed != 1.0:
      clip = processing.change_speed(clip, args.speed)
  out = args.out or f"{pathlib.Path(args.name).stem}_x{args.speed:g}.png"  # Next to where it was asked for.
  print(f"wrote {plot_clip(clip, out)}")
  return 0


def _cmd_check(args) -> int:
  path = pathlib.Path(args.file)
  try:
    clip = io.load(path, fps=args.fps, loop=args.loop, target_fps=None, min_frames=2)
  except MotionError as e:
    print(f"INVALID: {e}")
    return 1
  problems = check_clip(clip, min_frames=WINDOW)
  if args.fix_speed or args.out:
    fixed = processing.prepare(clip, fix_speed=args.fix_speed)
    remaining = check_clip(fixed)
    if args.out:
      io.save_npz(fixed, args.out)
      print(f"wrote the prepared clip ({fixed.num_frames} frames at {fixed.fps:g} fps, speed factor "
            f"{fixed.speed:.3f}) to {args.out}")
    problems = remaining
  print(f"{path}: {clip.num_frames} frames at {clip.fps:g} fps, loop={clip.loop}; {speed_report(clip).describe()}")
  if problems:
    for p in problems:
      print(f"PROBLEM: {p}")
    if not args.fix_speed and not speed_report(clip).ok:
      print("hint: --fix-speed slows the clip to fit (add --out FILE.npz to save it)")
    return 1
  print("OK")
  return 0


def build_parser() -> argparse.ArgumentParser:
  parser = argparse.ArgumentParser(prog="python -m dfm_jax.motion", description=__doc__)
  sub = parser.add_subparsers(dest="command", required=True)
  sub.add_parser("list", help="dance names, periodicity tags and descriptions").set_defaults(fn=_cmd_list)
  p = sub.add_parser("export", help="write every dance at every speed as .npz")
  p.add_argument("--out", required=True)
  p.add_argument("--speeds", type=float, nargs="*", help=f"default {SPEEDS}")
  p.add_argument("--duration", type=float, default=6.0)
  p.add_argument("--quiet", action="store_true")
  p.set_defaults(fn=_cmd_export)
  p = sub.add_parser("plot", help="joint angles of a dance (or a clip file) over time, as PNG")
  p.add_argument("name", help="dance name or a .npz/.csv file")
  p.add_argument("--out", help="PNG file (default: NAME_xSPEED.png in the current folder)")
  p.add_argument("--speed", type=float, default=1.0)
  p.add_argument("--duration", type=float, default=6.0)
  p.add_argument("--fps", type=float, help="frame rate of a .csv file")
  p.set_defaults(fn=_cmd_plot)
  p = sub.add_parser("check", help="validate a .npz/.csv clip against the robot; exit code 0 (ok) or 1")
  p.add_argument("file")
  p.add_argument("--fps", type=float, help="frame rate of a .csv file (required for .csv)")
  p.add_argument("--loop", action="store_true", help="a .csv clip loops (allows tiling a short clip)")
  p.add_argument("--fix-speed", action="store_true", help="slow the clip to fit the servo speed limits")
  p.add_argument("--out", help="save the resampled (and with --fix-speed, slowed) clip as .npz")
  p.set_defaults(fn=_cmd_check)
  return parser


def main(argv=None) -> int:
  args = build_parser().parse_args(argv)
  try:
    return args.fn(args)
  except MotionError as e:
    print(f"error: {e}", file=sys.stderr)
    return 1


if __name__ == "__main__":
  sys.exit(main())
