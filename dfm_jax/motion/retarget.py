"""Retargeting motion from another skeleton onto the robot's 14 joints with a small mapping file.

A source motion is an `.npz` of named channels sampled at one rate: a scalar angle per frame ([T]) or a bone
rotation per frame as a quaternion ([T, 4], scalar last as scipy's Rotation, or scalar first with
"quat_order": "wxyz"), plus `fps` (or give it in the mapping). The mapping (JSON) names, for each robot joint,

    {"source": "<angle channel>"}                               a joint angle, or
    {"rotation": "<bone>", "euler": "YXZ", "axis": 0}           one Euler angle of a bone rotation (scipy's
                                                                Rotation.as_euler: upper case = intrinsic axes),
    {"constant": 0.1}                                           a fixed angle,

each with optional "sign" (+1/-1), "offset" (rad, added after the sign), "scale" and "limits" [lo, hi] (rad, the
angle is clamped into them). Top-level keys: "fps", "loop", "degrees" (angle channels in degrees), "quat_order",
"joints". A robot joint the mapping leaves out holds its home angle (the robot's home pose), with a note. The result is
a `MotionClip` at the source rate; `io.load`/`check` then resample, check speeds and extend it as any import.

    python -m dfm_jax.motion retarget SOURCE.npz --map MAP.json --out CLIP.npz
    python -m dfm_jax.motion retarget-example --out DIR    # the worked example: a library dance as a skeleton

The worked example (`example_source`, `EXAMPLE_MAPPING`) writes a library dance as a quadruped skeleton would
record it: hip pitch and roll as one shoulder/hip quaternion per leg (roll then pitch about the bone's axes),
knees as elbow angles in degrees with the opposite sign, the head as a neck quaternion; retargeting it with the
mapping gives back the dance's joint angles.
"""

import json
import os
import pathlib

import numpy as np
from scipy.spatial.transform import Rotation

from dfm_jax import robot, robots
from dfm_jax.motion.clip import MotionClip, MotionError, fail, finite_difference_velocity

JOINT_KEYS = {"source", "rotation", "constant", "euler", "axis", "sign", "offset", "scale", "limits"}
TOP_KEYS = {"fps", "loop", "degrees", "quat_order", "joints"}


def load_mapping(path: str | os.PathLike, robot_spec: robots.RobotSpec | None = None) -> dict:
  """The mapping file, its keys and values checked against the joints of `robot_spec` (None: aibo's; unknown joints
  or keys are errors, not ignored)."""
  names = (robot_spec or robots.load_robot()).joint_names
  path = pathlib.Path(path)
  src = str(path)
  if not path.is_file():
    raise fail(src, "file", "no such file", "a JSON mapping file")
  try:
    mapping = json.loads(path.read_text(encoding="utf-8"))
  except (UnicodeDecodeError, json.JSONDecodeError) as e:
    raise fail(src, "file", f"not JSON ({e})", "a JSON object (see dfm_jax.motion.retarget)") from None
  if not isinstance(mapping, dict) or not isinstance(mapping.get("joints"), dict):
    raise fail(src, "joints", "missing or not an object", '{"joints": {"<robot joint>": {...}, ...}}')
  unknown = sorted(set(mapping) - TOP_KEYS)
  if unknown:
    raise fail(src, "mapping", f"unknown keys {unknown}", f"only {sorted(TOP_KEYS)}")
  for joint, spec in mapping["joints"].items():
    field = f"joints.{joint}"
    if joint not in names:
      raise fail(src, field, "not a robot joint", f"one of {list(names)}")
    if not isinstance(spec, dict) or len({"source", "rotation", "constant"} & set(spec)) != 1:
      raise fail(src, field, repr(spec), 'an object with exactly one of "source", "rotation", "constant"')
    bad = sorted(set(spec) - JOINT_KEYS)
    if bad:
      raise fail(src, field, f"unknown keys {bad}", f"only {sorted(JOINT_KEYS)}")
    if "rotation" in spec and (not isinstance(spec.get("euler"), str) or spec.get("axis") not in (0, 1, 2)):
      raise fail(src, field, f"euler={spec.get('euler')!r}, axis={spec.get('axis')!r}",
                 'an Euler sequence such as "YXZ" and the axis index 0, 1 or 2 to take')
    if spec.get("sign", 1) not in (1, -1):
      raise fail(src, f"{field}.sign", repr(spec["sign"]), "+1 or -1")
    for key in ("offset", "scale", "constant"):
      if key in spec and (not isinstance(spec[key], (int, float)) or not np.isfinite(spec[key])):
        raise fail(src, f"{field}.{key}", repr(spec[key]), "a finite number")
    limits = spec.get("limits")
    if limits is not None and (not isinstance(limits, list) or len(limits) != 2 or not limits[0] < limits[1]):
      raise fail(src, f"{field}.limits", repr(limits), "[lo, hi] in rad with lo < hi")
  if mapping.get("quat_order", "xyzw") not in ("xyzw", "wxyz"):
    raise fail(src, "quat_order", repr(mapping["quat_order"]), '"xyzw" (scipy) or "wxyz"')
  return mapping


def _channels(path: pathlib.Path) -> dict[str, np.ndarray]:
  src = str(path)
  if not path.is_file():
    raise fail(src, "file", "no such file", "a source motion .npz")
  try:
    with np.load(path, allow_pickle=False) as data:
      return {k: np.asarray(data[k]) for k in data.files}
  except Exception as e:  # noqa: BLE001 - a corrupt or non-npz source gets one clear message.
    raise fail(src, "file", f"unreadable ({type(e).__name__}: {e})", "a .npz of named channels") from None


def retarget(source: str | os.PathLike, mapping: dict, mapping_src: str = "mapping",
             notes: list[str] | None = None, robot_spec: robots.RobotSpec | None = None) -> MotionClip:
  """The clip of robot `robot_spec` (None: aibo) for a source motion under `mapping` (see the module docstring), at
  the source frame rate."""
  robot_spec = robot_spec or robots.load_robot()
  names = robot_spec.joint_names
  path = pathlib.Path(source)
  src = str(path)
  channels = _channels(path)
  stored = channels["fps"].item() if "fps" in channels and channels["fps"].size == 1 else None
  fps = stored if stored is not None else mapping.get("fps")
  if stored is not None and "fps" in mapping and not np.isclose(stored, mapping["fps"]):
    raise fail(mapping_src, "fps", f"{mapping['fps']} but the source says {stored}", "one frame rate: drop one")
  if not isinstance(fps, (int, float)) or not np.isfinite(fps) or fps <= 0:
    raise fail(src, "fps", repr(fps), 'a frame rate: an "fps" scalar in the source or "fps" in the mapping')
  lengths = {k: v.shape[0] for k, v in channels.items() if v.ndim >= 1 and k != "fps"}
  if not lengths or len(set(lengths.values())) != 1:
    raise fail(src, "channels", f"frame counts {lengths}", "channels of one length T ([T] angles, [T, 4] quaternions)")
  num_frames = next(iter(lengths.values()))
  degrees = bool(mapping.get("degrees", False))
  qpos = np.tile(np.asarray(robot_spec.home_qpos, np.float64), (num_frames, 1))
  left_out = [j for j in names if j not in mapping["joints"]]
  if left_out and notes is not None:
    notes.append(f"{mapping_src}: joints {left_out} are not mapped; they hold their home angles")
  for joint, spec in mapping["joints"].items():
    field = f"joints.{joint}"
    if "constant" in spec:
      angle = np.full(num_frames, float(spec["constant"]))
    elif "source" in spec:
      name = spec["source"]
      if name not in channels or channels[name].shape != (num_frames,) or channels[name].dtype.kind not in "fiu":
        raise fail(src, name, "missing or not a [T] number channel" if name not in channels else
                   f"shape {channels[name].shape}, dtype {channels[name].dtype}", f"a [{num_frames}] angle channel "
                   f"(named by {mapping_src} {field}.source)")
      angle = channels[name].astype(np.float64)
      angle = np.deg2rad(angle) if degrees else angle
    else:
      name = spec["rotation"]
      quat = channels.get(name)
      if quat is None or quat.shape != (num_frames, 4) or quat.dtype.kind not in "fiu":
        raise fail(src, name, "missing" if quat is None else f"shape {quat.shape}",
                   f"a [{num_frames}, 4] quaternion channel (named by {mapping_src} {field}.rotation)")
      quat = quat.astype(np.float64)
      if mapping.get("quat_order", "xyzw") == "wxyz":
        quat = quat[:, [1, 2, 3, 0]]
      norms = np.linalg.norm(quat, axis=1)
      if not np.all(np.isfinite(norms)) or np.any(norms < 1e-6):
        raise fail(src, name, "zero or non-finite quaternions", "unit quaternions (x, y, z, w)")
      try:
        angle = Rotation.from_quat(quat).as_euler(spec["euler"])[:, spec["axis"]]
      except ValueError as e:
        raise fail(mapping_src, f"{field}.euler", f"{spec['euler']!r} ({e})", "a sequence such as 'YXZ' or 'xyz'")
    angle = spec.get("sign", 1) * spec.get("scale", 1.0) * angle + spec.get("offset", 0.0)
    if "limits" in spec:
      angle = np.clip(angle, *spec["limits"])
    qpos[:, names.index(joint)] = angle
  loop = bool(mapping.get("loop", False))
  try:
    return MotionClip(name=path.stem, joint_names=names, fps=float(fps), qpos=qpos,
                      qvel=finite_difference_velocity(qpos, float(fps), loop), loop=loop, robot=robot_spec)
  except MotionError as e:
    raise MotionError(f"{src} retargeted with {mapping_src}: {str(e).split(': ', 1)[1]} (adjust that joint's "
                      "sign, offset or limits in the mapping)") from None


# --- The worked example --------------------------------------------------------------------------------------------

LEG_BONES = {"FL": "front_left_shoulder", "FR": "front_right_shoulder", "RL": "rear_left_hip", "RR": "rear_right_hip"}
ELBOWS = {"FL": "front_left_elbow", "FR": "front_right_elbow", "RL": "rear_left_knee", "RR": "rear_right_knee"}
# Hip pitch is the bone's Y rotation and hip roll its X: intrinsic "YXZ" Euler angles give them back exactly.
EXAMPLE_MAPPING = {
    "fps": 60, "loop": True, "degrees": True,
    "joints": {
        **{f"{leg}_hip_pitch": {"rotation": bone, "euler": "YXZ", "axis": 0} for leg, bone in LEG_BONES.items()},
        **{f"{leg}_hip_roll": {"rotation": bone, "euler": "YXZ", "axis": 1} for leg, bone in LEG_BONES.items()},
        **{f"{leg}_knee": {"source": elbow, "sign": -1} for leg, elbow in ELBOWS.items()},
        "head_pitch": {"rotation": "neck", "euler": "ZYX", "axis": 1},
        "head_yaw": {"rotation": "neck", "euler": "ZYX", "axis": 0},
    },
}


def example_source(dance: str = "side_sway", fps: float = 60.0) -> dict[str, np.ndarray]:
  """One cycle of a library dance as a skeleton records it (see the module docstring), sampled at fps."""
  from dfm_jax.motion import library  # pylint: disable=import-outside-toplevel
  d = library.get(dance)
  q, _ = d.evaluate(np.arange(int(round(d.cycle_s * fps))) / fps)
  col = lambda name: q[:, robot.JOINT_NAMES.index(name)]
  out = {"fps": np.float64(fps)}
  for leg, bone in LEG_BONES.items():
    out[bone] = Rotation.from_euler("YXZ", np.stack([col(f"{leg}_hip_pitch"), col(f"{leg}_hip_roll"),
                                                     np.zeros(len(q))], 1)).as_quat()
    out[ELBOWS[leg]] = np.rad2deg(-col(f"{leg}_knee"))
  out["neck"] = Rotation.from_euler("ZYX", np.stack([col("head_yaw"), col("head_pitch"), np.zeros(len(q))],
                                                    1)).as_quat()
  return out


def write_example(out: str | os.PathLike, dance: str = "side_sway") -> tuple[pathlib.Path, pathlib.Path]:
  """Writes OUT/<dance>_skeleton.npz and OUT/quadruped_mapping.json (the worked example's inputs)."""
  from dfm_jax import atomic  # pylint: disable=import-outside-toplevel
  import io as stdio  # pylint: disable=import-outside-toplevel
  out = pathlib.Path(out)
  buf = stdio.BytesIO()
  np.savez(buf, **example_source(dance))
  source = atomic.write(out / f"{dance}_skeleton.npz", buf.getvalue())
  return source, atomic.write_json(out / "quadruped_mapping.json", EXAMPLE_MAPPING)
