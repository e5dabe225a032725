"""What the stage-4 experiments load: the PAE model (jax), the policy (brax params and inference fn), its env
config and the exported bundle. Defaults are the committed ones of the robot (aibo unless told); missing ones fail
naming the path and the command that creates it. `tiny=True` gives untrained tiny pieces (pipeline checks only)."""

import dataclasses
import pathlib
from typing import Any, Callable, Optional, Sequence

from dfm_jax import readers, robots
from dfm_jax.experiments import cli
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


def _policy_folder(policy_dir: Optional[pathlib.Path], name: str, robot: str = robots.DEFAULT_ROBOT) -> pathlib.Path:
  from dfm_jax.learning import policy as policy_lib  # pylint: disable=import-outside-toplevel
  problem = policy_dir is not None and policy_lib.folder_problem(policy_dir)
  if problem:
    raise FileNotFoundError(problem)
  folder = pathlib.Path(policy_dir or policy_lib.committed_dir(robot) / name)
  if not (folder / policy_lib.META_FILE).exists():
    flag = robots.robot_flag(robot)
    raise FileNotFoundError(
        f"{folder}: no trained '{name}' policy (missing {policy_lib.META_FILE}). Create it on a GPU with "
        f"`python -m dfm_jax.experiments.train_dance{flag} --out runs/train-dance` (conditioning {name}) and copy "
        f"its policy/ folder to {folder}, or pass --tiny for an untrained pipeline check")
  return folder


def robot_mismatch(robot: str, policy_dir: Optional[pathlib.Path] = None, pae_dir: Optional[pathlib.Path] = None,
                   policies: Sequence[tuple[str, Optional[pathlib.Path]]] = ()) -> Optional[str]:
  """The error for a --policy (or each (flag, folder) of `policies`) trained for another robot than `robot`, or a
  --pae of another joint count, else None (a folder that is not a policy or PAE at all is left to loading, which
  names what is missing)."""
  for flag, folder in [("--policy", policy_dir), *policies]:
    problem = folder is not None and cli.wrong_robot_policy(flag, folder, robot)
    if problem:
      return problem
  config = pathlib.Path(pae_dir or "") / "config.json"
  if pae_dir is not None and config.is_file():
    try:
      saved = readers.read_json(config)
    except readers.FileFormatError:  # Loading the model names the damage.
      return None
    inner = saved.get("config") if isinstance(saved, dict) else None
    joints = inner.get("state_dim") if isinstance(inner, dict) else None
    expected = robots.load_robot(robot).num_joints
    if isinstance(joints, int) and joints != expected:
      from dfm_jax import representation as rep  # pylint: disable=import-outside-toplevel
      committed = rep.committed_dir(robot) / "dfm"
      return (f"--pae {pae_dir}: field 'config.state_dim': found a PAE of {joints} joints; expected {expected}, the "
              f"joints of robot {robot!r} (--robot); pass its PAE, e.g. the committed {committed}")
  return None


def load_policy_params(policy_dir: Optional[pathlib.Path], name: str = "dfm",
                       robot: str = robots.DEFAULT_ROBOT) -> tuple[Any, Callable, Any]:
  """(brax params, policy (a `policy_lib.Policy`), env config) of a policy folder (default: `robot`'s committed `name`
  policy)."""
  from dfm_jax.learning import policy as policy_lib  # pylint: disable=import-outside-toplevel
  inference, env_config, _ = policy_lib.load_policy(_policy_folder(policy_dir, name, robot))
  return inference.params, inference, env_config


def policy_and_pae(policy_dir: Optional[pathlib.Path], pae_dir: Optional[pathlib.Path],
                   robot: str = robots.DEFAULT_ROBOT) -> tuple[Any, Any, Any, str]:
  """(PAE model, policy, env config, where the PAE came from) for a DFM policy folder (default: `robot`'s committed
  one): the PAE is `pae_dir`, else the one the policy was trained with (its metadata's representation), so that a
  policy trained on a PAE of one's own gets its latents; a `pae_dir` of other channels than the policy's observation
  holds is refused (readers.FileFormatError), before any step fails on the shapes."""
  from dfm_jax import policy_io  # pylint: disable=import-outside-toplevel
  from dfm_jax import representation as rep  # pylint: disable=import-outside-toplevel
  from dfm_jax.learning import policy as policy_lib  # pylint: disable=import-outside-toplevel
  folder = _policy_folder(policy_dir, "dfm", robot)
  inference, env_config, meta = policy_lib.load_policy(folder)
  if env_config.conditioning == "deepmimic":
    raise readers.fail(folder / policy_lib.ENV_CONFIG_FILE, "conditioning", "'deepmimic'",
                       "a DFM policy (a DeepMimic one goes in --deepmimic-policy where the command has it)")
  recorded = meta.get("representation") or f"committed:{rep.committed_name('dfm', robot)}"
  if pae_dir:
    model = rep.load_model(pae_dir)
  elif recorded == "tiny-untrained":  # a `train_dance --tiny` policy: the tiny PAE it was trained with
    from dfm_jax.learning import tiny  # pylint: disable=import-outside-toplevel
    model = tiny.tiny_pae_model()
  else:
    try:
      model = rep.load_recorded(recorded)
    except FileNotFoundError as e:  # the folder the policy was trained with has moved or gone
      raise readers.fail(folder / policy_lib.META_FILE, "representation", repr(recorded),
                         f"a PAE folder that exists ({e}); pass the PAE the policy was trained with as --pae "
                         "DIR") from None
  source = (str(pae_dir) if pae_dir else recorded if recorded == "tiny-untrained" else
            str(rep.recorded_dir(recorded) or rep.committed_dir(robot) / "dfm"))
  network = readers.read_json(folder / "ppo_network_config.json")
  wants = network.get("observation_size")
  gives = policy_io.observation_size(env_config.conditioning, model.config.channels, env_config.task, env_config.spec)
  if wants != gives:
    raise readers.fail(folder / "ppo_network_config.json", "observation_size", wants,
                       f"{gives}, what the PAE at {source} ({model.config.channels} channels) gives; pass the PAE the "
                       f"policy was trained with (--pae; it recorded {recorded!r})")
  return model, inference, env_config, source


def load(tiny: bool = False, pae_dir: Optional[pathlib.Path] = None, policy_dir: Optional[pathlib.Path] = None,
         bundle_path: Optional[pathlib.Path] = None, dances=None,
         robot: str = robots.DEFAULT_ROBOT) -> Pieces:
  """The pieces of `robot`; a bundle exported for another robot is refused (readers.FileFormatError). `dances`: of the
  tiny bundle (default robot.json's figures.few_dances)."""
  if tiny:
    from dfm_jax import motion  # pylint: disable=import-outside-toplevel
    from dfm_jax.experiments import untrained  # pylint: disable=import-outside-toplevel
    from dfm_jax.learning.config import DanceEnvConfig  # pylint: disable=import-outside-toplevel
    env_config = DanceEnvConfig(robot=robot)
    b, model, params = untrained.tiny_bundle(dances or motion.figure_dances(robot, "few_dances"),
                                             env_config=env_config)
    _, inference = untrained.random_policy(b.policy.observation_size, action_size=b.policy.action_size)
    return Pieces(model, params, inference, env_config, b, True, {"tiny_untrained": True})
  model, inference, env_config, source = policy_and_pae(policy_dir, pae_dir, robot)
  path = pathlib.Path(bundle_path or bundle_lib.committed_bundle(robot))
  b = bundle_lib.load_bundle(path, robot)
  return Pieces(model, inference.params, inference, env_config, b, False,
                {"pae": source, "policy": str(_policy_folder(policy_dir, "dfm", robot)), "bundle": str(path)})


def load_without_bundle(tiny: bool = False, pae_dir: Optional[pathlib.Path] = None,
                        policy_dir: Optional[pathlib.Path] = None, dances=None,
                        robot: str = robots.DEFAULT_ROBOT):
  """As `load` for experiments that run only in MJX (no exported bundle needed; the tiny bundle is built anyway)."""
  if tiny:
    return load(True, dances=dances, robot=robot)
  model, inference, env_config, source = policy_and_pae(policy_dir, pae_dir, robot)
  return Pieces(model, inference.params, inference, env_config, None, False,
                {"pae": source, "policy": str(_policy_folder(policy_dir, "dfm", robot))})
