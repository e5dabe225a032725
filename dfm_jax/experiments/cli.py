"""What every entry point shares: the default output folder and the one-line error exit."""

import datetime
import pathlib
import sys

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
