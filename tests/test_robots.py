"""The robot spec: aibo's robot.json equals dfm_jax/robot.py and its MJCF; bad robot.json files fail clearly."""

import json
import pathlib
import shutil

import mujoco
import numpy as np
import pytest

from dfm_jax import robot, robots


@pytest.fixture(scope="module")
def aibo() -> robots.RobotSpec:
  return robots.load_robot("aibo")


def test_aibo_spec_equals_robot_py(aibo):
  assert aibo.name == "aibo"
  assert aibo.joint_names == robot.JOINT_NAMES and aibo.num_joints == robot.NUM_JOINTS
  for field, constant in [("joint_lower", robot.JOINT_LOWER), ("joint_upper", robot.JOINT_UPPER),
                          ("joint_speed_limit", robot.JOINT_SPEED_LIMIT), ("home_qpos", robot.HOME_QPOS),
                          ("mirror_permutation", robot.MIRROR_PERMUTATION), ("mirror_sign", robot.MIRROR_SIGN)]:
    np.testing.assert_array_equal(getattr(aibo, field), constant, err_msg=field)  # bit-equal: figures cannot move.
  assert aibo.feet == robot.FEET and aibo.head_joints == robot.HEAD_JOINTS
  assert (aibo.sim_dt, aibo.ctrl_dt, aibo.n_substeps, aibo.motion_fps) == (
      robot.SIM_DT, robot.CTRL_DT, robot.N_SUBSTEPS, robot.MOTION_FPS)
  assert aibo.mjcf == robot.AIBO_XML and aibo.scene == robot.SCENE_XML


def test_aibo_spec_matches_its_mjcf(aibo):
  model = mujoco.MjModel.from_xml_path(str(aibo.scene))
  assert tuple(model.actuator(i).name for i in range(model.nu)) == aibo.joint_names
  np.testing.assert_allclose(model.actuator_gainprm[:, 0], aibo.kp)
  np.testing.assert_allclose(-model.actuator_biasprm[:, 2], aibo.kv)
  np.testing.assert_allclose(model.key("home").qpos[7:], aibo.home_qpos)
  assert model.body(aibo.trunk_body).jntnum[0] == 1 and model.jnt_type[model.body(aibo.trunk_body).jntadr[0]] == 0
  assert model.site(aibo.imu_site).bodyid[0] == model.body(aibo.trunk_body).id
  for geom in aibo.fall_geoms:
    assert model.sensor(f"fall_{geom}").type == mujoco.mjtSensor.mjSENS_CONTACT
  for foot in aibo.feet:
    assert model.sensor(f"{foot}_contact").type == mujoco.mjtSensor.mjSENS_CONTACT


def test_spec_arrays_are_read_only(aibo):
  with pytest.raises(ValueError):
    aibo.joint_lower[0] = 0.0
  np.testing.assert_array_equal(aibo.mirror(aibo.mirror(aibo.home_qpos)), aibo.home_qpos)


def _edited_copy(tmp_path: pathlib.Path, edit) -> pathlib.Path:
  """A copy of robots/aibo/ under tmp_path whose robot.json was changed by `edit(raw)`."""
  folder = tmp_path / "aibo"
  shutil.copytree(robots.ROBOTS_DIR / "aibo", folder)
  raw = json.loads((folder / robots.ROBOT_FILE).read_text())
  edit(raw)
  (folder / robots.ROBOT_FILE).write_text(json.dumps(raw))
  return tmp_path


def _set(path: str, value):
  def edit(raw):
    *keys, last = path.split("/")
    obj = raw
    for key in keys:
      obj = obj[int(key)] if isinstance(obj, list) else obj[key]
    if value is KeyError:
      del obj[last]
    else:
      obj[last] = value
  return edit


@pytest.mark.parametrize("path, value, message", [
    ("sim_dt", KeyError, "field 'sim_dt': found 'nothing'; add it"),
    ("colour", KeyError, None),  # a no-op edit: the copy loads.
    ("joints/2/range", [1.0, -1.0], "field 'joints[2] (FL_knee).range'"),
    ("joints/2/home", 3.0, "field 'joints[2] (FL_knee).home'"),
    ("joints/0/mirror", "FL_hip_pitch", "expected a mirror pair"),
    ("joints/0/mirror_sign", 0, "expected 1 or -1"),
    ("joints/0/kp", "5", "field 'joints[0] (FL_hip_pitch).kp'"),
    ("ctrl_dt", 0.011, "expected a whole multiple of sim_dt"),
    ("scene", "missing.xml", "field 'scene'"),
    ("range_unit", "grad", "field 'range_unit'"),
    ("head_joints", ["neck"], "field 'head_joints'"),
    ("name", "dog", "expected 'aibo', the folder's name"),
    ("reward_scales", {"torque": "small"}, "field 'reward_scales.torque': found 'small'; expected a finite number"),
    ("reward_scales", [-1e-5], "field 'reward_scales'"),
    ("figures/tracking_joints", ["RR_knee", "tail"],
     "field 'figures.tracking_joints': found 'tail'; expected joint names from 'joints' (FL_hip_pitch, FL_hip_roll"),
    ("figures/joint_groups", {"head": ["head_pitch", "neck"]}, "field 'figures.joint_groups.head': found 'neck'"),
    ("figures/transition", {"group": "head", "joints": ["head_pitch"], "labels": ["HP", "HY"]},
     "field 'figures.transition.labels'"),
    ("figures/transition", {"group": "head", "joints": ["jaw"]}, "field 'figures.transition.joints': found 'jaw'"),
    ("figures/demo_transition", ["head_bob"], "field 'figures.demo_transition'"),
    ("figures/gaze_joints", [], "expected at least one name"),
    ("figures/colour", "white", "field 'figures.colour': found 'an unknown field'"),
])
def test_bad_robot_json_names_file_field_and_fix(tmp_path, path, value, message):
  root = _edited_copy(tmp_path, _set(path, value) if path != "colour" else lambda raw: None)
  if message is None:
    assert robots.load_robot("aibo", root).joint_names == robot.JOINT_NAMES
    return
  with pytest.raises(robots.RobotSpecError) as err:
    robots.load_robot("aibo", root)
  assert str(root / "aibo" / "robot.json") in str(err.value) and message in str(err.value)


def test_unknown_field_and_unknown_robot(tmp_path):
  root = _edited_copy(tmp_path, lambda raw: raw.update(colour="white"))
  with pytest.raises(robots.RobotSpecError, match="field 'colour': found 'an unknown field'; remove it"):
    robots.load_robot("aibo", root)
  with pytest.raises(robots.RobotSpecError, match=r"no robot 'cat'; expected one of \['aibo'\]"):
    robots.load_robot("cat", root)
  (root / "aibo" / robots.ROBOT_FILE).write_text("{")
  with pytest.raises(robots.RobotSpecError, match="invalid JSON"):
    robots.load_robot("aibo", root)


def test_reward_scales_replace_table_iii_and_unknown_terms_are_named(tmp_path):
  from dfm_jax.learning import config  # pylint: disable=import-outside-toplevel
  assert robots.load_robot("aibo").reward_scales == () and config.RewardScales.for_robot(
      robots.load_robot("aibo")) == config.RewardScales()
  root = _edited_copy(tmp_path, _set("reward_scales", {"torque": -1e-5}))
  scales = config.RewardScales.for_robot(robots.load_robot("aibo", root))
  assert scales == config.RewardScales(torque=-1e-5)
  root = _edited_copy(tmp_path / "typo", _set("reward_scales", {"torqe": -1e-5}))
  with pytest.raises(config.ConfigError, match=r"aibo/robot.json: field 'reward_scales.torqe': found an unknown"):
    config.RewardScales.for_robot(robots.load_robot("aibo", root))


def test_every_config_for_a_robot_trains_with_its_reward_scales():
  from dfm_jax.learning import config  # pylint: disable=import-outside-toplevel
  humanoid = config.DanceEnvConfig(robot="mit_humanoid")  # as bench_env or a notebook builds it, not only train_dance
  assert humanoid.reward_scales == config.RewardScales(torque=-1e-5, joint_acceleration=-2.5e-7, self_collision=-1.0)
  assert humanoid.replace(robot="aibo").reward_scales == config.RewardScales()  # the new robot's, not the old one's
  explicit = config.RewardScales(torque=-0.5)
  assert config.DanceEnvConfig(robot="mit_humanoid", reward_scales=explicit).reward_scales == explicit
  assert config.DanceEnvConfig.from_json(humanoid.to_json()) == humanoid
  walking = config.curriculum_env_config(humanoid, "locomotion").reward_scales
  assert (walking.yaw_rate_tracking, walking.torque) == (1.0, -1e-5)  # Table III column 2 over the robot's costs
  assert config.curriculum_env_config(config.DanceEnvConfig(), "gaze").reward_scales == config.RewardScales.gaze()


def test_committed_figures_are_the_experiments_choices(aibo):
  from dfm_jax import motion  # pylint: disable=import-outside-toplevel
  assert aibo.figures.transition == robots.MeasuredJoints("head", ("head_pitch", "head_yaw"), ("HP", "HY"))
  assert [(g, [aibo.joint_index(n) for n in names]) for g, names in aibo.figures.joint_groups] == [
      ("front_legs", list(range(6))), ("rear_legs", list(range(6, 12))), ("head", [12, 13])]
  assert aibo.figures.tracking_joints == ("RR_hip_pitch", "RR_knee", "FL_hip_pitch")
  assert aibo.figures.gaze_joints == ("FL_hip_pitch", "FL_hip_roll", "FL_knee", "head_pitch")
  assert aibo.figures.paper_table_iv == "Paper (hardware): FLD 0.132, DFM 0.094."
  assert (motion.figure_dance("aibo"), motion.figure_dance("aibo", "speed_dance")) == ("rear_leg_alternate", "head_bob")
  assert motion.figure_dances("aibo", "demo_transition") == ("head_bob", "side_sway")
  humanoid = robots.load_robot("mit_humanoid")
  assert dict(humanoid.figures.joint_groups) == {"legs": humanoid.joint_names[:10], "arms": humanoid.joint_names[10:]}
  assert humanoid.figures.transition.joints == ("left_hip_pitch", "left_knee")
  assert humanoid.figures.transition.group == "left_leg"
  assert motion.figure_dances("mit_humanoid", "sim2sim_dances") == ("walk_0.6", "jog_1.2", "side_left_0.2",
                                                                     "turn_left_0.4")


def test_figures_left_out_take_the_defaults(tmp_path):
  from dfm_jax import motion  # pylint: disable=import-outside-toplevel
  spec = robots.load_robot("aibo", _edited_copy(tmp_path, _set("figures", KeyError)))
  figures, names = spec.figures, spec.joint_names
  assert (figures.reconstruction_joints, figures.tracking_joints, figures.gaze_joints, figures.sim2sim_joints) == (
      names[:3], names[:3], names[:4], names[:2])
  assert figures.joint_groups == (("all", names),) and figures.paper_table_iv == ""
  assert figures.transition == robots.MeasuredJoints("head", spec.head_joints, spec.head_joints)
  library = motion.library_for("aibo").dance_names()
  assert motion.figure_dance(spec) == library[0] and motion.figure_dances(spec, "sim2sim_dances") == library[:4]
  assert motion.figure_dances(spec, "demo_transition") == library[:2]
  headless = robots.load_robot("aibo", _edited_copy(tmp_path / "headless", lambda raw: raw.update(
      head_joints=[], figures={"dance": "head_bob"})))
  assert headless.figures.transition == robots.MeasuredJoints("measured", names[:2], names[:2])
  assert headless.figures.dance == "head_bob" and headless.figures.few_dances == ()


def test_an_unknown_figure_dance_names_the_field(tmp_path):
  from dfm_jax import motion  # pylint: disable=import-outside-toplevel
  root = _edited_copy(tmp_path, _set("figures/sim2sim_dances", ["head_bob", "moonwalk"]))
  spec = robots.load_robot("aibo", root)  # Dances are the library's, code: checked where they are used.
  with pytest.raises(robots.RobotSpecError) as err:
    motion.figure_dances(spec, "sim2sim_dances")
  assert str(root / "aibo" / "robot.json") in str(err.value)
  assert "field 'figures.sim2sim_dances': found unknown dances ['moonwalk']; expected dances of the aibo library" in (
      str(err.value))
