"""Ending and re-running runs without training: a finished folder is left as it was, a larger total trains on, and the
CLI's defaults (--clips names dances, --out a fresh folder). The end of a real tiny run (its evaluation and GIF, and
re-running it) is tested on test_train_dance.py's run, which trains once for all of these."""

import json
import re
import types

import pytest
import folder_state

from dfm_jax import robots
from dfm_jax.experiments import train_dance
from dfm_jax.learning import train as train_lib

ARGS = ["--tiny", "--conditioning", "deepmimic"]


def test_clips_name_dances_and_a_count_takes_the_first_dances():
  from dfm_jax.experiments import evaluate  # pylint: disable=import-outside-toplevel
  figure_dance = robots.load_robot("aibo").figures.dance
  clips = [types.SimpleNamespace(name=n, speed=s) for n in ("head_bob", figure_dance, "side_sway") for s in (0.5, 1.0)]
  assert {c.name for c in evaluate.select_clips(clips, 2)} == {figure_dance, "head_bob"}
  assert len(evaluate.select_clips(clips, 2)) == 4  # Every speed of each dance.
  chosen = evaluate.select_clips(clips, ["side_sway"], [1.0])
  assert [(c.name, c.speed) for c in chosen] == [("side_sway", 1.0)]
  with pytest.raises(ValueError, match="--clips: unknown dances \\['nope'\\]"):
    evaluate.select_clips(clips, ["nope"])
  with pytest.raises(ValueError, match="--speeds"):
    evaluate.select_clips(clips, None, [2.0])


def test_default_out_is_a_fresh_timestamped_run_folder():
  from dfm_jax.experiments import cli  # pylint: disable=import-outside-toplevel
  out = cli.default_out("train_dance")
  assert out.parent == cli.RUNS_DIR and re.fullmatch(r"train_dance-\d{8}T\d{6}Z", out.name)


def test_raw_reward_terms_are_named_raw_in_the_metrics():
  assert train_lib.logged_name("episode/reward/joint_acceleration") == "episode/reward/raw/joint_acceleration"
  assert train_lib.logged_name("eval/episode_reward/joint_pos_imitation") == \
      "eval/episode_reward/raw/joint_pos_imitation"
  assert train_lib.logged_name("episode/sum_reward") == "episode/sum_reward"  # Scaled: the PPO reward.
  assert train_lib.logged_name("eval/episode_reward") == "eval/episode_reward"


def test_rerunning_a_finished_folder_changes_nothing_without_compiling(tmp_path, capsys):
  """Re-running a finished run (as test_train_dance.py checks on its real run) on a finished folder written here (config as train_dance writes it, a complete summary
  and its evaluation), so that it runs in seconds: train_dance returns before building the env."""
  env, ppo = train_dance.configs("deepmimic", "tiny", None)
  env, _ = train_lib.check_config(env, ppo)  # The config as train() saves it (physics and reset pool resolved).
  clips, _, _, _ = train_dance.load_inputs("deepmimic", "tiny")
  from dfm_jax.motion import library  # pylint: disable=import-outside-toplevel
  config = train_lib._run_config(env, ppo, train_dance.network_config("tiny"),  # pylint: disable=protected-access
                                 [library.clip_label(c) for c in clips], "")
  train_lib._prepare_run_dir(tmp_path, config)  # pylint: disable=protected-access
  plan = train_lib.plan_epochs(ppo)
  (tmp_path / "summary.json").write_text(json.dumps({"env_steps": plan.total_steps, "complete": True,
                                                     "imitation_reward": 0.8}))
  (tmp_path / "eval").mkdir()
  (tmp_path / "eval" / "summary.json").write_text(json.dumps({"mae_rad": {"deepmimic": 0.05}, "falls": {
      "deepmimic": 0}, "num_clips": {"deepmimic": 2}, "gifs": []}))
  before = folder_state.snapshot(tmp_path)
  assert train_dance.main(["--out", str(tmp_path), *ARGS]) == 0
  printed = capsys.readouterr().out
  assert "already finished" in printed and "tracking MAE 0.0500 rad" in printed
  assert folder_state.snapshot(tmp_path) == before


def test_rerunning_a_finished_curriculum_changes_nothing(tmp_path, capsys):
  from dfm_jax.experiments import curriculum  # pylint: disable=import-outside-toplevel
  (tmp_path / "2_gaze").mkdir()
  (tmp_path / "2_gaze" / "summary.json").write_text(json.dumps({"env_steps": 12_800, "complete": True}))
  (tmp_path / "summary.json").write_text(json.dumps({"head_angle_rmse_rad": 0.12, "imitation_mae_rad": 0.07}))
  before = folder_state.snapshot(tmp_path)
  assert curriculum.main("gaze", ["--out", str(tmp_path), "--tiny"]) == 0
  printed = capsys.readouterr().out
  assert "already finished" in printed and "head_angle_rmse_rad 0.120 rad" in printed
  assert folder_state.snapshot(tmp_path) == before


def test_more_steps_asked_of_a_run_folder_train_it_on(tmp_path):
  """A larger ppo.num_timesteps and nothing else changed: the folder's config takes the new total (training goes on
  from the last checkpoint); a total it has already trained leaves the folder as it is; any other change is refused."""
  env, ppo = train_dance.configs("deepmimic", "tiny", None)
  env, _ = train_lib.check_config(env, ppo)
  run_config = train_lib._run_config  # pylint: disable=protected-access
  config = lambda p: run_config(env, p, train_dance.network_config("tiny"), ["a@1"], "")
  prepare = train_lib._prepare_run_dir  # pylint: disable=protected-access
  assert prepare(tmp_path, config(ppo)) == 0
  saved = lambda: json.loads((tmp_path / "config.json").read_text())
  more = ppo.replace(num_timesteps=2 * ppo.num_timesteps)
  assert prepare(tmp_path, config(more)) == 0 and saved() == config(more)
  assert prepare(tmp_path, config(ppo)) == 0 and saved() == config(ppo)  # Fewer: nothing trained yet, so it is taken.
  with pytest.raises(train_lib.ConfigError, match="ppo.num_timesteps alone may grow"):
    prepare(tmp_path, config(more.replace(learning_rate=1e-4)))
  assert saved() == config(ppo)


def test_a_resumed_run_keeps_the_step_where_imitation_first_passed_the_gate():
  rows = [{"step": 10, "wall_s": 5.0, "imitation_per_step": 0.95}, {"step": 20, "wall_s": 9.0,
                                                                     "imitation_per_step": 0.97}]
  earlier = {"steps_to_imitation_0.9": 4, "time_to_imitation_0.9_s": 3.0}
  assert train_lib.goal_crossing(rows, earlier) == (4, 3.0)  # Crossed in an earlier session.
  assert train_lib.goal_crossing(rows, {"steps_to_imitation_0.9": None}) == (10, 5.0)  # Crossed in this one.
  assert train_lib.goal_crossing([{"step": 10, "wall_s": 5.0, "imitation_per_step": 0.5}], None) == (None, None)


def test_a_finished_run_continued_and_stopped_short_keeps_its_complete_summary(tmp_path):
  from dfm_jax.learning import policy as policy_lib  # pylint: disable=import-outside-toplevel

  def checkpoint(step):
    folder = tmp_path / "checkpoints" / f"{step:012d}"
    folder.mkdir(parents=True)
    (folder / policy_lib.META_FILE).write_text(json.dumps({"step": step}))

  def finish(offset, total):
    logger = types.SimpleNamespace(rows=[{"step": offset + 1, "wall_s": 1.0, "imitation_per_step": 0.95,
                                          "episode_length": 20.0}], initial_eval=None)
    env_cfg = types.SimpleNamespace(conditioning="deepmimic")
    return train_lib._finish(tmp_path, logger, offset, 0.0, env_cfg, lambda *a: None,
                             types.SimpleNamespace(total_steps=total), "", {})

  checkpoint(50)
  first = finish(0, 50)  # The run as first planned: complete.
  assert first["complete"] and json.loads((tmp_path / "policy" / policy_lib.META_FILE).read_text())["step"] == 50
  before = folder_state.snapshot(tmp_path / "policy") | {"summary": (tmp_path / "summary.json").read_bytes()}
  checkpoint(100)
  partial = finish(50, 200)  # Asked for 200 steps, stopped (time limit) at 100.
  assert not partial["complete"] and partial["env_steps"] == 100
  assert folder_state.snapshot(tmp_path / "policy") | {"summary": (tmp_path / "summary.json").read_bytes()} == before
  saved = json.loads((tmp_path / train_lib.IN_PROGRESS_SUMMARY).read_text())
  assert saved["env_steps"] == 100 and saved["policy"].endswith("000000000100")
  checkpoint(200)
  done = finish(100, 200)  # The larger plan completed: it replaces the summary and the policy.
  assert done["complete"] and json.loads((tmp_path / "summary.json").read_text())["env_steps"] == 200
  assert json.loads((tmp_path / "policy" / policy_lib.META_FILE).read_text())["step"] == 200
  assert not (tmp_path / train_lib.IN_PROGRESS_SUMMARY).exists()
