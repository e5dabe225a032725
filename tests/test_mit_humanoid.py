"""The MIT Humanoid MJCF agrees with its robot.json and behaves: order, ranges, signs, mirror, mass, standing."""

import mujoco
import numpy as np
import pytest
import robot_poses

from dfm_jax import robots

_STAND_SECONDS = 2.0
# Sum of the link masses of the public MIT Humanoid URDF (humanoid_R_sf.urdf): 24.25 kg; the paper's robot is
# "about 24 kg" (Chignoli et al. 2021).
_URDF_MASS_KG = 24.25


@pytest.fixture(scope="module")
def spec() -> robots.RobotSpec:
  return robots.load_robot("mit_humanoid")


@pytest.fixture(scope="module")
def model(spec) -> mujoco.MjModel:
  return mujoco.MjModel.from_xml_path(str(spec.scene))


def _sensor_counts(model: mujoco.MjModel, data: mujoco.MjData, prefix: str) -> dict[str, float]:
  return {model.sensor(i).name: float(data.sensor(i).data[0]) for i in range(model.nsensor)
          if model.sensor(i).name.startswith(prefix)}


def test_both_files_compile_and_stay_small(spec, model):
  alone = mujoco.MjModel.from_xml_path(str(spec.mjcf))
  assert alone.nu == model.nu == spec.num_joints == 18
  assert model.nbody <= 25 and model.ngeom <= 20  # fast in MJX.
  assert not np.any(model.geom_contype) and not np.any(model.geom_conaffinity)  # only explicit pairs collide.
  assert model.opt.timestep == pytest.approx(spec.sim_dt)
  assert spec.head_joints == ()


def test_joint_order_ranges_and_gains_follow_the_spec(spec, model):
  assert tuple(model.actuator(i).name for i in range(model.nu)) == spec.joint_names
  for i, name in enumerate(spec.joint_names):
    joint = model.joint(name)
    assert model.actuator_trnid[i, 0] == joint.id
    assert joint.qposadr[0] == 7 + i and joint.dofadr[0] == 6 + i  # qpos[7:] in spec order.
  joint_range = np.array([model.joint(n).range for n in spec.joint_names])
  np.testing.assert_allclose(joint_range, np.stack([spec.joint_lower, spec.joint_upper], 1), atol=1e-12)
  np.testing.assert_allclose(model.actuator_ctrlrange, joint_range, atol=1e-12)
  np.testing.assert_allclose(model.actuator_gainprm[:, 0], spec.kp)
  np.testing.assert_allclose(-model.actuator_biasprm[:, 2], spec.kv)
  np.testing.assert_allclose(model.numeric("joint_speed_limit").data, spec.joint_speed_limit)
  np.testing.assert_allclose(model.key("home").qpos[7:], spec.home_qpos)
  np.testing.assert_allclose(model.key("home").ctrl, spec.home_qpos)


def test_named_parts_exist(spec, model):
  assert model.site(spec.imu_site).bodyid[0] == model.body(spec.trunk_body).id
  for foot in spec.feet:
    assert model.sensor(f"{foot}_contact").type == mujoco.mjtSensor.mjSENS_CONTACT
    assert model.pair(f"{foot}_floor").id >= 0
  for geom in spec.fall_geoms:
    assert model.sensor(f"fall_{geom}").type == mujoco.mjtSensor.mjSENS_CONTACT


def test_total_mass_is_the_urdfs(model):
  assert model.body_subtreemass[0] == pytest.approx(_URDF_MASS_KG, abs=0.05)


def test_leg_length_is_about_0_7_m(spec, model):
  """Straight legs: trunk origin to sole 0.71 m (FLD starts the robot at 0.7 m; thigh 0.249 + shank 0.2785)."""
  data = robot_poses.held_at(model, np.zeros(spec.num_joints))
  sole = data.site("left_sole").xpos[2]
  assert data.qpos[2] - sole == pytest.approx(0.7125, abs=1e-6)


def _moved(model, spec, point: str, joint: str, angle: float, base=None) -> np.ndarray:
  """World displacement of site or geom `point` when `joint` goes from 0 to `angle` (others at `base` or home)."""
  q = spec.home_qpos.copy() if base is None else base.copy()
  def where(q):
    data = robot_poses.held_at(model, q)
    return (data.site(point).xpos if point.endswith(("sole", "hand")) else data.geom(point).xpos).copy()
  start = where(q)
  q[spec.joint_index(joint)] += angle
  return where(q) - start


@pytest.mark.parametrize("side", ["left", "right"])
def test_leg_joint_signs(spec, model, side):
  outward = 1.0 if side == "left" else -1.0
  sole = f"{side}_sole"
  assert _moved(model, spec, sole, f"{side}_hip_pitch", 0.2)[0] > 0.05  # foot swings forward.
  knee = _moved(model, spec, sole, f"{side}_knee", 0.2)
  assert knee[0] < -0.03 and knee[2] > 0.0  # flexing lifts the foot backward.
  assert outward * _moved(model, spec, sole, f"{side}_hip_abad", 0.2)[1] > 0.05  # abduction: foot outward.
  straight = np.zeros(spec.num_joints)
  toe = _moved(model, spec, f"{side}_foot", f"{side}_hip_yaw", 0.3, base=straight)  # geom centre is ahead of ankle.
  assert outward * toe[1] > 0.005  # toe turns outward.
  assert _moved(model, spec, f"{side}_foot", f"{side}_ankle", 0.3, base=straight)[2] > 0.005  # toe up.


@pytest.mark.parametrize("side", ["left", "right"])
def test_arm_joint_signs(spec, model, side):
  outward = 1.0 if side == "left" else -1.0
  hand = f"{side}_hand"
  straight = np.zeros(spec.num_joints)
  assert _moved(model, spec, hand, f"{side}_shoulder_pitch", 0.3, base=straight)[0] > 0.1  # arm forward.
  assert outward * _moved(model, spec, hand, f"{side}_shoulder_abad", 0.3, base=straight)[1] > 0.1  # arm out.
  assert _moved(model, spec, hand, f"{side}_elbow", 0.5, base=straight)[0] > 0.1  # forearm forward.
  bent = straight.copy()
  bent[spec.joint_index(f"{side}_elbow")] = 1.5
  assert outward * _moved(model, spec, hand, f"{side}_shoulder_yaw", 0.3, base=bent)[1] > 0.05  # hand outward.


def _mirror_name(name: str) -> str:
  for a, b in (("left_", "right_"), ("right_", "left_")):
    if name.startswith(a):
      return b + name[len(a):]
  return name


def test_mirror_symmetry(spec, model):
  """A pose and its spec mirror give left/right mirrored geoms, so motion mirroring is physical."""
  q = np.random.default_rng(0).uniform(spec.joint_lower, spec.joint_upper)
  data, data_mirror = robot_poses.held_at(model, q), robot_poses.held_at(model, spec.mirror(q))
  flip_y = np.array([1.0, -1.0, 1.0])
  for g in range(model.ngeom):
    name = model.geom(g).name
    if name == "floor":
      continue
    other = model.geom(_mirror_name(name)).id
    np.testing.assert_allclose(data_mirror.geom_xpos[other], flip_y * data.geom_xpos[g], atol=1e-9, err_msg=name)
    assert model.body_mass[model.geom_bodyid[other]] == pytest.approx(model.body_mass[model.geom_bodyid[g]])


def test_stands_under_pd_in_home_pose(spec, model):
  data = robot_poses.home_data(model)
  start_height = data.qpos[2]
  assert all(data.sensor(f"{foot}_contact").data[0] > 0 for foot in spec.feet)
  for step in range(int(_STAND_SECONDS / spec.sim_dt)):
    mujoco.mj_step(model, data)
    assert all(data.sensor(f"{foot}_contact").data[0] > 0 for foot in spec.feet), step
    assert not any(_sensor_counts(model, data, "fall_").values()), step
    assert not any(_sensor_counts(model, data, "selfcol_").values()), step
    assert abs(data.qpos[2] - start_height) < 0.015, step  # knees give a little under 24 kg, no more.
  assert data.sensor("imu_zaxis").data[2] > 0.99  # upright.
  np.testing.assert_allclose(data.qpos[7:], spec.home_qpos, atol=0.06)
  assert np.all(np.abs(data.qvel) < 0.1)  # nearly at rest.


def test_lifted_feet_read_zero(spec, model):
  data = robot_poses.held_at(model, spec.home_qpos, height=1.5)
  assert all(data.sensor(f"{foot}_contact").data[0] == 0 for foot in spec.feet)
  assert not robot_poses.touching_pairs(model, data)
