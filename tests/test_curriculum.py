"""Curricula (issue #5): commands in the env, the gaze measure in the heading frame, the imitation -> curriculum
parameter transfer, and both entry points end to end at the tiny size (locomotion chains all stages; gaze starts from
locomotion's stage-1 policy)."""

import json
import os

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from brax.training.acme import running_statistics
from brax.training.agents.ppo import networks as ppo_networks
from mujoco import mjx

from dfm_jax import robot
from dfm_jax.experiments import curriculum
from dfm_jax.learning import config as cfg_lib
from dfm_jax.learning import env as env_lib
from dfm_jax.learning import policy as policy_lib
from dfm_jax.learning import tiny


def test_curriculum_configs_use_table_iii_scales():
  base = tiny.tiny_env_config("dfm")
  loco = cfg_lib.curriculum_env_config(base, "locomotion")
  gaze = cfg_lib.curriculum_env_config(base, "gaze")
  assert loco.task == "locomotion" and loco.command_size == 1
  assert (loco.reward_scales.yaw_rate_tracking, loco.reward_scales.foot_slip, loco.reward_scales.feet_air_time) == (
      1.0, -0.15, 2.0)
  assert gaze.task == "gaze" and gaze.command_size == 2 and gaze.reward_scales.head_orientation_tracking == 0.7
  assert gaze.reward_scales.joint_pos_imitation == 1.0 and gaze.reward_scales.foot_slip == 0.0
  assert (loco.head_action_gain, gaze.head_action_gain) == (1.0, cfg_lib.GAZE_HEAD_ACTION_GAIN)
  # Explicit --set env.* assignments win over the curriculum's own settings; other sections do not touch the env.
  mine = curriculum.stage2_env_config(base, "gaze", ("env.head_action_gain=1.5", "env.reward_scales.torque=0",
                                                     "ppo.num_envs=8"))
  assert (mine.head_action_gain, mine.reward_scales.torque, mine.reward_scales.head_orientation_tracking) == (
      1.5, 0.0, 0.7)
  assert curriculum.stage2_env_config(base, "gaze") == gaze
  assert env_lib.observation_size("dfm", 8, "locomotion") == 90 and env_lib.observation_size("dfm", 8, "gaze") == 91
  with pytest.raises(ValueError, match="DanceEnvConfig.task"):
    base.replace(task="walk")


@pytest.fixture(scope="module")
def mjx_kinematics():
  model = mujoco.MjModel.from_xml_path(str(robot.SCENE_XML))
  mx = mjx.put_model(model)
  env = tiny.tiny_env("deepmimic")

  @jax.jit
  def head(qpos):
    return env.head_orientation(mjx.kinematics(mx, mjx.make_data(mx).replace(qpos=qpos)))

  return model, head


def _qpos(model, root_quat, head_pitch=0.0, head_yaw=0.0):
  q = np.array(model.key_qpos[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_KEY, "home")])
  q[3:7] = root_quat
  q[7 + 12], q[7 + 13] = head_pitch, head_yaw
  return jnp.asarray(q)


def _quat(axis, angle):
  axis = np.asarray(axis, float) / np.linalg.norm(axis)
  return np.concatenate([[np.cos(angle / 2)], np.sin(angle / 2) * axis])


def test_head_orientation_follows_joints_and_trunk(mjx_kinematics):
  model, head = mjx_kinematics
  level = _quat([0, 0, 1], 0.0)
  # Level trunk: the heading-frame head angles are the joint angles (pitch up, yaw left positive).
  np.testing.assert_allclose(head(_qpos(model, level, 0.3, -0.2)), [0.3, -0.2], atol=1e-5)
  # Trunk turned by 1 rad: the heading frame turns with it, nothing changes.
  np.testing.assert_allclose(head(_qpos(model, _quat([0, 0, 1], 1.0), 0.3, -0.2)), [0.3, -0.2], atol=1e-5)
  # Trunk nose-up by 0.2 rad (about -y) with the head joints at zero: the legs' tilt lifts the gaze.
  np.testing.assert_allclose(head(_qpos(model, _quat([0, -1, 0], 0.2))), [0.2, 0.0], atol=1e-5)


def _tiny_params(obs_size, key):
  nets = ppo_networks.make_ppo_networks(obs_size, 14, preprocess_observations_fn=running_statistics.normalize,
                                        policy_hidden_layer_sizes=(8, 8), value_hidden_layer_sizes=(8, 8))
  k1, k2, k3 = jax.random.split(key, 3)
  normalizer = running_statistics.init_state(jax.ShapeDtypeStruct((obs_size,), jnp.float32))
  normalizer = running_statistics.update(normalizer, jax.random.normal(k3, (64, obs_size)) * 3.0 + 1.0)
  return nets, [normalizer, nets.policy_network.init(k1), nets.value_network.init(k2)]


def test_extend_observation_keeps_the_policy():
  obs_size, extra = 10, 2
  nets, params = _tiny_params(obs_size, jax.random.key(0))
  wide_nets, _ = _tiny_params(obs_size + extra, jax.random.key(1))
  wide = policy_lib.extend_observation(params, extra)
  obs = jax.random.normal(jax.random.key(2), (5, obs_size))
  command = jax.random.uniform(jax.random.key(3), (5, extra), minval=-1.0, maxval=1.0)
  wide_obs = jnp.concatenate([obs, command], axis=-1)
  np.testing.assert_allclose(wide_nets.policy_network.apply(wide[0], wide[1], wide_obs),
                             nets.policy_network.apply(params[0], params[1], obs), atol=1e-5)
  np.testing.assert_allclose(wide_nets.value_network.apply(wide[0], wide[2], wide_obs),
                             nets.value_network.apply(params[0], params[2], obs), atol=1e-5)
  np.testing.assert_allclose(wide[0].mean[obs_size:], 0.0)
  np.testing.assert_allclose(wide[0].std[obs_size:], 1.0)




@pytest.fixture(scope="module")
def locomotion_run(tmp_path_factory, run_in_fresh_process):
  out = tmp_path_factory.mktemp("loco")
  # Without brax's in-training evaluator (a program of its own per stage; tests of train_dance cover it): the chain's
  # gate and summaries read the training episodes.
  args = ["-m", "dfm_jax.experiments.locomotion", "--out", str(out), "--tiny", "--conditioning", "deepmimic",
          "--eval-clips", "2", "--set", "ppo.run_evals=false"]
  run_in_fresh_process(args, out)  # In a fresh process, as every run of the tiny lean task: see tests/conftest.py.
  # (Re-running a finished chain: test_run_end.py, on a folder written there, without training.)
  return out, json.loads((out / "summary.json").read_text())


@pytest.mark.slow
def test_locomotion_chain_end_to_end(locomotion_run):
  out, first = locomotion_run
  for stage in ("1_imitation", "2_locomotion"):
    assert (out / stage / "policy" / policy_lib.META_FILE).exists() and (out / stage / "metrics.csv").exists()
  assert first["1_imitation"]["env_steps"] > 0 and first["2_locomotion"]["env_steps"] > 0
  _, cfg, _ = policy_lib.load_policy(out / "2_locomotion" / "policy")
  assert cfg.task == "locomotion" and cfg.reward_scales.yaw_rate_tracking == 1.0
  assert np.isfinite(first["yaw_rate_rmse"]) and 0.0 <= first["yaw_rate_rmse"] < 5.0
  assert 0.0 < first["imitation_mae_rad"] < 1.0
  assert set(first["eval"]["policies"]) == {"curriculum", "imitation_only"}
  assert (out / "eval" / "fig8_yaw_rate.png").exists() and (out / "eval" / "sweep.csv").exists()
  # The video of the policy under the command schedule, or the one line that says how to get it.
  videos = list((out / "eval").glob("locomotion_*.gif"))
  assert (len(videos) == 1 and "gif" in first["eval"]) or "apt-get install -y lib" in first["eval"]["gif_skipped"]


@pytest.mark.slow
def test_gaze_from_imitation_policy(locomotion_run, tmp_path, run_in_fresh_process):
  loco, _ = locomotion_run
  # Relative run and policy folders (orbax itself accepts only absolute paths).
  imitation = os.path.relpath(loco / "1_imitation" / "policy", tmp_path)
  run_in_fresh_process(["-m", "dfm_jax.experiments.gaze", "--out", "run", "--tiny", "--from-policy", imitation,
                        "--eval-clips", "2", "--set", "ppo.run_evals=false"], tmp_path)
  summary = json.loads((tmp_path / "run" / "summary.json").read_text())
  assert not (tmp_path / "run" / "1_imitation").exists()
  saved = json.loads((tmp_path / "run" / "2_gaze" / "config.json").read_text())
  assert saved["env"]["task"] == "gaze" and saved["env"]["head_action_gain"] == cfg_lib.GAZE_HEAD_ACTION_GAIN
  assert np.isfinite(summary["head_angle_rmse_rad"]) and 0.0 < summary["imitation_mae_rad"] < 1.0
  assert (tmp_path / "run" / "eval" / "fig10_gaze.png").exists()
  run_in_fresh_process(["-m", "dfm_jax.experiments.gaze", "--out", "e", "--eval-only", "--policy",
                        "run/2_gaze/policy", "--baseline", imitation, "--eval-clips", "2"], tmp_path)
  assert json.loads((tmp_path / "e" / "summary.json").read_text())["head_angle_rmse_rad"] == pytest.approx(
      summary["head_angle_rmse_rad"], rel=1e-6)


def test_eval_only_without_policy_names_the_fix(tmp_path):
  with pytest.raises(SystemExit):
    curriculum.main("gaze", ["--out", str(tmp_path / "x"), "--eval-only", "--policy", str(tmp_path / "none")])
  assert not (tmp_path / "x").exists()


HUMANOID_DFM = policy_lib.committed_dir("mit_humanoid") / "dfm"


@pytest.mark.parametrize("task, argv, says", [
    ("gaze", ["--robot", "mit_humanoid"], ("head_joints", "robots/mit_humanoid/robot.json", "locomotion")),
    ("gaze", ["--from-policy", str(HUMANOID_DFM)], ("head_joints", "locomotion")),  # the robot from the policy
    ("locomotion", ["--robot", "aibo", "--from-policy", str(HUMANOID_DFM)],
     ("--from-policy", "'mit_humanoid'", "expected 'aibo'", "--robot")),
    ("locomotion", ["--from-policy", str(HUMANOID_DFM), "--baseline", str(policy_lib.committed_dir() / "dfm")],
     ("--baseline", "'aibo'", "expected 'mit_humanoid'")),
    ("locomotion", ["--robot", "mit_humanoid", "--tiny"], ("--tiny", "aibo")),
])
def test_curriculum_refuses_what_the_robot_cannot_take(task, argv, says, tmp_path, capsys):
  with pytest.raises(SystemExit) as e:
    curriculum.main(task, ["--out", str(tmp_path / "run"), *argv])
  err = capsys.readouterr().err
  assert e.value.code == 2 and all(s in err for s in says), err
  assert "Traceback" not in err and not (tmp_path / "run").exists()


def test_the_humanoid_curriculum_takes_its_own_clips_model_and_costs():
  _, env_cfg, meta = policy_lib.load_policy(HUMANOID_DFM)
  clips, model, _, name = curriculum.inputs_for(meta, env_cfg.conditioning, robot=env_cfg.robot)
  assert env_cfg.robot == "mit_humanoid" and name == "committed:mit_humanoid/dfm"
  assert len(clips) == len(meta["clips"]) and all(c.qpos.shape[1] == 18 for c in clips)
  assert int(model.state_mean.shape[-1]) == 18
  loco = curriculum.stage2_env_config(env_cfg, "locomotion")
  costs = cfg_lib.RewardScales.for_robot(env_cfg.spec)
  assert loco.robot == "mit_humanoid" and loco.reward_scales.yaw_rate_tracking == 1.0
  assert loco.reward_scales.torque == costs.torque != cfg_lib.RewardScales().torque  # the humanoid's own cost


def test_task_metrics_cover_the_robots_joints_and_groups():
  from dfm_jax import robots  # pylint: disable=import-outside-toplevel
  from dfm_jax.experiments import task_eval  # pylint: disable=import-outside-toplevel
  rng = np.random.default_rng(0)
  for name, groups in (("mit_humanoid", {"legs", "arms"}), ("aibo", {"front_legs", "rear_legs", "head"})):
    spec = robots.load_robot(name)
    q, q_ref = rng.normal(size=(2, 2, 6, spec.num_joints))
    r = {"q": q, "yaw_rate": rng.normal(size=(2, 5)), "head": rng.normal(size=(2, 5, 2)), "fell": np.array([0, 1])}
    commands = rng.normal(size=(2, 5, 3))
    loco = task_eval._metrics("locomotion", r, q_ref, commands, 1, spec)
    assert loco["imitation_mae_rad"] == pytest.approx(np.abs(q_ref - q).mean())
    assert loco["tracking_rmse"] == pytest.approx(np.sqrt(np.mean((r["yaw_rate"][:, 1:] - commands[:, 1:, 0]) ** 2)))
    assert set(loco["by_group"]) == groups and loco["falls"] == 1
    if spec.head_joints:  # gaze leaves the commanded head out of the imitation figure
      gaze = task_eval._metrics("gaze", r, q_ref, commands, 1, spec)
      assert gaze["imitation_mae_rad"] == pytest.approx(np.abs(q_ref - q)[..., :12].mean())
