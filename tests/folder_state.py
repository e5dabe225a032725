"""What a folder holds, for tests that check a command left it untouched."""

import pathlib


def snapshot(folder: pathlib.Path) -> dict:
  """Every file under `folder` with its modification time and bytes: equal snapshots mean nothing was rewritten."""
  return {p: (p.stat().st_mtime_ns, p.read_bytes()) for p in sorted(folder.rglob("*")) if p.is_file()}
