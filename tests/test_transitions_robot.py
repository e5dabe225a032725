"""`transitions --robot mit_humanoid`: the humanoid's committed PAE and policies, its left leg measured (it has no
head), and a policy of the other robot refused before anything is written."""

import json

import numpy as np
import pytest

from dfm_jax import robots
from dfm_jax.experiments import transitions as tr
from dfm_jax.learning import policy as policy_lib
from dfm_jax.motion import humanoid_gaits

GAITS = ("walk_0.6", "jog_1.2", "side_left_0.2")  # A few of the 42: the reference table encodes each gait once.


def test_measured_joints_follow_the_robot():
  aibo, humanoid = robots.load_robot("aibo"), robots.load_robot("mit_humanoid")
  assert aibo.figures.transition.joints == aibo.head_joints and aibo.figures.transition.group == "head"
  assert not humanoid.head_joints and humanoid.figures.transition.joints == ("left_hip_pitch", "left_knee")
  assert tr.measured_indices("mit_humanoid") == (humanoid.joint_index("left_hip_pitch"),
                                                 humanoid.joint_index("left_knee"))
  qd = np.zeros((1, 20, humanoid.num_joints))
  qd[0, 10, humanoid.joint_index("left_knee")] = 3.0
  m = tr.window_metrics(qd, humanoid.ctrl_dt, np.array([5]), 10, "mit_humanoid")
  assert m["velocity_peak_left_knee"][0] == m["velocity_peak_left_leg"][0] == m["velocity_peak_all"][0] == 3.0
  assert m["velocity_peak_left_hip_pitch"][0] == 0.0 and not any("head" in k for k in m)


def test_harder_plays_the_humanoids_gaits_through_its_live_reference():
  """--harder's pieces on the humanoid: its gaits' looping tracks, the live reference sampling them (18 joints, its
  limits, its frame rate) as motion.processing.sample does, and aibo's tracks refused with the robot named."""
  import jax.numpy as jnp  # pylint: disable=import-outside-toplevel
  from dfm_jax import representation as rep  # pylint: disable=import-outside-toplevel
  from dfm_jax.inference import bundle  # pylint: disable=import-outside-toplevel
  from dfm_jax.learning import live_reference  # pylint: disable=import-outside-toplevel
  from dfm_jax.motion.processing import sample  # pylint: disable=import-outside-toplevel
  spec = robots.load_robot("mit_humanoid")
  model = rep.load_committed(rep.committed_name("dfm", "mit_humanoid"))
  tracks = bundle.dance_tracks(GAITS, "mit_humanoid")
  live = live_reference.from_tracks(model, tracks, "mit_humanoid")
  assert live.qpos.shape[-1] == 18 and live.fps == spec.motion_fps and all(t.loop for t in tracks)
  clip = humanoid_gaits.build_clip(GAITS[1], 1.0, None)
  taus = np.array([-0.3, 0.0, 0.237, clip.duration_s + 0.5])
  q, v = live_reference.sample_pose(live, jnp.int32(1), jnp.asarray(taus, jnp.float32))
  q_np, v_np = sample(clip, taus)
  np.testing.assert_allclose(np.asarray(q), np.clip(q_np, spec.joint_lower, spec.joint_upper), atol=1e-4)
  np.testing.assert_allclose(np.asarray(v), v_np, rtol=1e-3, atol=1e-3)
  scen = tr.harder_scenarios(tracks, 6, 0, 150, spec.ctrl_dt, spec.motion_fps)
  assert [s["a"] for s in scen if s["kind"] == "switch"] == [0, 1, 2, 0, 1, 2] and len(scen) == 6 + 2 * 3
  cycles = [len(t.qpos) / spec.motion_fps for t in tracks]  # a switch lands inside its source gait's cycle
  assert all(0.0 <= s["switch_tau_a"] < cycles[s["a"]] for s in scen if s["kind"] == "switch")
  with pytest.raises(ValueError, match="robot 'mit_humanoid'"):
    live_reference.from_tracks(model, bundle.dance_tracks(("head_bob",)), "mit_humanoid")


@pytest.mark.parametrize("robot, flag, folder", [
    ("mit_humanoid", "--policy", policy_lib.committed_dir("aibo") / "dfm"),
    ("mit_humanoid", "--deepmimic-policy", policy_lib.committed_dir("aibo") / "deepmimic"),
    ("aibo", "--policy", policy_lib.committed_dir("mit_humanoid") / "dfm")])
def test_a_policy_of_the_other_robot_is_refused(tmp_path, capsys, robot, flag, folder):
  other = "aibo" if robot == "mit_humanoid" else "mit_humanoid"
  with pytest.raises(SystemExit) as exit_info:
    tr.main(["--robot", robot, flag, str(folder), "--out", str(tmp_path / "o")])
  assert exit_info.value.code == 2
  err = capsys.readouterr().err.strip().splitlines()[-1]  # argparse: the usage, then one line
  assert f": error: {flag} {folder}: trained for robot '{other}'; expected '{robot}' (--robot)" in err
  assert f"--robot {other}" in err and f"train_dance --robot {robot}" in err and "Traceback" not in err
  assert not (tmp_path / "o").exists()


@pytest.mark.slow
def test_humanoid_runs_on_its_committed_policies(tmp_path, monkeypatch, capsys):
  monkeypatch.setattr(humanoid_gaits, "dance_names", lambda: GAITS)
  out = tmp_path / "tr"
  policy = policy_lib.committed_dir("mit_humanoid") / "dfm"  # a --policy folder, as a user passes their own
  assert tr.main(["--robot", "mit_humanoid", "--out", str(out), "--pairs", "2", "--switch-range", "0.3", "0.4",
                  "--seconds-after", "0.5", "--policy", str(policy)]) == 0
  s = json.loads((out / "summary.json").read_text())
  assert s["robot"] == "mit_humanoid" and s["measured_joints"] == ["left_hip_pitch", "left_knee"]
  assert "peak_head_velocity" not in s and not s["tiny_untrained"] and s["note"] == ""
  conditions = ("latent_interpolation", "hard_switch", "deepmimic_hard_switch")  # DeepMimic: the committed one
  for cond in conditions:
    assert np.isfinite(s["peak_left_leg_velocity"][cond]) and s["falls"][cond] in (0, 1, 2)
    assert np.isfinite(s["physics"][cond]["jerk_rms_left_knee"])
  assert {p["a"] for p in s["pairs"]} | {p["b"] for p in s["pairs"]} <= set(GAITS)
  assert s["sources"]["pae"].endswith("mit_humanoid/dfm") and s["sources"]["policy"] == str(policy)
  config = json.loads((out / "config.json").read_text())
  assert config["robot"] == config["env"]["robot"] == config["deepmimic_env"]["robot"] == "mit_humanoid"
  assert (out / "fig7_transition.png").stat().st_size > 0
  assert (out / "per_pair.csv").read_text().count("\n") == 1 + len(conditions) * 2
  printed = capsys.readouterr().out
  assert '"peak_left_leg_velocity_rad_s"' in printed and '"left_knee"' in printed
