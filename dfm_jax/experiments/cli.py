"""What every entry point shares: the default output folder and the one-line error exit."""

import datetime
import pathlib
import sys

from dfm_jax import atomic, readers, robots

RUNS_DIR = pathlib.Path("runs")


def default_out(experiment: str, suffix: str = "") -> pathlib.Path:
  """`runs/<experiment>-<UTC timestamp><suffix>`: a fresh path per run, so no run overwrites another's results."""
  stamp = datetime.datetime.now(datetime.timezone.utc).strftime("%Y%m%dT%H%M%SZ")
  return RUNS_DIR / f"{experiment}-{stamp}{suffix}"


def add_out(parser, experiment: str, help_text: str = "output folder", suffix: str = "") -> None:
  """`--out`, defaulting to `default_out(experiment, suffix)` (`suffix` '.json' for entry points that write a file)."""
  parser.add_argument("--out", type=atomic.output_file if suffix else atomic.output_folder,
                      default=str(default_out(experiment, suffix)),  # a string, so the type checks it too
                      help=f"{help_text} (default: {RUNS_DIR}/{experiment}-<UTC timestamp>{suffix})")


def fail(message: str, code: int = 2):
  """Ends the entry point with `error: MESSAGE` on one line and exit status 2 (no traceback)."""
  print(f"error: {message}", file=sys.stderr, flush=True)
  raise SystemExit(code)


def add_motion_set(parser):
  """`--motions PATH...`, `--csv-fps`, `--extend` (dfm_jax.motion.motion_set); returns their group, for the flags that
  an entry point adds to them."""
  group = parser.add_argument_group("a motion set of your own (dfm_jax.motion.motion_set)")
  group.add_argument("--motions", nargs="+", type=pathlib.Path, metavar="PATH",
                     help="folder(s) or .npz/.csv clip files")
  group.add_argument("--csv-fps", type=float, help="frame rate of the set's .csv files")
  group.add_argument("--extend", choices=("tile", "hold", "mirror"), help="how clips under one window are extended")
  return group


def add_library_mix(group, what: str) -> None:
  """`--include-library` (train on the library beside the set; `what` says what training does with it) and
  `--motions-share`, on the group that `add_motion_set` returns."""
  group.add_argument("--include-library", action="store_true", help=f"with --motions: {what} the library as well")
  group.add_argument("--motions-share", type=float, default=None, metavar="S",
                     help="with --include-library: the share of training draws that come from your clips (default "
                          "0.5; clips are drawn uniformly, so 8 clips beside the library's 170 would get 4.5 %%)")


def check_library_mix(parser, args) -> None:
  """Refuses --motions-share without --include-library or outside (0, 1), with the parser's usage error."""
  if args.motions_share is None:
    return
  if not args.include_library:
    parser.error(f"--motions-share {args.motions_share:g}: only with --motions PATH... --include-library")
  if not 0.0 < args.motions_share < 1.0:
    parser.error(f"--motions-share {args.motions_share:g}: expected a share strictly between 0 and 1, e.g. 0.5")


def motion_repeats(num_motions: int, num_library: int, share: float) -> int:
  """How many times each of a user's clips enters training beside the library so that about `share` of the uniform
  clip draws (the PAE's windows, the env's episodes) are theirs: without it a small set is drowned (8 of 178)."""
  return max(1, int(round(share / (1.0 - share) * num_library / num_motions)))


def library_mix(args, num_user: int, num_library: int, prefix: str = "") -> list[int]:
  """What training draws from, as indices into the user's clips followed by the library's: the set alone, or with
  --include-library each of its clips `motion_repeats` times beside the library's once (said on one line)."""
  if not args.include_library:
    return list(range(num_user))
  repeats = motion_repeats(num_user, num_library, 0.5 if args.motions_share is None else args.motions_share)
  if repeats > 1:
    print(f"{prefix}training draws: each of your {num_user} clips {repeats} times beside the library's "
          f"{num_library}, so that {repeats * num_user / (repeats * num_user + num_library):.0%} of the draws are "
          "yours (--motions-share)", flush=True)
  return list(range(num_user)) * repeats + list(range(num_user, num_user + num_library))


def load_motion_set(args, prefix: str = "") -> list | None:
  """The clips of `--motions` (None without it) for the entry point's `--robot` (aibo without one), described on one
  line; a bad file ends the entry point with its MotionError (file, field and fix) before anything is written."""
  if not args.motions:
    return None
  from dfm_jax.motion import MotionError, motion_set  # pylint: disable=import-outside-toplevel  # only with --motions
  try:
    clips = motion_set.load_motion_set(args.motions, csv_fps=args.csv_fps, extend=args.extend,
                                       robot=getattr(args, "robot", None) or robots.DEFAULT_ROBOT)
  except MotionError as e:
    fail(str(e))
  print(f"{prefix}motion set: {motion_set.describe(clips)}", flush=True)
  return clips


def missing_models(models_dir, names) -> str | None:
  """The error for `--models-dir DIR` when DIR lacks one of the PAE models `names` (as `encode --save-models DIR`
  writes DIR/dfm and DIR/fld), else None."""
  missing = [str(models_dir / n) for n in names if not (models_dir / n / "config.json").is_file()]
  if not missing:
    return None
  return (f"--models-dir {models_dir}: no PAE model at {', '.join(missing)}; expected DIR/dfm and DIR/fld as "
          "`python -m dfm_jax.experiments.encode --save-models DIR` writes them")


def wrong_robot_policy(flag: str, folder, robot: str) -> str | None:
  """The error for a policy folder passed as `flag` that was trained for another robot than `robot`, else None (a
  folder that is not a policy is left to loading, which names what is missing)."""
  from dfm_jax.learning import policy as policy_lib  # pylint: disable=import-outside-toplevel  # jax: only when asked
  config = pathlib.Path(folder) / policy_lib.ENV_CONFIG_FILE
  try:
    readers.read_json(config)
  except (FileNotFoundError, readers.FileFormatError):  # Missing or damaged: loading names what is wrong.
    return None
  trained_for = policy_lib.trained_robot(folder)
  if trained_for == robot:
    return None
  return (f"{flag} {folder}: trained for robot {trained_for!r}; expected {robot!r} (--robot); pass a policy trained "
          f"with train_dance --robot {robot}, or --robot {trained_for}")
