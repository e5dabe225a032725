"""Files written atomically (a temp file beside the target, then a rename), so that a killed run never leaves a
half-written summary, table or figure that a later resume or a comparison script would read."""

import csv
import io
import json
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
