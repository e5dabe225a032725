"""What the stage-4 experiments load: the PAE model (jax), the policy (brax params and inference fn), its env
config and the exported bundle. Defaults are the committed ones; missing ones fail naming the path and the command
that creates it. `tiny=True` gives untrained tiny pieces (pipeline checks only)."""

import dataclasses
import pathlib
from typing import Any, Callable, Optional

from dfm_jax.inference import bundle as bundle_lib


@dataclasses.dataclass(frozen=True)
class Pieces:
  model: Any  # rep.PAEModel
  params: Any  # brax PPO params (normalizer, policy, value)
  policy: Callable  # brax deterministic inference fn (obs, key) -> (action, extras)
  env_config: Any  # DanceEnvConfig
  bundle: bundle_lib.ControllerBundle
  tiny: bool
  sources: dict


def _policy_folder(policy_dir: Optional[pathlib.Path], name: str) -> pathlib.Path:
  from dfm_jax.learning import policy as policy_lib  # pylint: disable=import-outside-toplevel
  folder = pathlib.Path(policy_dir or policy_lib.POLICIES_DIR / name)
  if not (folder / policy_lib.META_FILE).exists():
    raise FileNotFoundError(
        f"{folder}: no trained '{name}' policy (missing {policy_lib.META_FILE}). Create it on a GPU with "
        f"`python -m dfm_jax.experiments.train_dance --out runs/train-dance` (conditioning {name}) and copy "
        f"its policy/ folder to {folder}, or pass --tiny for an untrained pipeline check")
  return folder


def load_policy_params(policy_dir: Optional[pathlib.Path], name: str = "dfm") -> tuple[Any, Callable, Any]:
  """(brax params, inference fn, env config) of a policy folder (default: the committed `name` policy)."""
  from brax.training.agents.ppo import checkpoint as ppo_checkpoint  # pylint: disable=import-outside-toplevel
  from dfm_jax.learning import policy as policy_lib  # pylint: disable=import-outside-toplevel
  folder = _policy_folder(policy_dir, name)
  inference, env_config, _ = policy_lib.load_policy(folder)
  return ppo_checkpoint.load(pathlib.Path(folder).resolve()), inference, env_config


def load(tiny: bool = False, pae_dir: Optional[pathlib.Path] = None, policy_dir: Optional[pathlib.Path] = None,
         bundle_path: Optional[pathlib.Path] = None, dances=("head_bob", "side_sway", "bounce")) -> Pieces:
  if tiny:
    from dfm_jax.experiments import untrained  # pylint: disable=import-outside-toplevel
    from dfm_jax.learning.config import DanceEnvConfig  # pylint: disable=import-outside-toplevel
    env_config = DanceEnvConfig()
    b, model, params = untrained.tiny_bundle(dances, env_config=env_config)
    _, inference = untrained.random_policy(b.policy.observation_size)
    return Pieces(model, params, inference, env_config, b, True, {"tiny_untrained": True})
  from dfm_jax import representation as rep  # pylint: disable=import-outside-toplevel
  model = rep.load_model(pae_dir) if pae_dir else rep.load_committed("dfm")
  params, inference, env_config = load_policy_params(policy_dir, "dfm")
  path = pathlib.Path(bundle_path or bundle_lib.COMMITTED_BUNDLE)
  b = bundle_lib.load_bundle(path)
  return Pieces(model, params, inference, env_config, b, False,
                {"pae": str(pae_dir or rep.MODELS_DIR / "dfm"), "policy": str(policy_dir or "committed dfm"),
                 "bundle": str(path)})


def load_without_bundle(tiny: bool = False, pae_dir: Optional[pathlib.Path] = None,
                        policy_dir: Optional[pathlib.Path] = None, dances=("head_bob", "side_sway", "bounce")):
  """As `load` for experiments that run only in MJX (no exported bundle needed; the tiny bundle is built anyway)."""
  if tiny:
    return load(True, dances=dances)
  from dfm_jax import representation as rep  # pylint: disable=import-outside-toplevel
  model = rep.load_model(pae_dir) if pae_dir else rep.load_committed("dfm")
  params, inference, env_config = load_policy_params(policy_dir, "dfm")
  return Pieces(model, params, inference, env_config, None, False,
                {"pae": str(pae_dir or rep.MODELS_DIR / "dfm"), "policy": str(policy_dir or "committed dfm")})
