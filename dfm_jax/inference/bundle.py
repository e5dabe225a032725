"""One versioned file with everything the 100 Hz runtime needs, loadable with NumPy alone.

Layout (`.npz`): `header` is a JSON string (format_version, joint order, timing, action mapping, observation
layout, env config, PAE and policy shapes, dance names and sources); the other entries are float32 arrays:
`pae/...` (BN-folded encoder and decoder, see numpy_pae.py), `policy/...` (observation mean/std, MLP kernels and
biases) and `dance/<i>/qpos|qvel` (each dance's full cycle at speed 1, 100 Hz).

Create the committed one (after the PAE and the policy are committed) with
    python -m dfm_jax.experiments.export_bundle --out dfm_jax/inference/controllers/dfm_dance.npz
"""

import dataclasses
import datetime
import json
import os
import pathlib
from typing import Any, Mapping, Optional, Sequence

import numpy as np

from dfm_jax import policy_io, robot
from dfm_jax.inference.numpy_pae import NumpyPAE

FORMAT_VERSION = 1
CONTROLLERS_DIR = pathlib.Path(__file__).resolve().parent / "controllers"
COMMITTED_BUNDLE = CONTROLLERS_DIR / "dfm_dance.npz"
CREATE_COMMAND = "python -m dfm_jax.experiments.export_bundle --out " + str(COMMITTED_BUNDLE)


def _elu(x: np.ndarray) -> np.ndarray:
  return np.where(x > 0, x, np.expm1(np.minimum(x, 0.0)))


@dataclasses.dataclass(frozen=True)
class NumpyPolicy:
  """brax PPO's deterministic actor: tanh(MLP((obs - mean) / std)[:action_size]) with ELU hidden layers."""
  obs_mean: np.ndarray
  obs_std: np.ndarray
  kernels: tuple[np.ndarray, ...]
  biases: tuple[np.ndarray, ...]
  action_size: int = robot.NUM_JOINTS

  def __call__(self, obs: np.ndarray) -> np.ndarray:
    h = (np.asarray(obs, np.float32) - self.obs_mean) / self.obs_std
    last = len(self.kernels) - 1
    for i, (k, b) in enumerate(zip(self.kernels, self.biases)):
      h = h @ k + b
      if i < last:
        h = _elu(h)
    return np.tanh(h[..., :self.action_size]).astype(np.float32)

  @property
  def observation_size(self) -> int:
    return int(self.kernels[0].shape[0])

  @classmethod
  def from_brax_params(cls, params: Sequence[Any], normalize_observations: bool = True) -> "NumpyPolicy":
    """From brax PPO params (normalizer state, policy params, ...) of a `policy.network_factory` MLP."""
    normalizer, policy = params[0], params[1]
    layers = policy["params"]
    names = sorted(layers, key=lambda n: int(n.split("_")[-1]))
    kernels = tuple(np.asarray(layers[n]["kernel"], np.float32) for n in names)
    size = kernels[0].shape[0]
    mean = np.asarray(normalizer.mean, np.float32) if normalize_observations else np.zeros(size, np.float32)
    std = np.asarray(normalizer.std, np.float32) if normalize_observations else np.ones(size, np.float32)
    return cls(mean, std, kernels, tuple(np.asarray(layers[n]["bias"], np.float32) for n in names))


@dataclasses.dataclass(frozen=True)
class DanceTrack:
  """One dance's full cycle at speed 1 (100 Hz); played by dance time, wrapping when `loop`."""
  name: str
  qpos: np.ndarray  # [T, 14]
  qvel: np.ndarray  # [T, 14] d qpos / d dance time
  loop: bool


@dataclasses.dataclass(frozen=True)
class ControllerBundle:
  header: dict[str, Any]
  pae: NumpyPAE
  policy: NumpyPolicy
  dances: tuple[DanceTrack, ...]

  @property
  def dance_names(self) -> tuple[str, ...]:
    return tuple(d.name for d in self.dances)


def dance_tracks(names: Optional[Sequence[str]] = None) -> tuple[DanceTrack, ...]:
  """The library's dances as full cycles at speed 1 (seamless loops)."""
  from dfm_jax.motion import library  # pylint: disable=import-outside-toplevel
  out = []
  for name in names or library.dance_names():
    dance = library.get(name)
    clip = dance.to_clip(speed=1.0, duration_s=dance.cycle_s)
    out.append(DanceTrack(name, np.asarray(clip.qpos, np.float32), np.asarray(clip.qvel, np.float32),
                          bool(clip.loop)))
  return tuple(out)


def make_bundle(pae: NumpyPAE, policy: NumpyPolicy, env_config: Any, dances: Sequence[DanceTrack],
                meta: Optional[Mapping[str, Any]] = None) -> ControllerBundle:
  """Checks the pieces fit together (observation size, conditioning, action mode) and writes the header."""
  env_json = env_config.to_json() if hasattr(env_config, "to_json") else dict(env_config)
  if env_json["conditioning"] != "dfm":
    raise ValueError(f"make_bundle: env conditioning {env_json['conditioning']!r}; the runtime runs 'dfm' policies "
                     "(fresh encoding of the played window)")
  if env_json.get("head_action_gain", 1.0) != 1.0:
    raise ValueError(f"make_bundle: env head_action_gain {env_json['head_action_gain']}; the runtime plays "
                     "dance policies (export one trained with head_action_gain 1.0; the gaze curriculum's wider head "
                     "scale comes with a command the dance runtime does not give)")
  layout = policy_io.observation_layout("dfm", pae.channels)
  expected = policy_io.observation_size("dfm", pae.channels)
  if policy.observation_size != expected:
    raise ValueError(f"make_bundle: policy takes {policy.observation_size} observations; expected {expected} "
                     f"(Table II with c = {pae.channels})")
  if not dances:
    raise ValueError("make_bundle: found 0 dances; expected at least one")
  header = {
      "format_version": FORMAT_VERSION,
      "created": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
      "joint_names": list(robot.JOINT_NAMES),
      "joint_lower": robot.JOINT_LOWER.tolist(), "joint_upper": robot.JOINT_UPPER.tolist(),
      "home_qpos": robot.HOME_QPOS.tolist(),
      "ctrl_dt": float(env_json["ctrl_dt"]),
      "action_mode": env_json["action_mode"], "action_scale": float(env_json["action_scale"]),
      "observation_layout": [[name, width] for name, width in layout],
      "env_config": env_json,
      "pae": pae.header(),
      "policy": {"activation": "elu", "output": "tanh(mean)", "num_layers": len(policy.kernels),
                 "sizes": [int(k.shape[1]) for k in policy.kernels], "observation_size": policy.observation_size},
      "dances": [{"name": d.name, "loop": d.loop, "frames": int(d.qpos.shape[0])} for d in dances],
      "meta": dict(meta or {}),
  }
  return ControllerBundle(header, pae, policy, tuple(dances))


def save_bundle(bundle: ControllerBundle, path: str | os.PathLike) -> pathlib.Path:
  """Writes the bundle to `path` (.npz) via a temp file and a rename."""
  path = pathlib.Path(path)
  path.parent.mkdir(parents=True, exist_ok=True)
  arrays = dict(bundle.pae.arrays())
  p = bundle.policy
  arrays.update({"policy/obs_mean": p.obs_mean, "policy/obs_std": p.obs_std})
  for i, (k, b) in enumerate(zip(p.kernels, p.biases)):
    arrays[f"policy/kernel/{i}"], arrays[f"policy/bias/{i}"] = k, b
  for i, d in enumerate(bundle.dances):
    arrays[f"dance/{i}/qpos"], arrays[f"dance/{i}/qvel"] = d.qpos, d.qvel
  tmp = path.with_name(path.name + ".tmp.npz")
  np.savez(tmp, header=np.asarray(json.dumps(bundle.header, sort_keys=True)), **arrays)
  tmp.replace(path)
  return path


def load_bundle(path: str | os.PathLike = COMMITTED_BUNDLE) -> ControllerBundle:
  """Reads a bundle written by `save_bundle` (NumPy only); errors name the file and the field."""
  path = pathlib.Path(path)
  if not path.exists():
    hint = f"; create it with: {CREATE_COMMAND}" if path == COMMITTED_BUNDLE else ""
    raise FileNotFoundError(f"{path}: no controller bundle here{hint}")
  with np.load(path, allow_pickle=False) as npz:
    arrays = {k: npz[k] for k in npz.files}
  if "header" not in arrays:
    raise ValueError(f"{path}: no 'header' entry; expected a controller bundle written by save_bundle")
  header = json.loads(str(arrays["header"]))
  version = header.get("format_version")
  if version != FORMAT_VERSION:
    raise ValueError(f"{path}: format_version {version!r}; expected {FORMAT_VERSION} (re-export with "
                     "dfm_jax.experiments.export_bundle)")
  if tuple(header["joint_names"]) != robot.JOINT_NAMES:
    raise ValueError(f"{path}: joint_names {header['joint_names']}; expected robot.JOINT_NAMES {robot.JOINT_NAMES}")
  pae = NumpyPAE.from_arrays(arrays, header["pae"], source=str(path))
  n = int(header["policy"]["num_layers"])
  try:
    policy = NumpyPolicy(arrays["policy/obs_mean"], arrays["policy/obs_std"],
                         tuple(arrays[f"policy/kernel/{i}"] for i in range(n)),
                         tuple(arrays[f"policy/bias/{i}"] for i in range(n)))
    dances = tuple(DanceTrack(d["name"], arrays[f"dance/{i}/qpos"], arrays[f"dance/{i}/qvel"], bool(d["loop"]))
                   for i, d in enumerate(header["dances"]))
  except KeyError as e:
    raise ValueError(f"{path}: missing array {e.args[0]!r}; expected a complete controller bundle") from None
  return ControllerBundle(header, pae, policy, dances)
