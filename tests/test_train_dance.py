"""train_dance --tiny end to end on CPU (`tiny_train_run`): a run killed after one epoch resumes at its
checkpoint and ends at the planned total; brax's PPO learns the tiny task; the exported policy loads without training
code and rolls out in evaluate. (Every test of that run lives in this file: with `make test`'s workers, each taking
whole files, the run is then trained once, not once per worker.)

The task (train_dance.TINY_TASK_OFFSET): hold knees +0.2 rad and head +0.3 rad off the home pose, with small sines
on top, from the home-pose action base, so the untrained policy (mean action ~0) is measurably off. brax's
deterministic evaluator runs before training and after the first epoch (fixed seed 0)."""

import csv
import json

import numpy as np
import pytest

from dfm_jax.experiments import evaluate, train_dance
from dfm_jax.learning import policy as policy_lib
from dfm_jax.learning import train as train_lib


@pytest.fixture(scope="module")
def tiny_train_run(tmp_path_factory):
  """`train_dance --tiny --conditioning deepmimic` killed after one epoch, then resumed to the planned total.

  Returns (run folder, summary.json of the first session, summary.json of the resumed one). The tiny task is
  learnable (see `train_dance.configs`), so tests of learning and of resume share one compiled training program."""
  out = tmp_path_factory.mktemp("tiny_run")
  args = ["--out", str(out), "--tiny", "--conditioning", "deepmimic"]
  assert train_dance.main(args + ["--max-epochs", "1"]) == 0
  first = json.loads((out / "summary.json").read_text())
  assert train_dance.main(args) == 0
  return out, first, json.loads((out / "summary.json").read_text())


@pytest.mark.slow
def test_resume_continues_to_total(tiny_train_run):
  out, first, summary = tiny_train_run
  _, ppo = train_dance.configs("deepmimic", "tiny", None)
  plan = train_lib.plan_epochs(ppo)
  assert first["env_steps"] == plan.epoch_steps and first["resumed_from_step"] == 0
  assert summary["resumed_from_step"] == plan.epoch_steps
  assert summary["env_steps"] == plan.total_steps
  # The time spent compiling (counted from jax.monitoring's events) is part of the session's wall-clock time.
  assert 0.0 < first["compile_s"] < first["wall_time_s"]
  assert np.isfinite(summary["imitation_reward"]) and 0.0 < summary["imitation_reward"] <= 1.0
  steps = sorted(int(p.name) for p in (out / "checkpoints").iterdir())
  assert steps == [plan.epoch_steps * (i + 1) for i in range(plan.num_epochs)]
  with (out / "metrics.csv").open() as f:
    assert [int(float(r["step"])) for r in csv.DictReader(f)] == steps


@pytest.mark.slow
def test_policy_loads_and_evaluates(tiny_train_run, tmp_path):
  out, _, _ = tiny_train_run
  _, env_cfg, meta = policy_lib.load_policy(out / "policy")
  assert env_cfg.conditioning == "deepmimic" and env_cfg.action_mode == "home" and meta["step"] > 0
  result = evaluate.rollout(out / "policy")
  assert result["q_sim"].shape == result["q_ref"].shape
  # Clips rolled out one at a time (the batching that all 170 clips need on CPU) give the same joints.
  one_by_one = evaluate.rollout(out / "policy", batch=1)
  np.testing.assert_allclose(one_by_one["q_sim"], result["q_sim"], atol=1e-5)
  np.testing.assert_array_equal(one_by_one["fell"], result["fell"])
  summary = evaluate.write_report(tmp_path, {"deepmimic": result})
  assert 0.0 < summary["mae_rad"]["deepmimic"] < 1.0
  assert (tmp_path / "mae.md").exists() and (tmp_path / "fig4_joint_tracking.png").exists()


@pytest.mark.slow
def test_first_epoch_beats_untrained_policy(tiny_train_run):
  _, first, _ = tiny_train_run
  before, after = first["eval_before"], first["eval_after"]
  assert all(np.isfinite(v) for v in (*before.values(), *after.values())), first
  # No falls either way on this task, so episode reward compares like for like.
  assert before["episode_length"] == after["episode_length"] == 20.0, first
  # exp(-||q* - q||^2) per step: the untrained policy sits near exp(-0.34) = 0.71 (the offset's squared norm).
  assert after["imitation_per_step"] > before["imitation_per_step"] + 0.08, first
  assert after["episode_reward"] > 1.1 * before["episode_reward"], first


@pytest.mark.slow
def test_resumed_session_starts_from_the_learned_policy(tiny_train_run):
  _, first, resumed = tiny_train_run
  # The resumed session restores the first session's policy (not a fresh one): its evaluation before training
  # already shows the first epoch's gain. (Its own epoch is not asserted to help: brax restarts Adam on resume, and
  # at the tiny task's lr 3e-3 that epoch has been seen to undo much of the gain; see the learning stage notes.)
  assert resumed["eval_before"]["imitation_per_step"] > first["eval_before"]["imitation_per_step"] + 0.05


def test_training_refuses_an_env_without_auto_reset(tmp_path):
  env_cfg, ppo = train_dance.configs("deepmimic", "tiny", None)
  with pytest.raises(ValueError, match="DanceEnvConfig.auto_reset = False is for evaluation envs"):
    train_lib.train(tmp_path / "run", env_cfg.replace(auto_reset=False), ppo, None, [], "none")
  assert not (tmp_path / "run").exists()  # Refused before the run folder is made.


def test_training_refuses_a_per_iteration_reset_pool_without_the_lean_trainer(tmp_path):
  env_cfg, ppo = train_dance.configs("deepmimic", "tiny", None)
  env_cfg = env_cfg.replace(reset_pool_size=4, reset_pool_refill="iteration")
  with pytest.raises(ValueError, match="reset_pool_refill = 'iteration' needs the lean trainer"):
    train_lib.train(tmp_path / "run", env_cfg, ppo, None, [], "none")
  assert not (tmp_path / "run").exists()


def test_a_run_folder_saved_before_a_config_field_existed_still_resumes(tmp_path):
  env_cfg, ppo = train_dance.configs("deepmimic", "tiny", None)
  config = train_lib._run_config(env_cfg, ppo, train_dance.network_config("tiny"), ["a", "b"], "none")
  assert train_lib._prepare_run_dir(tmp_path, config) == 0  # Writes the config.
  assert train_lib._prepare_run_dir(tmp_path, config) == 0  # Reads it back: the same.
  older = json.loads((tmp_path / train_lib.CONFIG_FILE).read_text())
  del older["env"]["auto_reset"]  # As saved before the field was added: its default applies.
  (tmp_path / train_lib.CONFIG_FILE).write_text(json.dumps(older))
  assert train_lib._prepare_run_dir(tmp_path, config) == 0
  other = train_lib._run_config(env_cfg.replace(action_scale=0.3), ppo, train_dance.network_config("tiny"),
                                ["a", "b"], "none")
  with pytest.raises(ValueError, match=r"different config \(sections \['env'\] differ\)"):
    train_lib._prepare_run_dir(tmp_path, other)


def test_stop_reason_time_limit_and_imitation_goal():
  # Epochs of 10 s after a 100 s first epoch (compilation) that started at t = 0.
  ends = [100.0, 110.0, 120.0]
  assert train_lib.stop_reason(ends, 0.0, 10, 0.5, None, None) == ""
  assert train_lib.stop_reason(ends, 0.0, 10, 0.5, 135.0, None) == ""  # 120 + 10 <= 135: one more fits.
  assert "time limit" in train_lib.stop_reason(ends, 0.0, 10, 0.5, 125.0, None)
  assert "time limit" in train_lib.stop_reason(ends[:1], 0.0, 10, 0.5, 150.0, None)  # 100 + 100 > 150.
  # The same first epoch, 90 s of it compiling: the next one is estimated at 10 s and fits.
  assert train_lib.stop_reason(ends[:1], 0.0, 10, 0.5, 150.0, None, compile_s=90.0) == ""
  assert "time limit" in train_lib.stop_reason(ends[:1], 0.0, 10, 0.5, 105.0, None, compile_s=90.0)
  assert "imitation reward 0.910" in train_lib.stop_reason(ends, 0.0, 10, 0.91, None, 0.9)
  assert train_lib.stop_reason(ends, 0.0, 10, float("nan"), None, 0.9) == ""
  assert train_lib.stop_reason(ends, 0.0, 3, 0.95, 1.0, 0.9) == ""  # The planned last epoch ends anyway.


def test_first_epoch_reaching_goal():
  rows = [{"step": 10, "wall_s": 5.0, "imitation_per_step": 0.8},
          {"step": 20, "wall_s": 9.0, "imitation_per_step": 0.92}]
  assert train_lib._first_reaching(rows, 0.9) == (20, 9.0)  # pylint: disable=protected-access
  assert train_lib._first_reaching(rows[:1], 0.9) == (None, None)  # pylint: disable=protected-access


def test_evaluate_on_the_trained_clips():
  meta = {"conditioning": "deepmimic", "representation": "", "clips": ["head_bob@1", "rear_leg_alternate@0.5"]}
  clips, model, _ = evaluate._inputs(meta, None, trained_clips=True)  # pylint: disable=protected-access
  assert [(c.name, c.speed) for c in clips] == [("head_bob", 1.0), ("rear_leg_alternate", 0.5)] and model is None
  all_clips, _, _ = evaluate._inputs(meta, None)  # pylint: disable=protected-access
  assert len(all_clips) == 170
