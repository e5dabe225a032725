"""Robot poses in plain MuJoCo for the robot's and the env's contact tests."""

import mujoco
import numpy as np

from dfm_jax import robot


def home_data(model: mujoco.MjModel) -> mujoco.MjData:
  """The home keyframe, standing on its paws, after mj_forward."""
  data = mujoco.MjData(model)
  mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)
  mujoco.mj_forward(model, data)
  return data


def held_at(model: mujoco.MjModel, joint_qpos: np.ndarray, height: float = 1.0) -> mujoco.MjData:
  """Kinematics of the robot held upright with its trunk at `height` and the given 14 joint angles (at 1 m nothing
  touches the floor)."""
  data = mujoco.MjData(model)
  data.qpos[:7] = [0.0, 0.0, height, 1.0, 0.0, 0.0, 0.0]
  data.qpos[7:] = joint_qpos
  mujoco.mj_forward(model, data)
  return data


def crossed_left_legs() -> np.ndarray:
  """[14] the home pose with the left front leg swung back and the left hind leg forward, knees straight: they cross
  (thigh into thigh, shank into shank)."""
  q = robot.HOME_QPOS.copy()
  q[robot.JOINT_NAMES.index("FL_hip_pitch")], q[robot.JOINT_NAMES.index("RL_hip_pitch")] = -1.2, 1.2
  q[robot.JOINT_NAMES.index("FL_knee")] = q[robot.JOINT_NAMES.index("RL_knee")] = 0.0
  return q


def touching_pairs(model: mujoco.MjModel, data: mujoco.MjData) -> set[str]:
  """Names of the explicit contact pairs whose geoms currently touch (dist < 0), from MuJoCo's contact list."""
  pair_of_geoms = {frozenset((int(model.pair_geom1[i]), int(model.pair_geom2[i]))): model.pair(i).name
                   for i in range(model.npair)}
  return {pair_of_geoms[frozenset(map(int, c.geom))] for c in data.contact[:data.ncon] if c.dist < 0}
