"""Command-line overrides of any field of a frozen dataclass config: `--set ppo.num_envs=8192 env.action_scale=0.3`.

Values are parsed by the field's declared type (int, float, bool, str, tuple of int/float), so a typo in a name or a
value fails before any work starts, with the field's path and the accepted names in the message.
"""

import dataclasses
import typing
from typing import Any, Sequence

_TRUE = ("1", "true", "yes", "on")
_FALSE = ("0", "false", "no", "off")


def _parse(path: str, text: str, kind: Any) -> Any:
  origin = typing.get_origin(kind)
  if origin is tuple:
    args = typing.get_args(kind)
    parts = [p for p in text.strip("()[] ").split(",") if p.strip()]
    if not args or (len(args) == 2 and args[1] is Ellipsis):  # tuple[int, ...]: any length.
      items = [args[0] if args else str] * len(parts)
    elif len(parts) != len(args):  # tuple[float, float]: exactly that many.
      raise ValueError(f"--set {path}={text}: expected {len(args)} comma-separated values, found {len(parts)}")
    else:
      items = list(args)
    try:
      return tuple(_parse(path, p.strip(), item) for p, item in zip(parts, items))
    except ValueError:
      names = "/".join(sorted({getattr(i, '__name__', str(i)) for i in items})) or "any"
      raise ValueError(f"--set {path}={text}: expected comma-separated values of type {names}") from None
  try:
    if kind is bool:
      if text.lower() in _TRUE:
        return True
      if text.lower() in _FALSE:
        return False
      raise ValueError(text)
    if kind is int:
      try:
        return int(text)  # Exact for any size (float() would round 2**60 + 1).
      except ValueError:
        number = float(text)  # "1e6"
        if not number.is_integer():
          raise
        return int(number)
    if kind is float:
      return float(text)
    if kind is str:
      return text
  except ValueError:
    raise ValueError(f"--set {path}={text}: expected a value of type {getattr(kind, '__name__', kind)}") from None
  raise ValueError(f"--set {path}: field type {kind} cannot be set from the command line")


def _collect(config: Any, path: str, text: str, changes: dict, prefix: str) -> None:
  """Parses `text` for the dotted field `path` of `config` into the nested dict `changes` (no config is built)."""
  name, _, rest = path.partition(".")
  full = f"{prefix}{name}"
  fields = {f.name: f for f in dataclasses.fields(config)}
  if name not in fields:
    raise ValueError(f"--set {full}: {type(config).__name__} has no field '{name}'; expected one of "
                     f"{sorted(fields)}")
  current = getattr(config, name)
  if dataclasses.is_dataclass(current):
    if not rest:
      raise ValueError(f"--set {full}: is a section; expected one of its fields, e.g. {full}."
                       f"{dataclasses.fields(current)[0].name}=...")
    _collect(current, rest, text, changes.setdefault(name, {}), f"{full}.")
  elif rest:
    raise ValueError(f"--set {full}.{rest}: '{full}' is not a section")
  else:
    changes[name] = _parse(full, text, typing.get_type_hints(type(config))[name])


def _build(config: Any, changes: dict) -> Any:
  """One `dataclasses.replace` per (nested) config with all its changes, so `__post_init__` checks the final
  combination: `ppo.num_envs=8192 ppo.batch_size=2048` must not fail on the intermediate (8192, 1024)."""
  values = {name: _build(getattr(config, name), sub) if isinstance(sub, dict) else sub
            for name, sub in changes.items()}
  return dataclasses.replace(config, **values)


def apply(config: Any, path: str, text: str, _prefix: str = "") -> Any:
  """Returns `config` with the (dotted) field `path` set from the string `text`."""
  changes: dict = {}
  _collect(config, path, text, changes, _prefix)
  return _build(config, changes)


def apply_all(sections: dict[str, Any], assignments: Sequence[str]) -> dict[str, Any]:
  """Applies `section.field=value` assignments to named config sections (e.g. {"env": ..., "ppo": ...}).

  A later assignment to the same field wins; each section is validated once, with all of its assignments."""
  changes: dict[str, dict] = {}
  for item in assignments:
    path, eq, text = item.partition("=")
    if not eq:
      raise ValueError(f"--set {item}: expected SECTION.FIELD=VALUE, e.g. ppo.num_envs=8192")
    section, _, rest = path.strip().partition(".")
    if section not in sections:
      raise ValueError(f"--set {item}: unknown section '{section}'; expected one of {sorted(sections)}")
    if not rest:
      raise ValueError(f"--set {item}: expected SECTION.FIELD=VALUE, e.g. {section}.<field>=...")
    _collect(sections[section], rest, text.strip(), changes.setdefault(section, {}), f"{section}.")
  return {name: _build(config, changes[name]) if name in changes else config for name, config in sections.items()}
