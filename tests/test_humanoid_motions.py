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
  evaluate._quality_gate(rep.load_committed(rep.committed_name("dfm", "mit_humanoid")), clips, "mit_humanoid", None)
  out = capsys.readouterr().out
  assert "motion set reconstruction MAE" in out or "--robot mit_humanoid --motions" in out
  assert set(robots.known_robots()) >= {"aibo", "mit_humanoid"}


def test_the_motion_cli_lists_exports_and_plots_the_humanoids_gaits(tmp_path, capsys):
  assert motion_cli.main(["list", "--robot", "mit_humanoid"]) == 0
  listed = capsys.readouterr().out.splitlines()[1:]
  assert [line.split()[0] for line in listed] == list(humanoid_gaits.dance_names())
  assert motion_cli.main(["export", "--robot", "mit_humanoid", "--out", str(tmp_path / "h"), "--quiet"]) == 0
  files = sorted((tmp_path / "h").glob("*.npz"))
  assert len(files) == len(humanoid_gaits.dance_names())  # one speed: the gaits span their own speeds
  clip = io.read(files[0], spec=robots.load_robot("mit_humanoid"))
  assert clip.qpos.shape[1] == 18
  assert motion_cli.main(["plot", "walk_0.6", "--robot", "mit_humanoid", "--out", str(tmp_path / "w.png")]) == 0
  assert (tmp_path / "w.png").stat().st_size > 0
  capsys.readouterr()
  assert motion_cli.main(["plot", "head_bob", "--robot", "mit_humanoid", "--out", str(tmp_path / "x.png")]) == 2
  err = capsys.readouterr().err  # aibo's dances are not the humanoid's
  assert "not a dance of robot 'mit_humanoid'" in err and "list --robot mit_humanoid" in err
  assert not (tmp_path / "x.png").exists()


def test_retarget_maps_a_skeleton_onto_the_humanoids_joints(tmp_path, capsys):
  spec = robots.load_robot("mit_humanoid")
  knee = 0.6 + 0.3 * np.sin(np.linspace(0, 2 * np.pi, 200))  # a knee angle channel, rad, 100 Hz
  np.savez(tmp_path / "src.npz", knee=knee, fps=np.array(100.0))
  (tmp_path / "map.json").write_text(json.dumps({"joints": {"left_knee": {"source": "knee"}}}))
  argv = ["retarget", str(tmp_path / "src.npz"), "--map", str(tmp_path / "map.json"), "--robot", "mit_humanoid"]
  assert motion_cli.main(argv + ["--out", str(tmp_path / "out.npz")]) == 0
  clip = io.read(tmp_path / "out.npz", spec=spec)
  k = spec.joint_index("left_knee")
  np.testing.assert_allclose(clip.qpos[:, k], knee, atol=1e-6)
  others = [j for j in range(spec.num_joints) if j != k]
  np.testing.assert_allclose(clip.qpos[:, others], np.tile(spec.home_qpos[others], (200, 1)), atol=1e-6)
  (tmp_path / "map.json").write_text(json.dumps({"joints": {"FL_knee": {"source": "knee"}}}))  # an aibo joint
  capsys.readouterr()
  assert motion_cli.main(argv + ["--out", str(tmp_path / "bad.npz")]) == 2
  assert "joints.FL_knee" in capsys.readouterr().err and not (tmp_path / "bad.npz").exists()
