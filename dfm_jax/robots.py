"""The robot as a value: a frozen `RobotSpec` read from `robots/<name>/robot.json` by `load_robot(name)`.

One folder per robot (MuJoCo Playground's layout): the MJCF, the scene and `robot.json`, the joint contract every
stage needs (names and order, limits, servo speeds, home pose, PD gains, feet, mirror map, timing). The JSON is the
single source; each robot's README gives every number's source, and each robot's tests check the MJCF against it.

`robot.json` layout (angles of `range` in `range_unit`, "deg" or "rad"; every other angle in rad):

  {"name": str, "mjcf": file, "scene": file, "range_unit": "deg" | "rad",
   "sim_dt": s, "ctrl_dt": s, "motion_fps": Hz,
   "trunk_body": str, "imu_site": str, "feet": [geom, ...], "fall_geoms": [geom, ...], "head_joints": [joint, ...],
   "joints": [{"name": str, "range": [lo, hi], "speed_limit": rad/s, "home": rad, "kp": N*m/rad, "kv": N*m*s/rad,
               "mirror": joint, "mirror_sign": 1 | -1}, ...],
   "reward_scales": {term: scale, ...},   (optional: where the robot's differ from DFM Table III's, which are aibo's)
   "imu_filter": {"time_constant_s": s, "accel_tolerance": fraction of g, "start": "first_reading" | "upright"},
                                          (optional, each key too: the runtime's gravity filter, inference/imu.py)
   "figures": {"dance": dance, "speed_dance": dance, "reconstruction_joints": [joint, ...],
               "tracking_joints": [joint, ...], "paper_table_iv": str, "joint_groups": {group: [joint, ...], ...},
               "gaze_joints": [joint, ...], "transition": {"group": str, "joints": [joint, ...], "labels": [str, ...]},
               "sim2sim_dances": [dance, ...], "sim2sim_joints": [joint, ...], "demo_dances": [dance, ...],
               "demo_transition": [dance A, dance B], "few_dances": [dance, ...]}}
                                          (optional, each key too: what the experiments' figures show, FigureSpec)
"""

import dataclasses
import functools
import json
import math
import os
import pathlib
from typing import Any

import numpy as np

ROBOTS_DIR = pathlib.Path(os.environ.get("DFM_ROBOTS_DIR", pathlib.Path(__file__).resolve().parents[1] / "robots"))
ROBOT_FILE = "robot.json"

_TOP_FIELDS = ("name", "mjcf", "scene", "range_unit", "sim_dt", "ctrl_dt", "motion_fps", "trunk_body", "imu_site",
               "feet", "fall_geoms", "head_joints", "joints")
_OPTIONAL_FIELDS = ("reward_scales", "imu_filter", "figures")
IMU_FILTER_FIELDS = ("time_constant_s", "accel_tolerance", "start")  # = imu.GravityFilterConfig's fields.
IMU_FILTER_STARTS = ("first_reading", "upright")
_JOINT_FIELDS = ("name", "range", "speed_limit", "home", "kp", "kv", "mirror", "mirror_sign")
# The dance fields of `figures`, each with how many of the library's first dances stand in when robot.json omits it.
FIGURE_DANCES = {"dance": 1, "speed_dance": 1, "sim2sim_dances": 4, "demo_dances": 3, "demo_transition": 2,
                 "few_dances": 3}
# The joint-list fields of `figures`, each with how many of the first joints stand in when robot.json omits it.
_FIGURE_JOINTS = {"reconstruction_joints": 3, "tracking_joints": 3, "gaze_joints": 4, "sim2sim_joints": 2}
_FIGURE_FIELDS = (*FIGURE_DANCES, *_FIGURE_JOINTS, "paper_table_iv", "joint_groups", "transition")
_RANGE_UNITS = {"deg": math.pi / 180.0, "rad": 1.0}


class RobotSpecError(ValueError):
  """A bad robot.json: the message names the file, the field, what was found and how to fix it."""


def _read_only(values, dtype) -> np.ndarray:
  arr = np.array(values, dtype=dtype)
  arr.setflags(write=False)
  return arr


@dataclasses.dataclass(frozen=True)
class MeasuredJoints:
  """The joints whose velocity and jerk the transition experiment measures and its Fig. 7 shows."""
  group: str  # Their pooled metrics' name: velocity_peak_<group>, summary.json's peak_<group>_velocity.
  joints: tuple[str, ...]  # Names from the robot's joint_names; each also gets metrics of its own.
  labels: tuple[str, ...]  # Fig. 7's legend, one per joint.


@dataclasses.dataclass(frozen=True)
class FigureSpec:
  """What the experiments' figures and default runs show of one robot (robot.json's optional `figures`), so that a
  new robot needs no code for them. A field that robot.json leaves out takes the default in brackets. An empty dance
  field stands for the first dances of the robot's motion library, which `dfm_jax.motion.figure_dances` resolves and
  checks at use time (the library is code, and the motion package imports this module).

  Attributes:
    reconstruction_joints: Fig. 4's joints of the representation and of the demo's policy [the first 3 joints].
    tracking_joints: the joints of evaluate's tracking figure [the first 3 joints].
    gaze_joints: the joints under the head pitch in task_eval's gaze figure, Fig. 10 [the first 4 joints].
    sim2sim_joints: the joints of sim2sim's figure [the first 2 joints].
    joint_groups: (group, joint names) pairs of task_eval's per-group imitation MAE [one group 'all', every joint].
    transition: the transition experiment's measured joints (MeasuredJoints), also the demo's Fig. 7 [the head
      joints as group 'head'; without head joints the first 2 joints as group 'measured'; labels: the joint names].
    dance: the clip of Fig. 4 (encode and demo: reconstruction; evaluate: tracking) and of task_eval's Figs. 8-10
      [the library's first dance].
    speed_dance: the clip of Fig. 6, frequency vs playback speed (encode, demo) [the library's first dance].
    sim2sim_dances: the dances sim2sim runs without --dances [the library's first 4].
    demo_dances: the clips the demo shows without --dances [the library's first 3].
    demo_transition: the demo's transition, dances A and B [the library's first 2].
    few_dances: the dances of the tiny untrained bundles and of latency's random full-size one [the library's first
      3].
    paper_table_iv: the paper's Table IV line that evaluate's mae.md quotes for comparison [none].
  """

  reconstruction_joints: tuple[str, ...]
  tracking_joints: tuple[str, ...]
  gaze_joints: tuple[str, ...]
  sim2sim_joints: tuple[str, ...]
  joint_groups: tuple[tuple[str, tuple[str, ...]], ...]
  transition: MeasuredJoints
  dance: str = ""
  speed_dance: str = ""
  sim2sim_dances: tuple[str, ...] = ()
  demo_dances: tuple[str, ...] = ()
  demo_transition: tuple[str, ...] = ()
  few_dances: tuple[str, ...] = ()
  paper_table_iv: str = ""


@dataclasses.dataclass(frozen=True, eq=False)
class RobotSpec:
  """Everything the pipeline needs to know about one robot; arrays are [J] in `joint_names` order, read-only.

  Attributes:
    name: folder name under `robots/`.
    joint_names: actuated joints; qpos[7:], qvel[6:], ctrl and every motion clip follow this order.
    joint_lower, joint_upper: joint range in rad (= the MJCF's range and ctrlrange).
    joint_speed_limit: servo speed limits in rad/s (MuJoCo does not enforce them; motion and RL code clip).
    home_qpos: standing pose in rad (= the scene's `home` keyframe).
    kp, kv: position-servo gains (N*m/rad, N*m*s/rad) of the MJCF actuators.
    mirror_permutation, mirror_sign: left/right mirror of a pose, `q_mirror = mirror_sign * q[mirror_permutation]`.
    feet: foot geoms (each has a `<geom>_floor` pair and a `<geom>_contact` sensor in the scene).
    fall_geoms: geoms whose floor contact is a fall (each has a `fall_<geom>` pair and sensor in the scene).
    head_joints: joints of the head, for the gaze terms (empty when the robot has none).
    trunk_body, imu_site: the floating base body and the site carrying the IMU sensors.
    sim_dt, ctrl_dt: physics and control periods in s (ctrl_dt is a whole number of sim_dt).
    motion_fps: frame rate of the reference motions.
    mjcf, scene: paths of the robot MJCF and of the scene the envs load.
    reward_scales: (term, scale) pairs that replace DFM Table III's for this robot (`RewardScales.for_robot`): the
      paper's torque cost, tuned for a 1.6 kg quadruped, would outweigh the imitation reward of a 24 kg biped.
    imu_filter: (field, value) pairs that replace the gravity filter's defaults (`GravityFilterConfig.for_robot`):
      a biped's foot impacts shake its accelerometer far more than a dancing quadruped's steps.
    figures: what the experiments' figures show of this robot (FigureSpec), data so that a new robot needs no code.
  """

  name: str
  joint_names: tuple[str, ...]
  joint_lower: np.ndarray
  joint_upper: np.ndarray
  joint_speed_limit: np.ndarray
  home_qpos: np.ndarray
  kp: np.ndarray
  kv: np.ndarray
  mirror_permutation: np.ndarray
  mirror_sign: np.ndarray
  feet: tuple[str, ...]
  fall_geoms: tuple[str, ...]
  head_joints: tuple[str, ...]
  trunk_body: str
  imu_site: str
  sim_dt: float
  ctrl_dt: float
  motion_fps: float
  mjcf: pathlib.Path
  scene: pathlib.Path
  figures: FigureSpec
  reward_scales: tuple[tuple[str, float], ...] = ()
  imu_filter: tuple[tuple[str, float | str], ...] = ()

  @property
  def num_joints(self) -> int:
    return len(self.joint_names)

  @property
  def n_substeps(self) -> int:
    return int(round(self.ctrl_dt / self.sim_dt))

  def joint_index(self, name: str) -> int:
    return self.joint_names.index(name)

  def mirror(self, qpos: np.ndarray) -> np.ndarray:
    """[..., J] the left/right mirror image of poses (or velocities)."""
    return self.mirror_sign * np.asarray(qpos)[..., self.mirror_permutation]


def _fail(path: pathlib.Path, field: str, found: Any, fix: str) -> RobotSpecError:
  return RobotSpecError(f"{path}: field '{field}': found {found!r}; {fix}")


def _number(path, field, value, positive=False) -> float:
  if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
    raise _fail(path, field, value, "expected a finite number")
  if positive and value <= 0:
    raise _fail(path, field, value, "expected a number > 0")
  return float(value)


def _names(path, field, value) -> tuple[str, ...]:
  if not isinstance(value, list) or not all(isinstance(v, str) and v for v in value):
    raise _fail(path, field, value, "expected a list of non-empty names, e.g. [\"left_foot\", \"right_foot\"]")
  if len(set(value)) != len(value):
    raise _fail(path, field, value, "expected each name once")
  return tuple(value)


def _text(path, field, value) -> str:
  if not isinstance(value, str) or not value:
    raise _fail(path, field, value, "expected a non-empty string")
  return value


def _check_keys(path, where: str, obj: Any, fields: tuple[str, ...], optional: tuple[str, ...] = ()) -> None:
  if not isinstance(obj, dict):
    raise _fail(path, where or "(top level)", type(obj).__name__, f"expected an object with {', '.join(fields)}")
  prefix = f"{where}." if where else ""
  for key in fields:
    if key not in obj:
      raise _fail(path, prefix + key, "nothing", "add it (see the robot.json layout in dfm_jax/robots.py)")
  for key in obj:
    if key not in fields + optional:
      raise _fail(path, prefix + key, "an unknown field", f"remove it or use one of {', '.join(fields + optional)}")


def _reward_scales(path, value) -> tuple[tuple[str, float], ...]:
  if not isinstance(value, dict) or not all(isinstance(k, str) and k for k in value):
    raise _fail(path, "reward_scales", value, "expected an object of reward term -> scale, e.g. {\"torque\": -1e-05}")
  return tuple((name, _number(path, f"reward_scales.{name}", scale)) for name, scale in value.items())


def _imu_filter(path, value) -> tuple[tuple[str, float | str], ...]:
  if not isinstance(value, dict):
    raise _fail(path, "imu_filter", value, f"expected an object with some of {', '.join(IMU_FILTER_FIELDS)}, e.g. "
                "{\"time_constant_s\": 2.0}")
  _check_keys(path, "imu_filter", value, (), IMU_FILTER_FIELDS)
  pairs = []
  for key, item in value.items():
    field = f"imu_filter.{key}"
    if key == "start" and item not in IMU_FILTER_STARTS:
      raise _fail(path, field, item, f"expected one of {', '.join(IMU_FILTER_STARTS)}")
    if key != "start":
      item = _number(path, field, item, positive=True)
    if key == "accel_tolerance" and item >= 1.0:
      raise _fail(path, field, item, "expected a fraction of g in (0, 1), e.g. 0.1 (|a| within 10 % of g)")
    pairs.append((key, item))
  return tuple(pairs)


def _some_names(path, field, value) -> tuple[str, ...]:
  names = _names(path, field, value)
  if not names:
    raise _fail(path, field, value, "expected at least one name; leave the field out for its default")
  return names


def _joints_of(path, field, value, joints: tuple[str, ...]) -> tuple[str, ...]:
  names = _some_names(path, field, value)
  for name in names:
    if name not in joints:
      raise _fail(path, field, name, f"expected joint names from 'joints' ({', '.join(joints)})")
  return names


def _transition(path, value, joints: tuple[str, ...]) -> MeasuredJoints:
  _check_keys(path, "figures.transition", value, ("group", "joints"), ("labels",))
  measured = _joints_of(path, "figures.transition.joints", value["joints"], joints)
  labels = value.get("labels", list(measured))
  if (not isinstance(labels, list) or len(labels) != len(measured)
      or not all(isinstance(label, str) and label for label in labels)):
    raise _fail(path, "figures.transition.labels", labels,
                f"expected one non-empty label per joint of figures.transition.joints ({len(measured)})")
  return MeasuredJoints(_text(path, "figures.transition.group", value["group"]), measured, tuple(labels))


def _figures(path, value, joints: tuple[str, ...], head: tuple[str, ...]) -> FigureSpec:
  if not isinstance(value, dict):
    raise _fail(path, "figures", value, f"expected an object with some of {', '.join(_FIGURE_FIELDS)}")
  _check_keys(path, "figures", value, (), _FIGURE_FIELDS)
  found = {}
  for field in FIGURE_DANCES:
    if field in value:
      parse = _text if FIGURE_DANCES[field] == 1 else _some_names
      found[field] = parse(path, f"figures.{field}", value[field])
  if "demo_transition" in found and len(found["demo_transition"]) != 2:
    raise _fail(path, "figures.demo_transition", value["demo_transition"], "expected two dances, [A, B]")
  for field, count in _FIGURE_JOINTS.items():
    found[field] = _joints_of(path, f"figures.{field}", value[field], joints) if field in value else joints[:count]
  if "paper_table_iv" in value:
    found["paper_table_iv"] = _text(path, "figures.paper_table_iv", value["paper_table_iv"])
  groups = value.get("joint_groups", {"all": list(joints)})
  if not isinstance(groups, dict) or not groups:
    raise _fail(path, "figures.joint_groups", groups, "expected an object of group -> joint names, e.g. "
                "{\"head\": [\"head_pitch\", \"head_yaw\"]}")
  found["joint_groups"] = tuple((_text(path, "figures.joint_groups", group),
                                 _joints_of(path, f"figures.joint_groups.{group}", names, joints))
                                for group, names in groups.items())
  first = joints[:2]
  default = MeasuredJoints("head", head, head) if head else MeasuredJoints("measured", first, first)
  found["transition"] = _transition(path, value["transition"], joints) if "transition" in value else default
  return FigureSpec(**found)


def _parse_joints(path: pathlib.Path, joints: Any, scale: float) -> dict[str, np.ndarray | tuple]:
  if not isinstance(joints, list) or not joints:
    raise _fail(path, "joints", joints, "expected a non-empty list of joint objects")
  names = []
  for i, joint in enumerate(joints):
    _check_keys(path, f"joints[{i}]", joint, _JOINT_FIELDS)
    names.append(_text(path, f"joints[{i}].name", joint["name"]))
  if len(set(names)) != len(names):
    raise _fail(path, "joints[].name", names, "expected each joint name once")
  lower, upper, speed, home, kp, kv, perm, sign = ([] for _ in range(8))
  for i, joint in enumerate(joints):
    where = f"joints[{i}] ({joint['name']})"
    rng = joint["range"]
    if not isinstance(rng, list) or len(rng) != 2:
      raise _fail(path, f"{where}.range", rng, "expected [lower, upper]")
    lo, hi = (_number(path, f"{where}.range", v) * scale for v in rng)
    if not lo < hi:
      raise _fail(path, f"{where}.range", rng, "expected lower < upper")
    q0 = _number(path, f"{where}.home", joint["home"])
    if not lo <= q0 <= hi:
      raise _fail(path, f"{where}.home", q0, f"expected a value inside the range [{lo:.6g}, {hi:.6g}] rad")
    lower.append(lo)
    upper.append(hi)
    home.append(q0)
    speed.append(_number(path, f"{where}.speed_limit", joint["speed_limit"], positive=True))
    kp.append(_number(path, f"{where}.kp", joint["kp"], positive=True))
    gain = _number(path, f"{where}.kv", joint["kv"])
    if gain < 0:
      raise _fail(path, f"{where}.kv", gain, "expected a number >= 0")
    kv.append(gain)
    if joint["mirror"] not in names:
      raise _fail(path, f"{where}.mirror", joint["mirror"], f"expected one of the joint names {names}")
    perm.append(names.index(joint["mirror"]))
    if joint["mirror_sign"] not in (1, -1) or isinstance(joint["mirror_sign"], bool):
      raise _fail(path, f"{where}.mirror_sign", joint["mirror_sign"], "expected 1 or -1")
    sign.append(float(joint["mirror_sign"]))
  for i, j in enumerate(perm):
    if perm[j] != i or sign[j] != sign[i]:
      raise _fail(path, f"joints[{i}] ({names[i]}).mirror", names[j],
                  f"expected a mirror pair: '{names[j]}' must name '{names[i]}' as its mirror with the same sign")
  return dict(joint_names=tuple(names), joint_lower=lower, joint_upper=upper, joint_speed_limit=speed,
              home_qpos=home, kp=kp, kv=kv, mirror_permutation=perm, mirror_sign=sign)


def parse_robot(path: pathlib.Path, raw: Any) -> RobotSpec:
  """The spec from the decoded JSON of `path` (files are resolved beside it)."""
  _check_keys(path, "", raw, _TOP_FIELDS, _OPTIONAL_FIELDS)
  unit = raw["range_unit"]
  if unit not in _RANGE_UNITS:
    raise _fail(path, "range_unit", unit, f"expected one of {sorted(_RANGE_UNITS)}")
  joints = _parse_joints(path, raw["joints"], _RANGE_UNITS[unit])
  sim_dt = _number(path, "sim_dt", raw["sim_dt"], positive=True)
  ctrl_dt = _number(path, "ctrl_dt", raw["ctrl_dt"], positive=True)
  substeps = ctrl_dt / sim_dt
  if substeps < 1 or abs(substeps - round(substeps)) > 1e-9:
    raise _fail(path, "ctrl_dt", ctrl_dt, f"expected a whole multiple of sim_dt = {sim_dt}")
  files = {}
  for field in ("mjcf", "scene"):
    file = path.parent / _text(path, field, raw[field])
    if not file.is_file():
      raise _fail(path, field, raw[field], f"no such file {file}; expected a path relative to {path.parent}")
    files[field] = file
  head = _names(path, "head_joints", raw["head_joints"]) if raw["head_joints"] else ()
  for name in head:
    if name not in joints["joint_names"]:
      raise _fail(path, "head_joints", name, f"expected joint names from 'joints' ({', '.join(joints['joint_names'])})")
  arrays = {k: _read_only(v, np.int64 if k == "mirror_permutation" else np.float64) for k, v in joints.items()
            if k != "joint_names"}
  return RobotSpec(
      name=_text(path, "name", raw["name"]), joint_names=joints["joint_names"], **arrays,
      feet=_names(path, "feet", raw["feet"]), fall_geoms=_names(path, "fall_geoms", raw["fall_geoms"]),
      head_joints=head, trunk_body=_text(path, "trunk_body", raw["trunk_body"]),
      imu_site=_text(path, "imu_site", raw["imu_site"]), sim_dt=sim_dt, ctrl_dt=ctrl_dt,
      motion_fps=_number(path, "motion_fps", raw["motion_fps"], positive=True), **files,
      figures=_figures(path, raw.get("figures", {}), joints["joint_names"], head),
      reward_scales=_reward_scales(path, raw["reward_scales"]) if "reward_scales" in raw else (),
      imu_filter=_imu_filter(path, raw["imu_filter"]) if "imu_filter" in raw else ())


DEFAULT_ROBOT = "aibo"  # The paper's robot; every stage takes it unless told otherwise.


def robot_flag(robot: str) -> str:
  """The ` --robot NAME` that a printed command needs for `robot` (empty for the default robot)."""
  return "" if robot == DEFAULT_ROBOT else f" --robot {robot}"


def model_id(model, kind, name: str, source: Any, robot: str) -> int:
  """The id of element `name` of `kind` (a mujoco.mjtObj) in `model`, loaded from `source`; a missing one is refused
  with the contract it breaks (the names in robots/<robot>/robot.json)."""
  import mujoco  # pylint: disable=import-outside-toplevel  # the specs themselves load without MuJoCo
  i = mujoco.mj_name2id(model, kind, name)
  if i < 0:
    raise ValueError(f"{source}: no {kind.name[6:].lower()} named '{name}'; expected the contract of "
                     f"robots/{robot}/{ROBOT_FILE}")
  return i


def known_robots(robots_dir: str | pathlib.Path | None = None) -> list[str]:
  """The names of the robots with a robot.json under `robots_dir` (default `robots/`)."""
  root = pathlib.Path(robots_dir) if robots_dir is not None else ROBOTS_DIR
  return sorted(p.parent.name for p in root.glob(f"*/{ROBOT_FILE}"))


@functools.lru_cache(maxsize=None)
def load_robot(name: str = DEFAULT_ROBOT, robots_dir: str | pathlib.Path | None = None) -> RobotSpec:
  """The spec in `<robots_dir>/<name>/robot.json` (default `robots/` of the repo, or $DFM_ROBOTS_DIR), read once
  per process: specs are immutable, so every stage shares one object per robot."""
  root = pathlib.Path(robots_dir) if robots_dir is not None else ROBOTS_DIR
  path = root / name / ROBOT_FILE
  if not path.is_file():
    raise RobotSpecError(f"{path}: field 'robot': found no robot '{name}'; expected one of {known_robots(root)}")
  try:
    raw = json.loads(path.read_text())
  except json.JSONDecodeError as err:
    raise RobotSpecError(f"{path}: field '(file)': found invalid JSON ({err}); fix the syntax") from None
  spec = parse_robot(path, raw)
  if spec.name != name:
    raise _fail(path, "name", spec.name, f"expected '{name}', the folder's name")
  return spec
