"""What every entry point shares: the default output folder and the one-line error exit."""

import datetime
import pathlib
import sys

from dfm_jax import readers, robots

RUNS_DIR = pathlib.Path("runs")


def default_out(experiment: str, suffix: str = "") -> pathlib.Path:
  """`runs/<experiment>-<UTC timestamp><suffix>`: a fresh path per run, so no run overwrites another's results."""
  stamp = datetime.datetime.now(datetime.timezone.utc).strftime("%Y%m%dT%H%M%SZ")
  return RUNS_DIR / f"{experiment}-{stamp}{suffix}"


def add_out(parser, experiment: str, help_text: str = "output folder", suffix: str = "") -> None:
  """`--out`, defaulting to `default_out(experiment, suffix)` (`suffix` '.json' for entry points that write a file)."""
  parser.add_argument("--out", type=pathlib.Path, default=default_out(experiment, suffix),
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
