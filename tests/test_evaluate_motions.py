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


def test_a_run_on_its_own_set_beside_the_library_is_reported_per_group(tmp_path):
  """train_dance --motions ... --include-library evaluates both at the end: each group's MAE and falls, the set's
  clips one by one, and the library's speeds without the set's own playback factors."""
  n, frames = 3, 6
  q_ref = np.zeros((n, frames, 14))
  q_sim = np.zeros((n, frames, 14))
  q_sim[0], q_sim[1], q_sim[2] = 0.1, 0.3, 0.2
  clips = [_Clip("gallop"), _Clip("head_bob"), _Clip("side_sway")]
  clips[0].speed = 0.276  # check --fix-speed's factor
  result = {"clips": clips, "q_ref": q_ref, "q_sim": q_sim, "q_star": q_ref, "fell": np.array([True, False, False]),
            "groups": [evaluate.OWN, evaluate.LIBRARY, evaluate.LIBRARY], "robot": "aibo"}
  summary = evaluate.write_report(tmp_path, {"dfm": result})
  assert summary["mae_rad_by_group"]["dfm"] == pytest.approx({evaluate.OWN: 0.1, evaluate.LIBRARY: 0.25})
  assert summary["falls_by_group"]["dfm"] == {evaluate.OWN: 1, evaluate.LIBRARY: 0}
  text = (tmp_path / "mae.md").read_text()
  assert "| gallop | 0.1000 |" in text and f"| {evaluate.LIBRARY} | 0.2500 |" in text
  assert "| 1 | 0.2500 |" in text and "0.276" not in text
  rows, _ = evaluate.mae_tables({"dfm": result})
  assert [r["group"] for r in rows] == result["groups"]


def test_a_selection_of_the_set_keeps_each_clips_group():
  """end_of_run on CPU evaluates the first 2 clips, the figure's dance first: each keeps its own label."""
  clips = [_Clip(n) for n in ("gallop", "walk", "rear_leg_alternate", "head_bob")]
  groups = [evaluate.OWN, evaluate.OWN, evaluate.LIBRARY, evaluate.LIBRARY]
  picked, _, _ = evaluate._inputs({"representation": "", "clips": ["x"]}, 2, motions=clips)
  assert [c.name for c in picked] == ["rear_leg_alternate", "gallop"]
  assert evaluate.selected_groups(clips, groups, picked) == [evaluate.LIBRARY, evaluate.OWN]
  assert evaluate.selected_groups(clips, None, picked) == [evaluate.OWN, evaluate.OWN]


def test_each_groups_line_is_printed():
  lines = []
  summary = {"mae_rad_by_group": {"dfm": {evaluate.OWN: 0.07, evaluate.LIBRARY: 0.05}},
             "falls_by_group": {"dfm": {evaluate.OWN: 1, evaluate.LIBRARY: 0}}}
  evaluate.print_groups(summary, "dfm", lines.append)
  assert lines == [f"  {evaluate.OWN}: tracking MAE 0.0700 rad, falls 1",
                   f"  {evaluate.LIBRARY}: tracking MAE 0.0500 rad, falls 0"]
  evaluate.print_groups({"mae_rad": {"dfm": 0.05}}, "dfm", lines.append)
  assert len(lines) == 2
