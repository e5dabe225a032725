"""evaluate --motions without a rollout: the masked per-clip MAE and the flag and file refusals."""

import numpy as np
import pytest

from dfm_jax.experiments import evaluate


class _Clip:
  def __init__(self, name):
    self.name, self.speed = name, 1.0


def test_mae_counts_each_clips_own_frames_only():
  q_ref = np.zeros((2, 6, 14))
  q_sim = np.zeros((2, 6, 14))
  q_sim[0, :4] = 0.1  # clip 0 is 4 frames long: its 2 padded frames are far off and must not count.
  q_sim[0, 4:] = 5.0
  q_sim[1] = 0.2
  mask = np.array([[1, 1, 1, 1, 0, 0], [1] * 6], bool)
  result = {"clips": [_Clip("short"), _Clip("long")], "q_ref": q_ref, "q_sim": q_sim, "mask": mask,
            "fell": np.array([False, False])}
  rows, overall = evaluate.mae_tables({"p": result})
  assert [r["mae_rad"] for r in rows] == pytest.approx([0.1, 0.2]) and overall["p"] == pytest.approx(0.15)
  del result["mask"]  # equal-length sets: every frame counts, as before.
  rows, _ = evaluate.mae_tables({"p": result})
  assert rows[0]["mae_rad"] == pytest.approx((4 * 0.1 + 2 * 5.0) / 6)


def test_motion_flags_and_bad_sets_are_refused(tmp_path, capsys):
  with pytest.raises(SystemExit) as e:
    evaluate.main(["--extend", "hold", "--out", str(tmp_path / "o")])
  assert e.value.code == 2 and "only with --motions" in capsys.readouterr().err
  with pytest.raises(SystemExit) as e:
    evaluate.main(["--motions", str(tmp_path), "--clips", "3", "--out", str(tmp_path / "o")])
  assert e.value.code == 2
  (tmp_path / "set").mkdir()
  with pytest.raises(SystemExit) as e:
    evaluate.main(["--motions", str(tmp_path / "set"), "--out", str(tmp_path / "o")])
  assert e.value.code == 2
  assert "set: field 'folder': found no .npz or .csv files" in capsys.readouterr().err
  assert not (tmp_path / "o").exists()


def test_a_policy_trained_with_switches_is_evaluated_on_whole_clips():
  """Table IV plays each clip whole: a policy trained with dance switches, tempo changes, noise and Warp physics is
  evaluated without any of them (its env would otherwise need a live reference that evaluation does not build)."""
  from dfm_jax.learning.config import DanceEnvConfig
  trained = DanceEnvConfig(switch_rate_hz=0.5, tempo_change_rate_hz=0.3, noise_level=1.0, physics_impl="warp")
  cfg = evaluate.evaluation_config(trained, 600)
  assert not cfg.live_reference and cfg.noise_level == 0.0 and cfg.physics_impl == "jax"
  assert cfg.episode_length == 599 and cfg.conditioning == trained.conditioning
