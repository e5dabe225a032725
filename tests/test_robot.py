"""The aibo MJCF agrees with dfm_jax/robot.py and behaves: signs, mirror, mass, standing, contacts, MJX."""

import jax
import jax.numpy as jnp
import mujoco
from mujoco import mjx
import numpy as np
import pytest

import robot_poses
from dfm_jax import robot

_STAND_SECONDS = 2.0


@pytest.fixture(scope="module")
def model() -> mujoco.MjModel:
  return mujoco.MjModel.from_xml_path(str(robot.SCENE_XML))


def _foot_contacts(data: mujoco.MjData) -> np.ndarray:
  return np.array([data.sensor(f"{foot}_contact").data[0] for foot in robot.FEET])


def _sensor_counts(model: mujoco.MjModel, data: mujoco.MjData, prefix: str) -> dict[str, float]:
  """Contact-count sensors whose names start with `prefix` (selfcol_*, fall_*)."""
  return {model.sensor(i).name: float(data.sensor(i).data[0]) for i in range(model.nsensor)
          if model.sensor(i).name.startswith(prefix)}


def test_both_files_compile_and_stay_small(model):
  alone = mujoco.MjModel.from_xml_path(str(robot.AIBO_XML))
  assert alone.nu == model.nu == robot.NUM_JOINTS
  assert model.nbody <= 20 and model.ngeom <= 20  # fast in MJX: ~20 bodies/geoms at most.
  # Only explicit pairs collide (default contype/conaffinity 0), so MJX checks nothing else.
  assert not np.any(model.geom_contype) and not np.any(model.geom_conaffinity)
  assert model.opt.timestep == pytest.approx(robot.SIM_DT)


def test_actuators_and_joints_follow_joint_names(model):
  assert tuple(model.actuator(i).name for i in range(model.nu)) == robot.JOINT_NAMES
  for i, name in enumerate(robot.JOINT_NAMES):
    joint = model.joint(name)
    assert model.actuator_trnid[i, 0] == joint.id
    assert joint.qposadr[0] == 7 + i and joint.dofadr[0] == 6 + i  # qpos[7:] in JOINT_NAMES order.
  joint_range = np.array([model.joint(n).range for n in robot.JOINT_NAMES])
  np.testing.assert_allclose(joint_range, np.stack([robot.JOINT_LOWER, robot.JOINT_UPPER], 1), atol=1e-9)
  np.testing.assert_allclose(model.actuator_ctrlrange, joint_range, atol=1e-9)


def test_speed_limits_recorded_in_xml(model):
  np.testing.assert_allclose(model.numeric("joint_speed_limit").data, robot.JOINT_SPEED_LIMIT)


def test_total_mass_is_ers1000(model):
  assert model.body_subtreemass[0] == pytest.approx(2.2, abs=0.01)


def _geom_pos_after(model: mujoco.MjModel, geom: str, joint: str, angle: float) -> np.ndarray:
  """World position of `geom` with every joint at 0 except `joint` at `angle`, minus its position at all zeros."""
  q = np.zeros(robot.NUM_JOINTS)
  base = robot_poses.held_at(model, q).geom(geom).xpos.copy()
  q[robot.JOINT_NAMES.index(joint)] = angle
  return robot_poses.held_at(model, q).geom(geom).xpos - base


@pytest.mark.parametrize("leg", robot.LEGS)
def test_leg_joint_signs(model, leg):
  side = 1.0 if leg[1] == "L" else -1.0
  assert _geom_pos_after(model, f"{leg}_foot", f"{leg}_hip_pitch", 0.3)[0] > 0.02  # paw forward.
  assert side * _geom_pos_after(model, f"{leg}_foot", f"{leg}_hip_roll", 0.3)[1] > 0.02  # paw outward.
  knee_dx = _geom_pos_after(model, f"{leg}_foot", f"{leg}_knee", 0.3)[0]
  assert (knee_dx if leg[0] == "F" else -knee_dx) > 0.01  # front paw forward, hind paw backward.


def test_head_joint_signs(model):
  camera = model.site("head_camera").id
  q = np.zeros(robot.NUM_JOINTS)
  base = robot_poses.held_at(model, q).site_xpos[camera].copy()
  q[robot.JOINT_NAMES.index("head_pitch")] = 0.3
  assert robot_poses.held_at(model, q).site_xpos[camera][2] - base[2] > 0.01  # nose up.
  q[:] = 0.0
  q[robot.JOINT_NAMES.index("head_yaw")] = 0.3
  assert robot_poses.held_at(model, q).site_xpos[camera][1] - base[1] > 0.01  # nose to the robot's left.


def _mirror_name(name: str) -> str:
  return {"L": name.replace("L_", "R_", 1), "R": name.replace("R_", "L_", 1)}.get(name[1:2], name) \
      if name[:2] in robot.LEGS else name


def test_mirror_symmetry_matches_robot_py(model):
  """A pose and its robot.py mirror give left/right mirrored geoms, so motion mirroring is physical."""
  rng = np.random.default_rng(0)
  q = rng.uniform(robot.JOINT_LOWER, robot.JOINT_UPPER)
  q_mirror = robot.MIRROR_SIGN * q[robot.MIRROR_PERMUTATION]
  data, data_mirror = robot_poses.held_at(model, q), robot_poses.held_at(model, q_mirror)
  flip_y = np.array([1.0, -1.0, 1.0])
  for g in range(model.ngeom):
    name = model.geom(g).name
    if name == "floor":
      continue
    other = model.geom(_mirror_name(name)).id
    np.testing.assert_allclose(data_mirror.geom_xpos[other], flip_y * data.geom_xpos[g], atol=1e-9, err_msg=name)
    assert model.geom_size[other] == pytest.approx(model.geom_size[g])
    assert model.body_mass[model.geom_bodyid[other]] == pytest.approx(model.body_mass[model.geom_bodyid[g]])


def test_home_keyframe_is_home_qpos(model):
  key = model.key("home")
  np.testing.assert_allclose(key.qpos[7:], robot.HOME_QPOS)
  np.testing.assert_allclose(key.ctrl, robot.HOME_QPOS)


def test_stands_in_home_pose(model):
  data = robot_poses.home_data(model)
  start_height = data.qpos[2]
  assert np.all(_foot_contacts(data) == 1.0)
  for step in range(int(_STAND_SECONDS / robot.SIM_DT)):
    mujoco.mj_step(model, data)
    if step * robot.SIM_DT > 0.5:  # after settling, every paw stays down and nothing else touches.
      assert np.all(_foot_contacts(data) == 1.0), step
      assert robot_poses.touching_pairs(model, data) == {f"{foot}_floor" for foot in robot.FEET}, step
      assert not any(_sensor_counts(model, data, "selfcol_").values()), step
      assert not any(_sensor_counts(model, data, "fall_").values()), step
  assert abs(data.qpos[2] - start_height) < 0.02
  assert data.sensor("imu_zaxis").data[2] > 0.99  # upright.
  np.testing.assert_allclose(data.qpos[7:], robot.HOME_QPOS, atol=0.06)  # PD holds the pose under gravity.
  assert np.all(np.abs(data.qvel) < 1e-2)  # at rest, not jittering.


def test_paw_sensors_read_zero_when_lifted(model):
  data = robot_poses.held_at(model, robot.HOME_QPOS, height=0.3)
  assert np.all(_foot_contacts(data) == 0.0)
  assert not robot_poses.touching_pairs(model, data)


def test_crossed_legs_touch_in_a_selfcol_pair(model):
  data = robot_poses.held_at(model, robot_poses.crossed_left_legs())
  touching = robot_poses.touching_pairs(model, data)
  assert touching and all(name.startswith("selfcol_FL_RL") for name in touching), touching
  counts = _sensor_counts(model, data, "selfcol_")
  assert {name for name, n in counts.items() if n > 0} == touching  # each pair's sensor counts its contacts.


def test_head_touches_front_leg_in_a_selfcol_pair(model):
  q = np.zeros(robot.NUM_JOINTS)
  q[robot.JOINT_NAMES.index("FL_hip_pitch")] = 2.0  # left front leg raised forward beside the face...
  q[robot.JOINT_NAMES.index("FL_knee")] = 0.5
  q[robot.JOINT_NAMES.index("head_pitch")] = -1.2  # ...head lowered and turned left into it.
  q[robot.JOINT_NAMES.index("head_yaw")] = 1.5
  data = robot_poses.held_at(model, q)
  touching = robot_poses.touching_pairs(model, data)
  assert touching and all(name.startswith("selfcol_head_FL") for name in touching), touching
  assert {name for name, n in _sensor_counts(model, data, "selfcol_").items() if n > 0} == touching


def test_trunk_on_floor_is_a_fall_contact(model):
  # Legs stretched through the floor, trunk down.
  data = robot_poses.held_at(model, np.zeros(robot.NUM_JOINTS), height=0.03)
  assert "fall_trunk" in robot_poses.touching_pairs(model, data)
  assert _sensor_counts(model, data, "fall_")["fall_trunk"] >= 1


@pytest.fixture(scope="module")
def mjx_step(model):
  mjx_model = mjx.put_model(model)
  return mjx_model, jax.jit(mjx.step)


def test_mjx_home_steps_stay_finite_and_standing(model, mjx_step):
  mjx_model, step = mjx_step
  state = mjx.put_data(model, robot_poses.home_data(model))
  for _ in range(100):
    state = step(mjx_model, state)
  assert np.all(np.isfinite(state.qpos)) and np.all(np.isfinite(state.qvel))
  foot_adr = [model.sensor(f"{foot}_contact").adr[0] for foot in robot.FEET]
  np.testing.assert_array_equal(np.asarray(state.sensordata)[foot_adr], 1.0)  # still standing after 0.25 s.
  assert float(jnp.abs(state.qpos[2] - model.key("home").qpos[2])) < 0.01


def test_mjx_contact_sensors_match_mujoco(model, mjx_step):
  """Crossed legs, trunk on the floor: one step in MJX and in MuJoCo gives the same contact-sensor counts."""
  mjx_model, step = mjx_step
  data = robot_poses.held_at(model, robot_poses.crossed_left_legs(), height=0.04)
  state = step(mjx_model, mjx.put_data(model, data))
  mujoco.mj_step(model, data)
  contact_sensors = [i for i in range(model.nsensor) if model.sensor_type[i] == mujoco.mjtSensor.mjSENS_CONTACT]
  adr = model.sensor_adr[contact_sensors]  # every contact sensor here has num=1: one value.
  expected = dict(zip((model.sensor(i).name for i in contact_sensors), data.sensordata[adr]))
  assert expected["selfcol_FL_RL_shank_shank"] > 0 and expected["fall_trunk"] > 0 and expected["FR_foot_contact"] > 0
  np.testing.assert_array_equal(np.asarray(state.sensordata)[adr], data.sensordata[adr])
