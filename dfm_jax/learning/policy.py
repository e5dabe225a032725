"""A policy folder: brax PPO params (orbax) + `ppo_network_config.json`, plus the env config and metadata that say
how to build its observations. Loading needs no training code (brax's PPO checkpoint and inference function)."""

import functools
import json
import pathlib
import shutil
from typing import Any, Callable

import flax.linen
import jax
import jax.numpy as jnp
import numpy as np
from brax.training import checkpoint as brax_checkpoint
from brax.training.agents.ppo import checkpoint as ppo_checkpoint
from brax.training.agents.ppo import networks as ppo_networks

from dfm_jax import readers, robots
from dfm_jax.learning.config import DanceEnvConfig, NetworkConfig

ENV_CONFIG_FILE = "dance_env_config.json"
META_FILE = "policy_meta.json"
POLICIES_DIR = pathlib.Path(__file__).resolve().parent / "policies"


def committed_dir(robot: str = robots.DEFAULT_ROBOT) -> pathlib.Path:
  """Where a robot's committed policy folders live: policies/<name>/ for aibo (the paper's robot),
  policies/<robot>/<name>/ for the others (as the representation's committed models)."""
  return POLICIES_DIR if robot == robots.DEFAULT_ROBOT else POLICIES_DIR / robot


def trained_robot(folder: pathlib.Path) -> str:
  """The robot a saved policy folder was trained for (its env config's; aibo for folders saved before robots were
  data, or for a path that is not a policy folder or whose config is damaged, which loading then refuses with its own
  message)."""
  path = pathlib.Path(folder) / ENV_CONFIG_FILE
  try:
    saved = readers.read_json(path) if path.is_file() else {}
  except readers.FileFormatError:
    return robots.DEFAULT_ROBOT
  robot = saved.get("robot", robots.DEFAULT_ROBOT) if isinstance(saved, dict) else robots.DEFAULT_ROBOT
  return robot if isinstance(robot, str) else robots.DEFAULT_ROBOT


def network_factory(hidden: tuple[int, ...] = NetworkConfig.hidden,
                    init_noise_std: float = NetworkConfig.init_noise_std) -> Callable[..., ppo_networks.PPONetworks]:
  """DFM Motion Learning: actor and critic MLPs of 3 x 256 with ELU (tests pass smaller ones)."""
  return functools.partial(ppo_networks.make_ppo_networks, policy_hidden_layer_sizes=tuple(hidden),
                           value_hidden_layer_sizes=tuple(hidden), activation=flax.linen.elu,
                           init_noise_std=init_noise_std)


def save_policy(path: pathlib.Path, step: int, params: Any, env_config: DanceEnvConfig, observation_size: int,
                action_size: int, normalize_observations: bool, meta: dict[str, Any],
                network: NetworkConfig = NetworkConfig()) -> pathlib.Path:
  """Writes `<path>/<step:012d>/` (orbax params, network config, env config, meta); returns that folder.

  `action_size` is the robot's joint count (aibo 14, the humanoid 18): `load_policy` rebuilds the network from it."""
  config = ppo_checkpoint.network_config(observation_size=observation_size, action_size=action_size,
                                         normalize_observations=normalize_observations,
                                         network_factory=network_factory(network.hidden, network.init_noise_std))
  path = pathlib.Path(path).resolve()  # orbax writes only to absolute paths.
  params = jax.tree.map(jax.device_get, params)
  ppo_checkpoint.save(path, step, params, config)
  folder = pathlib.Path(path) / f"{step:012d}"
  _drop_null_kernel_inits(folder / "ppo_network_config.json")
  _write_json(folder / ENV_CONFIG_FILE, env_config.to_json())
  _write_json(folder / META_FILE, {**meta, "step": int(step)})
  return folder


def folder_problem(folder: pathlib.Path) -> str | None:
  """Why `folder` is not a policy folder that `save_policy` wrote (naming what it is instead, and the folder to pass:
  a run folder's policy/, say), or None."""
  folder = pathlib.Path(folder)
  expected = ("expected a policy folder written by save_policy (python -m dfm_jax.experiments.train_dance --out DIR "
              "writes DIR/policy)")
  if not folder.is_dir():
    return f"{folder}: {'no such folder' if not folder.exists() else 'a file, not a folder'}; {expected}"
  if (folder / "policy" / META_FILE).exists():
    return f"{folder}: a run folder, not its policy; pass {folder / 'policy'}"
  if (folder / "checkpoints").is_dir() and not (folder / META_FILE).exists():
    return (f"{folder}: a run folder whose training has not finished (no policy/ yet); resume it with python -m "
            f"dfm_jax.experiments.train_dance --out {folder}, or {expected}")
  if (folder / "config.json").exists() and not (folder / META_FILE).exists():
    return (f"{folder}: a PAE model folder (its config.json), not a policy (pass it as --pae or --models-dir); "
            f"{expected}")
  for name in (ENV_CONFIG_FILE, META_FILE, "ppo_network_config.json"):
    if not (folder / name).exists():
      return f"{folder}: missing '{name}'; {expected}"
  return None


def load_policy(folder: pathlib.Path, deterministic: bool = True):
  """Returns (policy, env config, meta) from a folder written by `save_policy`; the policy (a `Policy`) is
  policy(obs, key) -> (action, extras), with `.apply` and `.params` apart."""
  folder = pathlib.Path(folder).resolve()  # orbax needs absolute paths.
  problem = folder_problem(folder)
  if problem:
    raise FileNotFoundError(problem)
  docs = {}
  for name in (META_FILE, "ppo_network_config.json", ENV_CONFIG_FILE):  # Damaged JSON is named before brax reads it.
    docs[name] = readers.read_json(folder / name)
    if not isinstance(docs[name], dict):
      raise readers.fail(folder / name, "<root>", "a JSON value that is not an object", "a JSON object")
  meta = docs[META_FILE]
  try:
    env_config = DanceEnvConfig.from_json(docs[ENV_CONFIG_FILE],
                                          source=str(folder / ENV_CONFIG_FILE))
  except TypeError as e:
    raise readers.fail(folder / ENV_CONFIG_FILE, "<root>", str(e), "the fields DanceEnvConfig.to_json writes") from None
  actions, joints = docs["ppo_network_config.json"].get("action_size"), env_config.spec.num_joints
  if actions != joints:  # Else the first call fails deep in flax; humanoid folders saved before action_size was kept.
    raise readers.fail(folder / "ppo_network_config.json", "action_size", actions,
                       f"{joints}, the joints of robot {env_config.robot!r} (its params have {2 * joints} outputs)")
  try:
    apply = _apply_fn(json.dumps(docs["ppo_network_config.json"], sort_keys=True), deterministic, folder)
    policy = Policy(apply, ppo_checkpoint.load(folder))
  except (KeyError, TypeError, ValueError, OSError) as e:
    raise readers.fail(folder, "<checkpoint>", f"an unreadable brax policy ({type(e).__name__}: {e})",
                       "a policy folder written by save_policy") from None
  return policy, env_config, meta


class Policy:
  """A loaded policy, `policy(obs, key) -> (action, extras)`, with its parameters apart: `apply(params, obs, key)` is
  one function per network config, so a program that takes `params` as an argument (`learning.rollout`) is compiled
  once for every policy of that shape, and does not carry the weights as constants."""

  def __init__(self, apply: Callable[..., Any], params: Any):
    self.apply, self.params = apply, params

  def __call__(self, obs: jax.Array, key: jax.Array) -> tuple[jax.Array, Any]:
    return self.apply(self.params, obs, key)


_APPLY: dict[tuple[str, bool], Callable[..., Any]] = {}


def _apply_fn(config_json: str, deterministic: bool, folder: pathlib.Path) -> Callable[..., Any]:
  """brax's inference function for the network of `folder`'s `ppo_network_config.json` (whose text is `config_json`),
  as apply(params, obs, key): one per text, so that equal networks share it (brax parses the file on the first)."""
  if (config_json, deterministic) in _APPLY:
    return _APPLY[config_json, deterministic]
  config = ppo_checkpoint.load_config(folder)
  make_policy = ppo_networks.make_inference_fn(brax_checkpoint.get_network(config, ppo_networks.make_ppo_networks))

  def apply(params, obs, key):
    return make_policy(params, deterministic=deterministic)(obs, key)

  _APPLY[config_json, deterministic] = apply
  return apply


def load_params(folder: pathlib.Path) -> list[Any]:
  """brax's raw params [normaliser state, policy params, value params] of a policy folder."""
  return ppo_checkpoint.load(pathlib.Path(folder).resolve())  # orbax needs absolute paths.


def extend_observation(params: list[Any], extra: int) -> list[Any]:
  """Params for an observation `extra` dims wider at its end (a curriculum's command), acting exactly as before.

  The normaliser gets mean 0 and std 1 on the new dims (the commands are O(1)) and keeps learning them; the first
  layer of actor and critic gets zero rows for them, so the curriculum starts from the imitation policy itself.
  """
  normalizer, policy, value = params
  def pad(x, fill):
    x = np.asarray(x)
    return jnp.asarray(np.concatenate([x, np.full((extra,) + x.shape[1:], fill, x.dtype)]))
  count = normalizer.count
  count = float(count.hi) * 2.0 ** 32 + float(count.lo) if hasattr(count, "hi") else float(count)
  normalizer = normalizer.replace(mean=pad(normalizer.mean, 0.0), std=pad(normalizer.std, 1.0),
                                  summed_variance=pad(normalizer.summed_variance, max(count, 1.0)))
  def widen(net):
    layers = dict(net["params"])
    first = dict(layers["hidden_0"])
    first["kernel"] = pad(first["kernel"], 0.0)
    layers["hidden_0"] = first
    return {**net, "params": layers}
  return [normalizer, widen(policy), widen(value)]


def latest_checkpoint(path: pathlib.Path) -> tuple[int, pathlib.Path] | None:
  """(step, folder) of the highest-step complete checkpoint under `path`, or None."""
  path = pathlib.Path(path)
  found = [(int(p.name), p) for p in path.glob("[0-9]" * 12) if (p / META_FILE).exists()]
  return max(found) if found else None


def export(checkpoint: pathlib.Path, dest: pathlib.Path) -> None:
  """Copies a checkpoint folder to `dest` (replaced atomically via a temp folder)."""
  dest = pathlib.Path(dest)
  tmp = dest.with_name(dest.name + ".tmp")
  shutil.rmtree(tmp, ignore_errors=True)
  shutil.copytree(checkpoint, tmp)
  shutil.rmtree(dest, ignore_errors=True)
  tmp.rename(dest)


def _drop_null_kernel_inits(path: pathlib.Path) -> None:
  """brax 0.14.2 saves `*_kernel_init_fn: null` and its load_policy then fails (KeyError: None); drop them so the
  factory defaults apply."""
  data = readers.read_json(path)
  kwargs = data["network_factory_kwargs"]
  data["network_factory_kwargs"] = {k: v for k, v in kwargs.items() if not (k.endswith("_init_fn") and v is None)}
  _write_json(path, data)


def _write_json(path: pathlib.Path, data: Any) -> None:
  tmp = path.with_suffix(path.suffix + ".tmp")
  tmp.write_text(json.dumps(data, indent=2, sort_keys=True))
  tmp.rename(path)
