"""A user's motion set for the humanoid: its clips import against its joints (a clip of the other robot is refused,
naming the --robot to pass), `check --robot`, and `encode --robot mit_humanoid --motions`. `train_dance --robot
mit_humanoid --motions` is trained in tests/test_humanoid_env.py."""

import json

import numpy as np
import pytest

from dfm_jax import robots
from dfm_jax.experiments import encode
from dfm_jax.motion import MotionError, humanoid_gaits, io, library, motion_set
from dfm_jax.motion import __main__ as motion_cli


def humanoid_user_folder(root):
  """Two motions the library does not hold: a 0.5 m/s walk of 0.9 s strides (a 1.8 s loop, .npz) and the first
  2.3 s of a 1.1 m/s jog, not looping (.csv at 100 Hz)."""
  spec = robots.load_robot("mit_humanoid")
  root.mkdir(parents=True, exist_ok=True)
  walk = humanoid_gaits.generate(spec, humanoid_gaits.Gait("my_walk", 0.5, 0.0, 0.0, 0.9, duty=0.62), strides=2)
  io.save_npz(walk.to_motion_clip(), root / "my_walk.npz")
  jog = humanoid_gaits.generate(spec, humanoid_gaits.Gait("my_jog", 1.1, 0.0, 0.0, 0.6, duty=0.4, step_height=0.09,
                                                          trunk_height=0.62), strides=4).to_motion_clip()
  io.save_csv(jog.replace(qpos=jog.qpos[:230], qvel=jog.qvel[:230], loop=False), root / "jog_start.csv")
  return root


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
  return humanoid_user_folder(tmp_path_factory.mktemp("humanoid_motions"))


def test_a_humanoid_set_loads_against_its_joints_and_library(folder):
  clips = motion_set.load_motion_set(folder, csv_fps=100.0, robot="mit_humanoid", include_library=True)
  assert [c.name for c in clips[:2]] == ["jog_start", "my_walk"] and len(clips) == 2 + 42
  assert all(c.robot.name == "mit_humanoid" and c.qpos.shape[1] == 18 for c in clips)
  assert clips[1].loop and not clips[0].loop and clips[0].num_frames == 230


def test_a_clip_of_the_other_robot_names_the_robot_to_pass(folder, tmp_path):
  with pytest.raises(MotionError, match=r"my_walk.npz: field 'joint_names'.*pass --robot mit_humanoid"):
    motion_set.load_motion_set(folder / "my_walk.npz")
  io.save_npz(library.build_clip("side_sway"), tmp_path / "sway.npz")
  with pytest.raises(MotionError, match=r"sway.npz: field 'joint_names'.*pass --robot aibo"):
    motion_set.load_motion_set(tmp_path / "sway.npz", robot="mit_humanoid")


def test_check_takes_the_robot(folder, capsys):
  assert motion_cli.main(["check", "--robot", "mit_humanoid", str(folder / "my_walk.npz")]) == 0
  assert "my_walk.npz: OK" in capsys.readouterr().out
  assert motion_cli.main(["check", str(folder / "my_walk.npz")]) == 1
  assert "pass --robot mit_humanoid" in capsys.readouterr().out


def test_encode_scores_a_humanoid_set_with_its_committed_models(folder, tmp_path, capsys):
  summary = encode.main(["--out", str(tmp_path / "run"), "--robot", "mit_humanoid", "--motions", str(folder),
                         "--csv-fps", "100", "--eval-only", "--no-progress"])
  assert summary["robot"] == "mit_humanoid" and summary["num_clips_evaluated"] == 2
  gate = json.loads((tmp_path / "run" / "summary.json").read_text())["motion_set_gate"]
  assert 0 < gate["baseline_dfm_mae_rad"] < 0.05 and np.isfinite(summary["dfm_recon_mae_rad"])
  assert "jog_start: DFM" in capsys.readouterr().out


def test_a_clip_too_short_for_fld_is_refused_before_the_run_folder(folder, tmp_path, capsys):
  jog = io.load(folder / "jog_start.csv", fps=100.0, spec=robots.load_robot("mit_humanoid"))
  io.save_npz(jog.replace(qpos=jog.qpos[:100], qvel=jog.qvel[:100]), tmp_path / "set" / "short.npz")
  with pytest.raises(SystemExit) as e:
    encode.main(["--out", str(tmp_path / "run"), "--robot", "mit_humanoid", "--motions", str(tmp_path / "set"),
                 "--finetune", "--iterations", "2", "--no-progress"])
  err = capsys.readouterr().err
  assert e.value.code == 2 and "FLD model: clips 'short' (100 frames)" in err and "at least 101 frames" in err
  assert not (tmp_path / "run").exists()
  # Fine-tuning keeps the loaded model's N (100): fewer forecast steps asked for do not let the clip through.
  with pytest.raises(SystemExit):
    encode.main(["--out", str(tmp_path / "run"), "--robot", "mit_humanoid", "--motions", str(tmp_path / "set"),
                 "--finetune", "--fld-forecast-steps", "10", "--iterations", "2", "--no-progress"])
  assert "N=100 forecast steps" in capsys.readouterr().err and not (tmp_path / "run").exists()


def test_evaluate_gates_a_humanoid_set_against_the_humanoid_library(folder, capsys):
  from dfm_jax import representation as rep  # pylint: disable=import-outside-toplevel
  from dfm_jax.experiments import evaluate  # pylint: disable=import-outside-toplevel
  clips = motion_set.load_motion_set(folder, csv_fps=100.0, robot="mit_humanoid")
  evaluate._quality_gate(rep.load_committed(rep.committed_name("dfm", "mit_humanoid")), clips, "mit_humanoid")
  out = capsys.readouterr().out
  assert "motion set reconstruction MAE" in out or "--robot mit_humanoid --motions" in out
  assert set(robots.known_robots()) >= {"aibo", "mit_humanoid"}
