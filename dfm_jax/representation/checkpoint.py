"""Saving and loading trained PAE models without any training state (no optimiser, no step).

A model directory holds `config.json` ({'format', 'config'}) and either an orbax checkpoint `variables/` or a flat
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

from dfm_jax.representation.types import PAEConfig, PAEModel

MODELS_DIR = pathlib.Path(__file__).resolve().parent / "models"
COMMITTED = ("dfm", "fld")
_CONFIG = "config.json"
_NPZ = "model.npz"
_ORBAX = "variables"
_FORMATS = ("orbax", "npz")


def _as_tree(model: PAEModel) -> dict:
  to32 = lambda x: np.asarray(x, np.float32)
  return {"variables": jax.tree.map(to32, model.variables), "state_mean": to32(model.state_mean),
          "state_std": to32(model.state_std)}


def save_model(model: PAEModel, path: str | pathlib.Path, format: str = "orbax") -> pathlib.Path:
  """Writes the model to directory `path` (replaced if present), via a temporary directory and a rename."""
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
  (tmp / _CONFIG).write_text(json.dumps({"format": format, "config": model.config.to_json()}, indent=2))
  if path.exists():
    shutil.rmtree(path)
  tmp.rename(path)
  return path


def load_model(path: str | pathlib.Path) -> PAEModel:
  """Loads a model written by `save_model` (either format); needs no training code or optimiser state."""
  path = pathlib.Path(path).absolute()
  config_path = path / _CONFIG
  if not config_path.exists():
    raise FileNotFoundError(f"{config_path}: no PAE model here (expected {_CONFIG} written by save_model; train "
                            "and save one with python -m dfm_jax.experiments.encode --out DIR --save-models DIR)")
  meta = json.loads(config_path.read_text())
  if meta.get("format") not in _FORMATS or "config" not in meta:
    raise ValueError(f"{config_path}: expected keys 'format' in {_FORMATS} and 'config', got {sorted(meta)}")
  config = PAEConfig.from_json(meta["config"], str(config_path))
  if meta["format"] == "orbax":
    tree = ocp.StandardCheckpointer().restore(path / _ORBAX)
  else:
    with np.load(path / _NPZ) as npz:
      tree = flax.traverse_util.unflatten_dict({k: npz[k] for k in npz.files}, sep="/")
  for field in ("state_mean", "state_std"):
    if np.shape(tree[field]) != (config.state_dim,):
      raise ValueError(f"{path}: {field} has shape {np.shape(tree[field])}, expected ({config.state_dim},)")
  return PAEModel(config=config, variables=jax.tree.map(jnp.asarray, tree["variables"]),
                  state_mean=jnp.asarray(tree["state_mean"]), state_std=jnp.asarray(tree["state_std"]))


def load_committed(name: str) -> PAEModel:
  """The trained 'dfm' (N=0) or 'fld' (N=100) model committed under representation/models/."""
  if name not in COMMITTED:
    raise ValueError(f"load_committed: name must be one of {COMMITTED}, got {name!r}")
  path = MODELS_DIR / name
  if not (path / _CONFIG).exists():
    raise FileNotFoundError(
        f"No committed {name!r} PAE model at {path}. Create both with (GPU, a few minutes): "
        f"python -m dfm_jax.experiments.encode --out runs/encode --save-models {MODELS_DIR}")
  return load_model(path)


def model_size_bytes(model: PAEModel) -> int:
  """Bytes of float32 parameters, batch statistics and normalisation statistics."""
  return int(sum(np.asarray(x).size * 4 for x in jax.tree.leaves(_as_tree(model))))
