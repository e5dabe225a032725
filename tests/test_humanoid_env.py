"""The env takes its robot from DanceEnvConfig.robot: the humanoid's env builds from its spec, resets and steps."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from dfm_jax import policy_io, readers, robot, robots
from dfm_jax import representation as rep
from dfm_jax.learning import env as env_lib
from dfm_jax.learning import reference
from dfm_jax.learning import policy as policy_lib
from dfm_jax.learning.config import DanceEnvConfig, NetworkConfig, RewardScales
from dfm_jax.motion import humanoid_gaits


def test_config_follows_the_robot():
  aibo = DanceEnvConfig()
  assert (aibo.robot, aibo.ctrl_dt, aibo.sim_dt, aibo.scene_xml) == ("aibo", robot.CTRL_DT, robot.SIM_DT,
                                                                     str(robot.SCENE_XML))
  spec = robots.load_robot("mit_humanoid")
  humanoid = aibo.replace(robot="mit_humanoid")
  assert (humanoid.sim_dt, humanoid.n_substeps, humanoid.scene_xml) == (spec.sim_dt, 2, str(spec.scene))
  assert DanceEnvConfig.from_json(humanoid.to_json()) == humanoid
  np.testing.assert_array_equal(humanoid.joint_action_scale, np.full(18, 0.25, np.float32))  # no head joints.
  with pytest.raises(ValueError, match="robot 'aibo'.s scene"):
    DanceEnvConfig(robot="mit_humanoid", scene_xml=str(robot.SCENE_XML))
  with pytest.raises(robots.RobotSpecError, match="no robot 'spot'"):
    DanceEnvConfig(robot="spot")


def test_humanoid_env_resets_and_steps():
  spec = robots.load_robot("mit_humanoid")
  clips = [humanoid_gaits.build_clip(n) for n in ("walk_in_place", "walk_0.4")]
  config = DanceEnvConfig(robot="mit_humanoid", episode_length=5)
  model = rep.init_model(rep.PAEConfig(window=16, hidden=(8,), state_dim=spec.num_joints), jax.random.key(0))
  env = env_lib.DanceEnv(config, reference.build_reference_table(clips, config, model=model))
  assert env.action_size == 18 and env.observation_size == policy_io.observation_size("dfm", 8, spec=spec)
  assert env.observation_size == 3 * 18 + 2 + 3 + 5 * 8
  state = jax.jit(env.reset)(jax.random.key(1))
  step = jax.jit(env.step)
  for _ in range(3):
    state = step(state, jnp.zeros(env.action_size))
  assert state.obs.shape == (env.observation_size,) and np.all(np.isfinite(state.obs))
  assert np.isfinite(float(state.reward)) and float(state.done) == 0.0  # the PD servos hold the reference pose.
  with pytest.raises(ValueError, match="needs head joints"):
    env_lib.DanceEnv(config.replace(task="gaze"), env.table)


def test_train_dance_and_evaluate_take_the_robot(tmp_path, capsys, monkeypatch):
  from dfm_jax.experiments import evaluate, train_dance  # pylint: disable=import-outside-toplevel
  env_cfg, _ = train_dance.configs("deepmimic", "cpu", None, "mit_humanoid")
  assert env_cfg.robot == "mit_humanoid" and env_cfg.scene_xml == str(robots.load_robot("mit_humanoid").scene)
  # FLD's humanoid costs, not Table III's (a 24 kg biped's torque cost would clip every step's reward to 0).
  assert (env_cfg.reward_scales.torque, env_cfg.reward_scales.self_collision) == (-1e-5, -1.0)
  assert train_dance.configs("deepmimic", "cpu", None)[0].reward_scales == RewardScales()
  clips, model, _, _ = train_dance.load_inputs("deepmimic", "cpu", "mit_humanoid")
  assert len(clips) == 10 and model is None and {c.qpos.shape for c in clips} == {(600, 18)}
  labels = [f"{c.name}@{c.speed:g}" for c in clips[:2]]
  inputs = evaluate._inputs  # pylint: disable=protected-access
  again, _, _ = inputs({"clips": labels}, None, trained_clips=True, robot="mit_humanoid")
  np.testing.assert_array_equal(again[1].qpos, clips[1].qpos)
  _, model, _, name = train_dance.load_inputs("dfm", "cpu", "mit_humanoid")  # the humanoid's committed PAE
  assert model.config.state_dim == 18 and name == "committed:mit_humanoid/dfm"
  _, again, _ = inputs({"clips": labels, "representation": name}, None, trained_clips=True, robot="mit_humanoid")
  assert again.config == model.config  # evaluate finds the model a policy names.
  for argv, message in [(["--robot", "mit_humanoid", "--conditioning", "fld", "--models-dir", str(tmp_path)],
                         "no PAE model at"),
                        (["--robot", "mit_humanoid", "--tiny", "--conditioning", "deepmimic"], "synthetic clips"),
                        (["--robot", "mit_humanoid", "--models-dir", str(tmp_path / "nowhere")], "no PAE model at")]:
    with pytest.raises(SystemExit):
      train_dance.main(["--out", str(tmp_path / "run"), *argv])
    assert message in capsys.readouterr().err
  from dfm_jax.representation import checkpoint  # pylint: disable=import-outside-toplevel
  monkeypatch.setattr(checkpoint, "committed_dir", lambda robot: tmp_path / "none" / robot)
  with pytest.raises(SystemExit):
    train_dance.main(["--out", str(tmp_path / "run"), "--robot", "mit_humanoid"])
  assert "no committed PAE at" in capsys.readouterr().err
  assert not (tmp_path / "run").exists()
  from dfm_jax.learning import policy as policy_lib  # pylint: disable=import-outside-toplevel
  monkeypatch.setattr(policy_lib, "committed_dir", lambda robot: tmp_path / "none" / robot)
  with pytest.raises(SystemExit):
    evaluate.main(["--robot", "mit_humanoid", "--out", str(tmp_path / "eval")])
  assert "no committed policies under" in capsys.readouterr().err


def test_a_saved_humanoid_policy_loads_with_its_18_actions(tmp_path):
  config = DanceEnvConfig(robot="mit_humanoid", conditioning="deepmimic")
  size = policy_io.observation_size("deepmimic", 8, spec=config.spec)
  network = NetworkConfig(hidden=(8,))
  nets = policy_lib.network_factory(network.hidden)(size, 18)
  from brax.training.acme import running_statistics  # pylint: disable=import-outside-toplevel
  params = (running_statistics.init_state(jax.ShapeDtypeStruct((size,), jnp.float32)),
            nets.policy_network.init(jax.random.key(0)), nets.value_network.init(jax.random.key(1)))
  folder = policy_lib.save_policy(tmp_path / "ckpt", 7, params, config, size, 18, True, {"robot": "mit_humanoid"},
                                  network)
  policy, loaded, meta = policy_lib.load_policy(folder)
  action, _ = policy(jnp.zeros(size), jax.random.key(2))
  assert action.shape == (18,) and loaded.robot == "mit_humanoid" and meta["step"] == 7
  network_file = folder / "ppo_network_config.json"  # as a humanoid folder saved with aibo's 14 actions read
  network_file.write_text(network_file.read_text().replace('"action_size": 18', '"action_size": 14'))
  with pytest.raises(readers.FileFormatError, match=r"ppo_network_config.json: field 'action_size': found 14; "
                                                    r"expected 18, the joints of robot 'mit_humanoid'"):
    policy_lib.load_policy(folder)


@pytest.mark.slow
def test_the_humanoid_trains_with_the_dogs_command_at_a_cpu_size(tmp_path):
  """`train_dance --robot mit_humanoid` on CPU (its 10-gait configuration, cut to a few iterations of 8 envs) with a
  user's motion set beside the library: the run completes and its policy loads for the humanoid, with its 18 joints,
  its own reward costs and the user's clips (of other lengths than the library's)."""
  import json  # pylint: disable=import-outside-toplevel
  from dfm_jax.experiments import train_dance  # pylint: disable=import-outside-toplevel
  from test_humanoid_motions import humanoid_user_folder  # pylint: disable=import-outside-toplevel
  out, motions = tmp_path / "run", humanoid_user_folder(tmp_path / "motions")
  assert train_dance.main(["--out", str(out), "--robot", "mit_humanoid", "--conditioning", "deepmimic", "--no-eval",
                           "--motions", str(motions), "--csv-fps", "100", "--include-library",
                           "--num-timesteps", "480", "--set", "ppo.num_envs=8", "ppo.batch_size=4",
                           "ppo.num_minibatches=2", "ppo.unroll_length=10", "ppo.num_updates_per_batch=1",
                           "ppo.num_evals=2", "env.episode_length=20", "network.hidden=16,16"]) == 0
  summary = json.loads((out / "summary.json").read_text())
  assert summary["complete"] and summary["env_steps"] >= 480 and np.isfinite(summary["imitation_reward"]), summary
  policy, cfg, meta = policy_lib.load_policy(out / "policy")
  # The table's rows: each of the 2 user clips 5 times beside the 10 library gaits, so half the episodes are theirs.
  assert cfg.robot == "mit_humanoid" and cfg.reward_scales.torque == -1e-5 and len(meta["clips"]) == 2 * 5 + 10
  assert [c.partition("@")[0] for c in meta["clips"][:10]] == ["jog_start", "my_walk"] * 5
  action, _ = policy(jnp.zeros(policy_io.observation_size("deepmimic", 8, spec=cfg.spec)), jax.random.key(0))
  assert action.shape == (18,)
