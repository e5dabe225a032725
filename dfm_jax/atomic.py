"""Files written atomically (a temp file beside the target, then a rename), so that a killed run never leaves a
half-written summary, table or figure that a later resume or a comparison script would read."""

import argparse
import csv
import io
import json
import os
import pathlib
from typing import Any, Sequence


def write(path: str | pathlib.Path, data: str | bytes) -> pathlib.Path:
  path = pathlib.Path(path)
  path.parent.mkdir(parents=True, exist_ok=True)
  tmp = path.with_name(f".{path.name}.tmp")
  tmp.write_bytes(data.encode() if isinstance(data, str) else data)
  tmp.replace(path)
  return path


def write_json(path: str | pathlib.Path, obj: Any) -> pathlib.Path:
  return write(path, json.dumps(obj, indent=2, sort_keys=True) + "\n")


def write_csv(path: str | pathlib.Path, rows: Sequence[dict]) -> pathlib.Path:
  """One row per dict; the columns are the first row's keys."""
  buf = io.StringIO()
  writer = csv.DictWriter(buf, fieldnames=list(rows[0]))
  writer.writeheader()
  writer.writerows(rows)
  return write(path, buf.getvalue())


def unwritable(path: str | pathlib.Path) -> str | None:
  """Why nothing can be written at `path` (a file stands in the way, or the nearest existing folder above it cannot be
  written in), or None."""
  above = pathlib.Path(path).absolute().parent
  try:
    while not above.exists():
      above = above.parent
  except OSError as e:  # a folder on the way that this user may not search
    return f"{e.filename or above} cannot be searched ({e.strerror}); name a path in a folder you can write in"
  if not above.is_dir():
    return f"{above} is a file, so nothing can be written under it; name a path in a folder"
  if not os.access(above, os.W_OK | os.X_OK):
    return f"the folder {above} cannot be written in; name a path in a folder you can write in"
  return None


def output_folder(value: str) -> pathlib.Path:
  """argparse type of an output folder (`--out DIR`): refused at parsing, before any work, when a file stands there
  or nothing can be written there, so that a long run cannot fail at its first write."""
  path = pathlib.Path(value)
  if path.exists() and not path.is_dir():
    raise argparse.ArgumentTypeError(f"{value}: a file is there, not a folder; name a new or existing folder")
  problem = unwritable(path / "x")
  if problem:
    raise argparse.ArgumentTypeError(f"{value}: {problem}")
  return path


def output_file(value: str) -> pathlib.Path:
  """argparse type of an output file (`--out FILE`), refused at parsing as `output_folder` is, or when a folder
  stands there."""
  path = pathlib.Path(value)
  if path.is_dir():
    raise argparse.ArgumentTypeError(f"{value}: a folder is there, not a file; name the file to write")
  problem = unwritable(path)
  if problem:
    raise argparse.ArgumentTypeError(f"{value}: {problem}")
  return path
