"""Reading model, checkpoint and bundle files so that any corruption becomes one error naming the file and field.

A truncated or bit-flipped file must never surface as `zipfile.BadZipFile`, `JSONDecodeError` or an
`AttributeError` from deep inside NumPy: `FileFormatError` says which file, which entry and what was expected.
Sizes declared inside a file (a zip member's uncompressed size, an .npy header's shape) are checked against a
limit before anything is allocated, so a small file cannot ask for gigabytes.
"""

import json
import pathlib
import zipfile
import zlib
from typing import Any

import numpy as np

# A controller bundle or PAE model is a few MB; 1 GiB is far above any legitimate one and far below a machine's RAM.
MAX_NPZ_BYTES = 1 << 30
# JSON configs and metadata are a few kB.
MAX_JSON_BYTES = 64 << 20


class FileFormatError(ValueError):
  """A file that exists but cannot be read as what it claims to be; the message names the file and the field."""


def fail(path: Any, field: str, found: str, expected: str) -> FileFormatError:
  return FileFormatError(f"{path}: field '{field}': found {found}; expected {expected}")


def read_json(path: str | pathlib.Path, max_bytes: int = MAX_JSON_BYTES) -> Any:
  """The parsed JSON document at `path` (FileNotFoundError if absent, FileFormatError if not JSON)."""
  path = pathlib.Path(path)
  size = path.stat().st_size
  if size > max_bytes:
    raise fail(path, "<file>", f"{size} bytes", f"a JSON file of at most {max_bytes} bytes")
  try:
    return json.loads(path.read_bytes().decode("utf-8"))
  except UnicodeDecodeError as e:
    raise fail(path, "<file>", f"bytes that are not UTF-8 at offset {e.start}", "a UTF-8 JSON file") from None
  except json.JSONDecodeError as e:
    raise fail(path, "<file>", f"invalid JSON ({e.msg} at line {e.lineno} column {e.colno})",
               "a complete JSON document (rewrite the file with the tool that created it)") from None
  except RecursionError:
    raise fail(path, "<file>", "JSON nested too deeply", "a config or metadata document") from None


def load_npz(path: str | pathlib.Path, max_bytes: int = MAX_NPZ_BYTES) -> dict[str, np.ndarray]:
  """Every member of an .npz as a NumPy array (no pickles), with the total uncompressed size bounded by `max_bytes`.

  Each member's .npy header is read and its declared size checked against the zip directory and the limit before
  its data are read; CRC errors, truncation and malformed headers become FileFormatError naming the member.
  """
  path = pathlib.Path(path)
  if not path.exists():
    raise FileNotFoundError(f"{path}: no such file")
  try:
    archive = zipfile.ZipFile(path)
  except (zipfile.BadZipFile, OSError, ValueError, EOFError) as e:
    raise fail(path, "<file>", f"not a readable .npz archive ({e})", "a zip archive written by numpy.savez") from None
  arrays: dict[str, np.ndarray] = {}
  with archive:
    infos = archive.infolist()
    total = sum(info.file_size for info in infos)
    if total > max_bytes:
      raise fail(path, "<file>", f"{total} uncompressed bytes declared", f"at most {max_bytes} bytes")
    for info in infos:
      name = info.filename[:-4] if info.filename.endswith(".npy") else info.filename
      arrays[name] = _read_member(path, archive, info, name)
  return arrays


def _read_member(path: pathlib.Path, archive: zipfile.ZipFile, info: zipfile.ZipInfo, name: str) -> np.ndarray:
  try:
    with archive.open(info) as f:
      version = np.lib.format.read_magic(f)
      if version == (1, 0):
        shape, fortran, dtype = np.lib.format.read_array_header_1_0(f)
      elif version in ((2, 0), (3, 0)):
        shape, fortran, dtype = np.lib.format.read_array_header_2_0(f)
      else:
        raise ValueError(f"unsupported .npy version {version}")
      if dtype.hasobject:
        raise ValueError(f"object dtype {dtype} (pickled data are never loaded)")
      nbytes = int(np.prod(shape, dtype=object)) * dtype.itemsize
      if nbytes > info.file_size:
        raise ValueError(f"header declares {nbytes} bytes of data but the member holds {info.file_size}")
      data = f.read(nbytes)
      if len(data) != nbytes:
        raise ValueError(f"{len(data)} bytes of data; the header declares {nbytes}")
      f.read()  # The CRC is checked when the member has been read to its end.
  except (zipfile.BadZipFile, OSError, ValueError, EOFError, zlib.error, TypeError, SyntaxError) as e:
    raise fail(path, name, f"a corrupt array ({type(e).__name__}: {e})",
               "an .npy member written by numpy.savez (the file is damaged: re-create it)") from None
  order = "F" if fortran else "C"
  return np.frombuffer(data, dtype=dtype).reshape(shape, order=order).copy()


def array(path: Any, arrays: dict[str, np.ndarray], name: str, shape: tuple | None = None, ndim: int | None = None,
          finite: bool = True) -> np.ndarray:
  """`arrays[name]` as float32, checked: present, numeric, of `shape` (None entries: any) or `ndim`, finite."""
  if name not in arrays:
    raise fail(path, name, "no such entry", "a complete file written by the matching save function")
  a = arrays[name]
  if not isinstance(a, np.ndarray) or a.dtype.kind not in "fiu":
    raise fail(path, name, f"{type(a).__name__} of dtype {getattr(a, 'dtype', None)}", "a numeric array")
  if ndim is not None and a.ndim != ndim:
    raise fail(path, name, f"shape {a.shape}", f"{ndim} dimensions")
  if shape is not None and (a.ndim != len(shape) or any(s is not None and s != n for s, n in zip(shape, a.shape))):
    expected = "(" + ", ".join("any" if s is None else str(s) for s in shape) + ("," if len(shape) == 1 else "") + ")"
    raise fail(path, name, f"shape {a.shape}", f"shape {expected}")
  a = a.astype(np.float32)
  if finite and not np.all(np.isfinite(a)):
    raise fail(path, name, f"{int(np.sum(~np.isfinite(a)))} non-finite values", "finite numbers")
  return a


def field(path: Any, mapping: Any, key: str, kind: type | tuple[type, ...], where: str = "") -> Any:
  """`mapping[key]` checked to be of `kind` (bool is never accepted as a number)."""
  label = f"{where}{key}"
  if not isinstance(mapping, dict):
    raise fail(path, where.rstrip(".") or "<root>", type(mapping).__name__, "a JSON object")
  if key not in mapping:
    raise fail(path, label, "no such key", f"a value of type {_names(kind)}")
  value = mapping[key]
  kinds = kind if isinstance(kind, tuple) else (kind,)
  if (isinstance(value, bool) and bool not in kinds) or not isinstance(value, kinds):
    raise fail(path, label, f"{value!r} ({type(value).__name__})", f"a value of type {_names(kind)}")
  return value


def _names(kind) -> str:
  return "/".join(k.__name__ for k in (kind if isinstance(kind, tuple) else (kind,)))
