"""What every entry point shares: the default run folder and the one-line error exit."""

import datetime
import pathlib
import sys

RUNS_DIR = pathlib.Path("runs")


def default_out(experiment: str) -> pathlib.Path:
  """`runs/<experiment>-<UTC timestamp>`: a fresh folder per run, so no run overwrites another's results."""
  stamp = datetime.datetime.now(datetime.timezone.utc).strftime("%Y%m%dT%H%M%SZ")
  return RUNS_DIR / f"{experiment}-{stamp}"


def add_out(parser, experiment: str, help_text: str = "output folder") -> None:
  """`--out`, defaulting to `default_out(experiment)` (resolved once, after parsing, by `out_of`)."""
  parser.add_argument("--out", type=pathlib.Path, default=None,
                      help=f"{help_text} (default: {RUNS_DIR}/{experiment}-<UTC timestamp>)")
  parser.set_defaults(_experiment=experiment)


def out_of(args) -> pathlib.Path:
  """The `--out` folder of parsed `args`, or a fresh default one; stored back into args.out."""
  if args.out is None:
    args.out = default_out(args._experiment)  # pylint: disable=protected-access
  return args.out


def fail(message: str, code: int = 2):
  """Ends the entry point with `error: MESSAGE` on one line and exit status 2 (no traceback)."""
  print(f"error: {message}", file=sys.stderr, flush=True)
  raise SystemExit(code)
