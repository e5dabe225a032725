"""The policy's contract: the Table II observation and the action -> joint-target mapping, in one place.

The MJX env (`learning.env`), the 100 Hz runtime (`inference.runtime`), the exported bundle's header
(`inference.bundle`) and the transition experiment all build observations and targets through these functions, so
a policy trained in one runs unchanged in the others. The functions take `xp`, the array module (numpy or
jax.numpy), and use only operations both share; this module imports neither jax nor the training stack.

Widths are aibo's below; every function takes the robot's spec (`dfm_jax.robots.RobotSpec`, default aibo), whose
joint count J and feet set them.

Observation (DFM, Table II), in order: q 14, qd 14, last action 14, foot contacts 4, gravity in the IMU frame 3,
then the reference features of the conditioning mode, then the curriculum's command:
- 'dfm' and 'fld': sin(2 pi phi), cos(2 pi phi), frequency, amplitude, offset, c channels each (5c; 89 dims in all
  for c = 8);
- 'deepmimic' (the paper's baseline): the reference pose q_ref 14 and the clip phase as sin, cos 2;
- commands: imitation none, locomotion the yaw rate 1, gaze the head pitch and yaw 2.
Action: target = base + per-joint scale * action, clipped to the joint limits; base is the decoded reference q*
('residual') or the home pose ('home'); the scale is action_scale, times head_action_gain on the head joints.
"""

from typing import Any

import numpy as np

from dfm_jax import robots


def proprio_layout(spec: robots.RobotSpec | None = None) -> tuple[tuple[str, int], ...]:
  """(name, width) of the proprioceptive observation: q, qd, last action [J] each, foot contacts, gravity 3."""
  spec = spec or robots.load_robot()
  j = spec.num_joints
  return (("q", j), ("qd", j), ("last_action", j), ("foot_contact", len(spec.feet)), ("gravity", 3))


def deepmimic_layout(spec: robots.RobotSpec | None = None) -> tuple[tuple[str, int], ...]:
  """(name, width) of DeepMimic's reference features: q_ref [J] and the clip phase as sin, cos."""
  return (("q_ref", (spec or robots.load_robot()).num_joints), ("sin_clip_phase", 1), ("cos_clip_phase", 1))


PROPRIO_LAYOUT = proprio_layout()  # aibo's
PROPRIO_SIZE = sum(width for _, width in PROPRIO_LAYOUT)  # 49
LATENT_FEATURES = ("sin_phase", "cos_phase", "frequency", "amplitude", "offset")
DEEPMIMIC_LAYOUT = deepmimic_layout()  # aibo's
COMMAND_LAYOUT = {"imitation": (), "locomotion": (("yaw_rate_cmd", 1),), "gaze": (("head_pitch_cmd", 1),
                                                                                ("head_yaw_cmd", 1))}
COMMAND_SIZE = {task: sum(width for _, width in layout) for task, layout in COMMAND_LAYOUT.items()}
CONDITIONINGS = ("dfm", "fld", "deepmimic")
ACTION_MODES = ("residual", "home")


def reference_layout(conditioning: str, channels: int = 8,
                     spec: robots.RobotSpec | None = None) -> tuple[tuple[str, int], ...]:
  """(name, width) of the reference features of `conditioning`."""
  if conditioning not in CONDITIONINGS:
    raise ValueError(f"policy_io: conditioning {conditioning!r}; expected one of {CONDITIONINGS}")
  if conditioning == "deepmimic":
    return deepmimic_layout(spec)
  return tuple((name, channels) for name in LATENT_FEATURES)


def observation_layout(conditioning: str, channels: int = 8, task: str = "imitation",
                       spec: robots.RobotSpec | None = None) -> tuple[tuple[str, int], ...]:
  """(name, width) of every piece of the observation, in order."""
  if task not in COMMAND_LAYOUT:
    raise ValueError(f"policy_io: task {task!r}; expected one of {tuple(COMMAND_LAYOUT)}")
  return proprio_layout(spec) + reference_layout(conditioning, channels, spec) + COMMAND_LAYOUT[task]


def observation_size(conditioning: str, channels: int = 8, task: str = "imitation",
                     spec: robots.RobotSpec | None = None) -> int:
  """Table II: 49 proprioceptive dims + 5c latent dims (89 for c = 8); DeepMimic: + q_ref (14) + clip phase (2);
  curricula append their command (locomotion 1, gaze 2). Widths for aibo; `spec` gives another robot's."""
  return sum(width for _, width in observation_layout(conditioning, channels, task, spec))


def latent_features(phase: Any, frequency: Any, amplitude: Any, offset: Any, xp: Any = np) -> Any:
  """[..., 5c] DFM/FLD reference features from the latents [..., c] (phase in cycles)."""
  angle = 2.0 * xp.pi * phase
  return xp.concatenate([xp.sin(angle), xp.cos(angle), frequency, amplitude, offset], axis=-1)


def deepmimic_features(q_ref: Any, frame: Any, num_frames: int, xp: Any = np) -> Any:
  """[..., 16] DeepMimic reference features: q_ref [..., 14] and the clip phase of `frame` (of `num_frames`)."""
  clip_phase = 2.0 * xp.pi * frame / num_frames
  return xp.concatenate([q_ref, xp.sin(clip_phase)[..., None], xp.cos(clip_phase)[..., None]], axis=-1)


def observation(q: Any, qd: Any, last_action: Any, foot_contact: Any, gravity: Any, reference: Any,
                command: Any = None, xp: Any = np) -> Any:
  """[..., observation_size] from the named pieces (foot_contact as 0/1 floats; reference from latent_features or
  deepmimic_features; command None or [..., 0] for imitation)."""
  pieces = [q, qd, last_action, foot_contact, gravity, reference]
  if command is not None:
    pieces.append(command)
  return xp.concatenate(pieces, axis=-1)


def split_observation(obs: Any, conditioning: str, channels: int = 8, task: str = "imitation",
                      spec: robots.RobotSpec | None = None) -> dict[str, Any]:
  """The named pieces of `obs` [..., observation_size] (a view per piece)."""
  out, start = {}, 0
  for name, width in observation_layout(conditioning, channels, task, spec):
    out[name] = obs[..., start:start + width]
    start += width
  if obs.shape[-1] != start:
    raise ValueError(f"policy_io: observation of width {obs.shape[-1]}; expected {start} ({conditioning}, "
                     f"c = {channels}, {task})")
  return out


def joint_action_scale(action_scale: float, head_action_gain: float = 1.0,
                       spec: robots.RobotSpec | None = None) -> np.ndarray:
  """[J] rad per unit action in the robot's joint order: action_scale, times head_action_gain on its head joints."""
  spec = spec or robots.load_robot()
  head = np.isin(spec.joint_names, spec.head_joints)
  return np.where(head, action_scale * head_action_gain, action_scale).astype(np.float32)


def joint_targets(q_star: Any, action: Any, scale: Any, action_mode: str = "residual", xp: Any = np,
                  spec: robots.RobotSpec | None = None) -> Any:
  """PD targets [..., J]: q* (residual mode) or the robot's home pose, plus scale [J] * action, clipped to its joint
  limits."""
  if action_mode not in ACTION_MODES:
    raise ValueError(f"policy_io: action_mode {action_mode!r}; expected one of {ACTION_MODES}")
  spec = spec or robots.load_robot()
  base = q_star if action_mode == "residual" else xp.asarray(spec.home_qpos, xp.float32)
  lower, upper = xp.asarray(spec.joint_lower, xp.float32), xp.asarray(spec.joint_upper, xp.float32)
  return xp.clip(base + xp.asarray(scale) * action, lower, upper)
