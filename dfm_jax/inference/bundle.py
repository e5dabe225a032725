"""One versioned file with everything the 100 Hz runtime needs, loadable with NumPy alone.

Layout (`.npz`): `header` is a JSON string (format_version, robot, joint order, timing, action mapping, observation
layout, env config, PAE and policy shapes, dance names and sources); the other entries are float32 arrays:
`pae/...` (BN-folded encoder and decoder, see numpy_pae.py), `policy/...` (observation mean/std, MLP kernels and
biases) and `dance/<i>/qpos|qvel` (each dance's full cycle at speed 1, 100 Hz). A bundle without `robot` (written before
bundles named theirs) is aibo's.

Create the committed one (after the PAE and the policy are committed) with
    python -m dfm_jax.experiments.export_bundle --out dfm_jax/inference/controllers/dfm_dance.npz
and another robot's (controllers/<robot>/dfm_dance.npz) with `export_bundle --robot <robot>`.
"""

import dataclasses
import datetime
import json
import os
import pathlib
from typing import Any, Mapping, Optional, Sequence

import numpy as np

from dfm_jax import policy_io, readers, robot, robots
from dfm_jax.inference.numpy_pae import NumpyPAE

FORMAT_VERSION = 1
CONTROLLERS_DIR = pathlib.Path(__file__).resolve().parent / "controllers"
COMMITTED_BUNDLE = CONTROLLERS_DIR / "dfm_dance.npz"
CREATE_COMMAND = "python -m dfm_jax.experiments.export_bundle --out " + str(COMMITTED_BUNDLE)


def committed_bundle(robot_name: str = robots.DEFAULT_ROBOT) -> pathlib.Path:
  """Where a robot's committed bundle lives: controllers/dfm_dance.npz for aibo (the paper's robot),
  controllers/<robot>/dfm_dance.npz for the others (as the committed policies and PAE models)."""
  if robot_name == robots.DEFAULT_ROBOT:
    return COMMITTED_BUNDLE
  return CONTROLLERS_DIR / robot_name / COMMITTED_BUNDLE.name


def create_command(robot_name: str = robots.DEFAULT_ROBOT) -> str:
  """The command that writes `committed_bundle(robot_name)`."""
  if robot_name == robots.DEFAULT_ROBOT:
    return CREATE_COMMAND
  return f"python -m dfm_jax.experiments.export_bundle --robot {robot_name} --out {committed_bundle(robot_name)}"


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
    """From brax PPO params (normalizer state, policy params, ...) of a `policy.network_factory` MLP; its last layer
    gives a mean and a scale per joint, so the action size is half its width."""
    normalizer, policy = params[0], params[1]
    layers = policy["params"]
    names = sorted(layers, key=lambda n: int(n.split("_")[-1]))
    kernels = tuple(np.asarray(layers[n]["kernel"], np.float32) for n in names)
    size = kernels[0].shape[0]
    mean = np.asarray(normalizer.mean, np.float32) if normalize_observations else np.zeros(size, np.float32)
    std = np.asarray(normalizer.std, np.float32) if normalize_observations else np.ones(size, np.float32)
    return cls(mean, std, kernels, tuple(np.asarray(layers[n]["bias"], np.float32) for n in names),
               int(kernels[-1].shape[1]) // 2)


@dataclasses.dataclass(frozen=True)
class DanceTrack:
  """One dance's full cycle at speed 1 (100 Hz); played by dance time, wrapping when `loop`."""
  name: str
  qpos: np.ndarray  # [T, J] (aibo: 14)
  qvel: np.ndarray  # [T, J] d qpos / d dance time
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

  @property
  def robot(self) -> str:
    """The robot the bundle was exported for (aibo for bundles written before bundles named theirs)."""
    return self.header.get("robot", robots.DEFAULT_ROBOT)

  @property
  def spec(self) -> robots.RobotSpec:
    return robots.load_robot(self.robot)


def dance_tracks(names: Optional[Sequence[str]] = None,
                 robot_name: str = robots.DEFAULT_ROBOT) -> tuple[DanceTrack, ...]:
  """The robot's library dances as full cycles at speed 1 (seamless loops)."""
  from dfm_jax import motion  # pylint: disable=import-outside-toplevel
  library = motion.library_for(robot_name)
  out = []
  for name in names or library.dance_names():
    if robot_name == robots.DEFAULT_ROBOT:  # aibo's dances are authored with a cycle of their own.
      dance = library.get(name)
      clip = dance.to_clip(speed=1.0, duration_s=dance.cycle_s)
    else:  # The generated gaits loop over whole strides.
      clip = library.build_clip(name, 1.0, None)
    out.append(DanceTrack(name, np.asarray(clip.qpos, np.float32), np.asarray(clip.qvel, np.float32),
                          bool(clip.loop)))
  return tuple(out)


def make_bundle(pae: NumpyPAE, policy: NumpyPolicy, env_config: Any, dances: Sequence[DanceTrack],
                meta: Optional[Mapping[str, Any]] = None) -> ControllerBundle:
  """Checks the pieces fit together (robot, observation size, conditioning, action mode) and writes the header; the
  robot is the env config's."""
  env_json = env_config.to_json() if hasattr(env_config, "to_json") else dict(env_config)
  spec = robots.load_robot(env_json.get("robot", robots.DEFAULT_ROBOT))
  if pae.state_mean.shape[0] != spec.num_joints:
    raise ValueError(f"make_bundle: the PAE encodes {pae.state_mean.shape[0]} joints; robot '{spec.name}' has "
                     f"{spec.num_joints} (export that robot's PAE)")
  if policy.action_size != spec.num_joints:
    raise ValueError(f"make_bundle: the policy acts on {policy.action_size} joints; robot '{spec.name}' has "
                     f"{spec.num_joints} (export a policy trained for it)")
  bad = [d.name for d in dances if d.qpos.shape[-1] != spec.num_joints]
  if bad:
    raise ValueError(f"make_bundle: dances {bad} are not of robot '{spec.name}' ({spec.num_joints} joints); pass "
                     f"dance_tracks(robot_name='{spec.name}')")
  if env_json["conditioning"] != "dfm":
    raise ValueError(f"make_bundle: env conditioning {env_json['conditioning']!r}; the runtime runs 'dfm' policies "
                     "(fresh encoding of the played window)")
  if env_json.get("head_action_gain", 1.0) != 1.0:
    raise ValueError(f"make_bundle: env head_action_gain {env_json['head_action_gain']}; the runtime plays "
                     "dance policies (export one trained with head_action_gain 1.0; the gaze curriculum's wider head "
                     "scale comes with a command the dance runtime does not give)")
  layout = policy_io.observation_layout("dfm", pae.channels, spec=spec)
  expected = policy_io.observation_size("dfm", pae.channels, spec=spec)
  if policy.observation_size != expected:
    raise ValueError(f"make_bundle: policy takes {policy.observation_size} observations; expected {expected} "
                     f"(Table II with c = {pae.channels} for robot '{spec.name}')")
  if not dances:
    raise ValueError("make_bundle: found 0 dances; expected at least one")
  header = {
      "format_version": FORMAT_VERSION,
      "created": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
      "robot": spec.name,
      "joint_names": list(spec.joint_names),
      "joint_lower": spec.joint_lower.tolist(), "joint_upper": spec.joint_upper.tolist(),
      "home_qpos": spec.home_qpos.tolist(),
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


def load_bundle(path: str | os.PathLike = COMMITTED_BUNDLE, robot_name: Optional[str] = None) -> ControllerBundle:
  """Reads a bundle written by `save_bundle` (NumPy only); errors name the file and the field.

  The bundle is checked whole here (header types, every array's shape, finiteness, the policy's layer chain and
  observation size) against the robot it names, so a damaged one is refused at load, not by a fault at the first
  control step. With `robot_name`, a bundle exported for another robot is refused too.
  """
  path = pathlib.Path(path)
  if not path.exists():
    committed = {committed_bundle(r): r for r in robots.known_robots()}
    hint = f"; create it with: {create_command(committed[path])}" if path in committed else ""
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
  spec = _bundle_robot(path, header, robot_name)
  if readers.field(path, header, "joint_names", list) != list(spec.joint_names):
    raise readers.fail(path, "joint_names", str(header["joint_names"]),
                       f"the joint_names of robot '{spec.name}' {spec.joint_names}")
  pae = _load_pae(path, header, arrays, spec)
  policy = _load_policy(path, header, arrays, pae.channels, spec)
  dances = []
  for i, d in enumerate(readers.field(path, header, "dances", list)):
    where = f"dances[{i}]."
    name, loop = readers.field(path, d, "name", str, where), readers.field(path, d, "loop", bool, where)
    qpos = readers.array(path, arrays, f"dance/{i}/qpos", (None, spec.num_joints))
    qvel = readers.array(path, arrays, f"dance/{i}/qvel", qpos.shape)
    if qpos.shape[0] < 2:
      raise readers.fail(path, f"dance/{i}/qpos", f"{qpos.shape[0]} frames", "at least 2 frames")
    dances.append(DanceTrack(name, qpos, qvel, loop))
  if not dances:
    raise readers.fail(path, "dances", "an empty list", "at least one dance")
  for key in ("joint_lower", "joint_upper", "home_qpos"):
    size, values = spec.num_joints, readers.field(path, header, key, list)
    readers.array(path, {key: np.asarray(values) if all(_is_number(v) for v in values) else None}, key, (size,))
  for key in ("ctrl_dt", "action_scale"):
    value = readers.field(path, header, key, (int, float))
    if not (np.isfinite(value) and value > 0):
      raise readers.fail(path, key, repr(value), "a finite number > 0")
  if readers.field(path, header, "action_mode", str) not in ("residual", "home"):
    raise readers.fail(path, "action_mode", repr(header["action_mode"]), "'residual' or 'home'")
  return ControllerBundle(header, pae, policy, tuple(dances))


def _bundle_robot(path: pathlib.Path, header: dict, expected: Optional[str]) -> robots.RobotSpec:
  """The spec of the robot the header names (aibo where it names none), refused if it is not `expected`."""
  name = readers.field(path, header, "robot", str) if "robot" in header else robots.DEFAULT_ROBOT
  if name not in robots.known_robots():
    raise readers.fail(path, "robot", repr(name), f"one of the robots {robots.known_robots()} (robots/<name>/)")
  if expected is not None and name != expected:
    raise readers.fail(path, "robot", repr(name),
                       f"'{expected}', the robot asked for; export a bundle for it with: python -m "
                       f"dfm_jax.experiments.export_bundle --robot {expected} --out FILE (or run for --robot {name})")
  return robots.load_robot(name)


def _is_number(value: Any) -> bool:
  return isinstance(value, (int, float)) and not isinstance(value, bool)


def _load_pae(path: pathlib.Path, header: dict, arrays: dict, robot_spec: robots.RobotSpec) -> NumpyPAE:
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
  d = robot_spec.num_joints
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


def _load_policy(path: pathlib.Path, header: dict, arrays: dict, channels: int,
                 spec: robots.RobotSpec) -> NumpyPolicy:
  """The policy MLP, its layer chain and observation size (Table II of the robot with c channels) checked."""
  n = readers.field(path, readers.field(path, header, "policy", dict), "num_layers", int, "policy.")
  if not 1 <= n <= 64:
    raise readers.fail(path, "policy.num_layers", str(n), "1 to 64 layers")
  size = policy_io.observation_size("dfm", channels, spec=spec)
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
  if width < spec.num_joints:
    raise readers.fail(path, f"policy/kernel/{n - 1}", f"{width} outputs", f">= {spec.num_joints} (the actions)")
  return NumpyPolicy(mean, std, tuple(kernels), tuple(biases), spec.num_joints)

