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

from dfm_jax import policy_io, readers, robot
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
  """Reads a bundle written by `save_bundle` (NumPy only); errors name the file and the field.

  The bundle is checked whole here (header types, every array's shape, finiteness, the policy's layer chain and
  observation size), so a damaged one is refused at load, not by a fault at the first control step.
  """
  path = pathlib.Path(path)
  if not path.exists():
    hint = f"; create it with: {CREATE_COMMAND}" if path == COMMITTED_BUNDLE else ""
    raise FileNotFoundError(f"{path}: no controller bundle here{hint}")
  arrays = readers.load_npz(path)
  if "header" not in arrays:
    raise readers.fail(path, "header", "no such entry", "a controller bundle written by save_bundle")
  if arrays["header"].dtype.kind != "U" or arrays["header"].ndim != 0:
    raise readers.fail(path, "header", f"an array of dtype {arrays['header'].dtype}", "a JSON string")
  try:
    header = json.loads(str(arrays["header"]))
  except (json.JSONDecodeError, RecursionError) as e:
    raise readers.fail(path, "header", f"text that is not JSON ({e})", "the JSON header save_bundle writes") from None
  version = readers.field(path, header, "format_version", int)
  if version != FORMAT_VERSION:
    raise readers.fail(path, "format_version", repr(version),
                       f"{FORMAT_VERSION} (re-export with dfm_jax.experiments.export_bundle)")
  if readers.field(path, header, "joint_names", list) != list(robot.JOINT_NAMES):
    raise readers.fail(path, "joint_names", str(header["joint_names"]), f"robot.JOINT_NAMES {robot.JOINT_NAMES}")
  pae = _load_pae(path, header, arrays)
  policy = _load_policy(path, header, arrays, pae.channels)
  dances = []
  for i, d in enumerate(readers.field(path, header, "dances", list)):
    where = f"dances[{i}]."
    name, loop = readers.field(path, d, "name", str, where), readers.field(path, d, "loop", bool, where)
    qpos = readers.array(path, arrays, f"dance/{i}/qpos", (None, robot.NUM_JOINTS))
    qvel = readers.array(path, arrays, f"dance/{i}/qvel", qpos.shape)
    if qpos.shape[0] < 2:
      raise readers.fail(path, f"dance/{i}/qpos", f"{qpos.shape[0]} frames", "at least 2 frames")
    dances.append(DanceTrack(name, qpos, qvel, loop))
  if not dances:
    raise readers.fail(path, "dances", "an empty list", "at least one dance")
  for key, size in (("joint_lower", robot.NUM_JOINTS), ("joint_upper", robot.NUM_JOINTS),
                    ("home_qpos", robot.NUM_JOINTS)):
    values = readers.field(path, header, key, list)
    readers.array(path, {key: np.asarray(values) if all(_is_number(v) for v in values) else None}, key, (size,))
  for key in ("ctrl_dt", "action_scale"):
    value = readers.field(path, header, key, (int, float))
    if not (np.isfinite(value) and value > 0):
      raise readers.fail(path, key, repr(value), "a finite number > 0")
  if readers.field(path, header, "action_mode", str) not in ("residual", "home"):
    raise readers.fail(path, "action_mode", repr(header["action_mode"]), "'residual' or 'home'")
  return ControllerBundle(header, pae, policy, tuple(dances))


def _is_number(value: Any) -> bool:
  return isinstance(value, (int, float)) and not isinstance(value, bool)


def _load_pae(path: pathlib.Path, header: dict, arrays: dict) -> NumpyPAE:
  """The NumPy PAE, every array's shape checked against the window, channels and layer chain of its header."""
  spec = readers.field(path, header, "pae", dict)
  window = readers.field(path, spec, "window", int, "pae.")
  c = readers.field(path, spec, "channels", int, "pae.")
  dt = readers.field(path, spec, "dt", (int, float), "pae.")
  if not (4 <= window <= 10_000 and 1 <= c <= 1024 and np.isfinite(dt) and dt > 0):
    raise readers.fail(path, "pae", f"window {window}, channels {c}, dt {dt}",
                       "window in [4, 10000], channels in [1, 1024], dt > 0")
  counts = {n: readers.field(path, spec, f"num_{n}", int, "pae.") for n in
            ("enc_kernels", "enc_biases", "dec_kernels", "dec_biases")}
  get = lambda name, shape: readers.array(path, arrays, f"pae/{name}", shape)
  d = robot.NUM_JOINTS
  mean, std = get("state_mean", (d,)), get("state_std", (d,))
  if not np.all(std > 0):
    raise readers.fail(path, "pae/state_std", str(std), "positive standard deviations")

  def chain(name: str, first_in: int, last_out: int | None) -> tuple[tuple, tuple]:
    n = counts[f"{name}_kernels"]
    if n < 1 or counts[f"{name}_biases"] != n:
      raise readers.fail(path, f"pae.num_{name}_kernels", f"{n} kernels, {counts[f'{name}_biases']} biases",
                         "as many biases as kernels, at least one")
    kernels, biases, width = [], [], first_in
    for i in range(n):
      out = last_out if (i == n - 1 and last_out is not None) else None
      k = get(f"{name}_kernels/{i}", (window, width, out))
      kernels.append(k)
      biases.append(get(f"{name}_biases/{i}", (k.shape[2],)))
      width = k.shape[2]
    return tuple(kernels), tuple(biases)

  enc_k, enc_b = chain("enc", d, c)
  dec_k, dec_b = chain("dec", c, d)
  try:
    return NumpyPAE(window=window, channels=c, dt=float(dt), state_mean=mean, state_std=std,
                    enc_kernels=enc_k, enc_biases=enc_b, phase_kernel=get("phase_kernel", (c, window, 2)),
                    phase_bias=get("phase_bias", (c, 2)), phase_scale=get("phase_scale", (c, 2)),
                    dec_kernels=dec_k, dec_biases=dec_b)
  except (ValueError, MemoryError) as e:
    raise readers.fail(path, "pae", f"arrays that do not form a PAE ({e})", "a PAE exported by save_bundle") from None


def _load_policy(path: pathlib.Path, header: dict, arrays: dict, channels: int) -> NumpyPolicy:
  """The policy MLP, its layer chain and observation size (Table II with c channels) checked."""
  n = readers.field(path, readers.field(path, header, "policy", dict), "num_layers", int, "policy.")
  if not 1 <= n <= 64:
    raise readers.fail(path, "policy.num_layers", str(n), "1 to 64 layers")
  size = policy_io.observation_size("dfm", channels)
  mean = readers.array(path, arrays, "policy/obs_mean", (size,))
  std = readers.array(path, arrays, "policy/obs_std", (size,))
  if not np.all(std > 0):
    raise readers.fail(path, "policy/obs_std", "values <= 0", "positive standard deviations")
  kernels, biases, width = [], [], size
  for i in range(n):
    k = readers.array(path, arrays, f"policy/kernel/{i}", (width, None))
    kernels.append(k)
    biases.append(readers.array(path, arrays, f"policy/bias/{i}", (k.shape[1],)))
    width = k.shape[1]
  if width < robot.NUM_JOINTS:
    raise readers.fail(path, f"policy/kernel/{n - 1}", f"{width} outputs", f">= {robot.NUM_JOINTS} (the actions)")
  return NumpyPolicy(mean, std, tuple(kernels), tuple(biases))

