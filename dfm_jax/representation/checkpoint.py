"""Saving and loading trained PAE models without any training state (no optimiser, no step).

A model directory holds `config.json` ({'format', 'config'}, and from `encode --save-models` 'baseline_mae_rad', the
quality gate's yardstick) and either an orbax checkpoint `variables/` or a flat
`model.npz` (the committed models use npz: a few MB, plain numpy, shipped as package data).
"""

import json
import pathlib
import shutil

import flax.traverse_util
import jax
import jax.numpy as jnp
import numpy as np
import orbax.checkpoint as ocp

from dfm_jax import readers, robots
from dfm_jax.representation import pae
from dfm_jax.representation.types import PAEConfig, PAEModel

MODELS_DIR = pathlib.Path(__file__).resolve().parent / "models"
COMMITTED = ("dfm", "fld")
_CONFIG = "config.json"
_NPZ = "model.npz"
_ORBAX = "variables"
_BASELINE = "baseline_mae_rad"  # config.json's field for the quality gate's yardstick (saved_baseline)
_FORMATS = ("orbax", "npz")


def _as_tree(model: PAEModel) -> dict:
  to32 = lambda x: np.asarray(x, np.float32)
  return {"variables": jax.tree.map(to32, model.variables), "state_mean": to32(model.state_mean),
          "state_std": to32(model.state_std)}


def save_model(model: PAEModel, path: str | pathlib.Path, format: str = "orbax",
               baseline_mae_rad: float | None = None) -> pathlib.Path:
  """Writes the model to directory `path` (replaced if present), via a temporary directory and a rename.
  `baseline_mae_rad`, its reconstruction MAE on its own training clips, is kept for the quality gate
  (`saved_baseline`)."""
  if format not in _FORMATS:
    raise ValueError(f"save_model: format must be one of {_FORMATS}, got {format!r}")
  path = pathlib.Path(path).absolute()
  tmp = path.with_name(path.name + ".tmp")
  shutil.rmtree(tmp, ignore_errors=True)
  tmp.mkdir(parents=True)
  tree = _as_tree(model)
  if format == "orbax":
    checkpointer = ocp.StandardCheckpointer()
    checkpointer.save(tmp / _ORBAX, tree)
    checkpointer.wait_until_finished()
  else:
    flat = flax.traverse_util.flatten_dict(tree, sep="/")
    np.savez(tmp / _NPZ, **flat)
  meta = {"format": format, "config": model.config.to_json()}
  if baseline_mae_rad is not None:
    meta[_BASELINE] = float(baseline_mae_rad)
  (tmp / _CONFIG).write_text(json.dumps(meta, indent=2))
  if path.exists():
    shutil.rmtree(path)
  tmp.rename(path)
  return path


def saved_baseline(path: str | pathlib.Path) -> float | None:
  """The reconstruction MAE on its own training clips that `encode --save-models` kept with the model at `path`, or
  None for a model saved without one (the committed models: their training clips are the robot's library)."""
  config_path = pathlib.Path(path).absolute() / _CONFIG
  return _baseline(config_path, readers.read_json(config_path))


def _baseline(config_path: pathlib.Path, meta) -> float | None:
  """config.json's baseline, checked (load_model checks it too, so that a damaged one is refused where the model is
  loaded, with the rest of the folder)."""
  if not isinstance(meta, dict) or _BASELINE not in meta:
    return None
  raw = readers.field(config_path, meta, _BASELINE, (int, float))
  try:
    value = float(raw)
  except OverflowError:  # an integer literal past float's range
    value = float("inf")
  if not (np.isfinite(value) and value > 0):
    raise readers.fail(config_path, _BASELINE, repr(raw), "a positive reconstruction MAE in rad (save the model "
                       "again with python -m dfm_jax.experiments.encode --save-models DIR)")
  return value


def load_model(path: str | pathlib.Path) -> PAEModel:
  """Loads a model written by `save_model` (either format); needs no training code or optimiser state.

  The whole model is checked here (metadata types, every array's shape against the config's network, finiteness),
  so a damaged folder is refused naming its file and field, never at the first encode.
  """
  path = pathlib.Path(path).absolute()
  config_path = path / _CONFIG
  if not config_path.exists():
    raise FileNotFoundError(f"{config_path}: no PAE model here (expected {_CONFIG} written by save_model; train "
                            "and save one with python -m dfm_jax.experiments.encode --out DIR --save-models DIR)")
  meta = readers.read_json(config_path)
  fmt = readers.field(config_path, meta, "format", str)
  _baseline(config_path, meta)
  if fmt not in _FORMATS:
    raise readers.fail(config_path, "format", repr(fmt), f"one of {_FORMATS}")
  try:
    config = PAEConfig.from_json(readers.field(config_path, meta, "config", dict), f"{config_path}: field 'config'")
  except ValueError as e:
    raise readers.FileFormatError(str(e)) from None
  if fmt == "orbax":
    source = path / _ORBAX
    try:
      tree = ocp.StandardCheckpointer().restore(source)
    except Exception as e:  # pylint: disable=broad-except  # orbax raises many types for a damaged checkpoint.
      raise readers.fail(source, "<checkpoint>", f"an unreadable orbax checkpoint ({type(e).__name__}: {e})",
                         "a checkpoint written by save_model (re-save the model)") from None
    flat = flax.traverse_util.flatten_dict(tree, sep="/") if isinstance(tree, dict) else {}
  else:
    source = path / _NPZ
    flat = readers.load_npz(source)
  return PAEModel(config=config, **_checked_tree(source, flat, config))


def _checked_tree(source: pathlib.Path, flat: dict, config: PAEConfig) -> dict:
  """{'variables', 'state_mean', 'state_std'} from flat arrays, each matching the network `config` builds."""
  variables = jax.eval_shape(lambda: pae.init_variables(config, jax.random.key(0)))
  expected = flax.traverse_util.flatten_dict({"variables": variables}, sep="/")
  expected.update({"state_mean": (config.state_dim,), "state_std": (config.state_dim,)})
  expected = {k: tuple(getattr(v, "shape", v)) for k, v in expected.items()}
  found = {k: np.asarray(v) if isinstance(v, (np.ndarray, jax.Array)) else v for k, v in flat.items()}
  extra = sorted(set(found) - set(expected))
  if extra:
    raise readers.fail(source, extra[0], "an entry the config's network does not have",
                       f"only the entries of a PAE with {config.to_json()}")
  arrays = {k: readers.array(source, found, k, shape) for k, shape in expected.items()}
  if not np.all(arrays["state_std"] > 0):
    raise readers.fail(source, "state_std", str(arrays["state_std"]), "positive standard deviations")
  tree = flax.traverse_util.unflatten_dict({k: jnp.asarray(v) for k, v in arrays.items()}, sep="/")
  return {"variables": tree["variables"], "state_mean": tree["state_mean"], "state_std": tree["state_std"]}


def committed_dir(robot: str = robots.DEFAULT_ROBOT) -> pathlib.Path:
  """Where a robot's committed 'dfm' and 'fld' models live: representation/models/ for aibo (the paper's robot),
  representation/models/<robot>/ for the others."""
  return MODELS_DIR if robot == robots.DEFAULT_ROBOT else MODELS_DIR / robot


def committed_name(name: str, robot: str = robots.DEFAULT_ROBOT) -> str:
  """The name `load_committed` takes for a robot's 'dfm' or 'fld' model, as run records keep it: 'dfm' for aibo,
  'mit_humanoid/dfm' for the humanoid."""
  return name if robot == robots.DEFAULT_ROBOT else f"{robot}/{name}"


def load_committed(name: str, robot: str = robots.DEFAULT_ROBOT) -> PAEModel:
  """The trained 'dfm' (N=0) or 'fld' (N=100) model committed for `robot`; `name` may also read '<robot>/<name>'
  (a policy's representation 'committed:mit_humanoid/dfm')."""
  if "/" in name:
    robot, name = name.split("/", 1)
  if name not in COMMITTED:
    raise ValueError(f"load_committed: name must be one of {COMMITTED}, got {name!r}")
  folder = committed_dir(robot)
  path = folder / name
  if not (path / _CONFIG).exists():
    flag = robots.robot_flag(robot)
    raise FileNotFoundError(
        f"No committed {name!r} PAE model at {path}. Create both with (GPU, a few minutes): "
        f"python -m dfm_jax.experiments.encode{flag} --out runs/encode --save-models {folder}")
  return load_model(path)


def load_recorded(representation: str) -> PAEModel | None:
  """The PAE a run or policy names in its metadata: 'committed:<name>' (`load_committed`), 'path:<folder>' or a bare
  folder (`train_dance --models-dir`); None for no name (DeepMimic)."""
  kind, sep, where = representation.partition(":")
  if sep and kind == "committed":
    return load_committed(where)
  if sep and kind == "path":
    return load_model(pathlib.Path(where))
  return load_model(pathlib.Path(representation)) if representation else None


def recorded_dir(representation: str) -> pathlib.Path | None:
  """The folder of a recorded 'path:<folder>' or bare-folder PAE (`load_recorded`), None for a committed one, none
  or the tiny test model's name."""
  kind, sep, where = representation.partition(":")
  if not representation or (sep and kind == "committed") or representation == "tiny-untrained":
    return None
  folder = pathlib.Path(where if sep and kind == "path" else representation)
  return folder if folder.is_dir() else None


def model_size_bytes(model: PAEModel) -> int:
  """Bytes of float32 parameters, batch statistics and normalisation statistics."""
  return int(sum(np.asarray(x).size * 4 for x in jax.tree.leaves(_as_tree(model))))
