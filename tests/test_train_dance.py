"""train_dance --tiny end to end on CPU, in this process (`tiny_train_run`: its programs compile once and every test
of the run shares them): a run killed after one epoch, whose metrics row was then lost and metrics.csv torn, resumes
at its checkpoint with every row and ends at the planned total; PPO learns the tiny task; the exported policy loads
without training code and rolls out in evaluate; the finished run ends with its evaluation (MAE in rad, falls) and a
GIF beside the reference, and running it again leaves its folder untouched. Then the CLI's refusals (exit 2, `error: ...`, no run folder) and
its stop on a diverged epoch (the last good checkpoint kept, nothing exported).

The task (train_dance.TINY_TASK_OFFSET): hold knees +0.2 rad and head +0.3 rad off the home pose, with small sines
on top, from the home-pose action base, so the untrained policy (mean action ~0) is measurably off. brax's
deterministic evaluator runs before training and after each epoch (fixed seed 0)."""

import csv
import json

import numpy as np
import pytest
from PIL import Image
import folder_state

from dfm_jax.experiments import evaluate, train_dance
from dfm_jax.learning import lean_ppo
from dfm_jax.learning import policy as policy_lib
from dfm_jax.learning import train as train_lib

TINY = ["--tiny", "--conditioning", "deepmimic"]


@pytest.fixture(scope="module")
def tiny_train_run(tmp_path_factory):
  """`train_dance --tiny --conditioning deepmimic` killed after one epoch, then resumed to the planned total.

  Between the two, metrics.csv loses the first epoch's row and ends in a torn line, as a kill between the checkpoint
  and the row's write (or during the write) would leave it. Returns (run folder, summary.json of the first session,
  summary.json of the resumed one, the first session's metrics row)."""
  out = tmp_path_factory.mktemp("tiny_run")
  assert train_dance.main(["--out", str(out), "--max-epochs", "1"] + TINY) == 0
  first = json.loads((out / "summary.json").read_text())
  with (out / "metrics.csv").open() as f:
    lost = next(csv.DictReader(f))
  header = (out / "metrics.csv").read_text().splitlines()[0]
  (out / "metrics.csv").write_text(header + "\n" + header.split(",")[0][:2])  # No row, and a torn one.
  assert train_dance.main(["--out", str(out)] + TINY) == 0
  return out, first, json.loads((out / "summary.json").read_text()), lost


@pytest.mark.slow
def test_resume_continues_to_total_and_keeps_every_metrics_row(tiny_train_run):
  out, first, summary, lost = tiny_train_run
  _, ppo = train_dance.configs("deepmimic", "tiny", None)
  plan = train_lib.plan_epochs(ppo)
  assert first["env_steps"] == plan.epoch_steps and first["resumed_from_step"] == 0
  assert summary["resumed_from_step"] == plan.epoch_steps
  assert summary["env_steps"] == plan.total_steps and summary["complete"]
  # The time spent compiling (counted from jax.monitoring's events) is part of the session's wall-clock time.
  assert 0.0 < first["compile_s"] < first["wall_time_s"]
  assert np.isfinite(summary["imitation_reward"]) and 0.0 < summary["imitation_reward"] <= 1.0
  steps = sorted(int(p.name) for p in (out / "checkpoints").iterdir())
  assert steps == [plan.epoch_steps * (i + 1) for i in range(plan.num_epochs)]
  with (out / "metrics.csv").open() as f:
    rows = list(csv.DictReader(f))
  assert [int(float(r["step"])) for r in rows] == steps
  # The lost row came back from the checkpoint's own record.
  assert float(rows[0]["imitation_per_step"]) == pytest.approx(float(lost["imitation_per_step"]))
  config = json.loads((out / train_lib.CONFIG_FILE).read_text())
  assert config["env"]["physics_impl"] == "jax" and config["env"]["reset_pool_size"] == 4  # Resolved: 16 envs / 4.


@pytest.mark.slow
def test_first_epoch_beats_untrained_policy(tiny_train_run):
  _, first, _, _ = tiny_train_run
  before, after = first["eval_before"], first["eval_after"]
  assert all(np.isfinite(v) for v in (*before.values(), *after.values())), first
  # No falls either way on this task, so episode reward compares like for like.
  assert before["episode_length"] == after["episode_length"] == 20.0, first
  # exp(-||q* - q||^2) per step: the untrained policy sits near exp(-0.34) = 0.71 (the offset's squared norm).
  assert after["imitation_per_step"] > before["imitation_per_step"] + 0.08, first
  assert after["episode_reward"] > 1.1 * before["episode_reward"], first
  # Training episodes, averaged on the device over those that ended in the epoch: no falls, but the reset pool
  # staggers the first episodes' time limits, so some of them end before 20 steps.
  assert 15.0 < first["episode_length"] <= 20.0 and 0.0 < first["imitation_reward"] <= 1.0, first


@pytest.mark.slow
def test_resumed_session_starts_from_the_learned_policy(tiny_train_run):
  _, first, resumed, _ = tiny_train_run
  # The resumed session restores the first session's policy (not a fresh one): its evaluation before training
  # already shows the first epoch's gain. (Its own epoch is not asserted to help: the optimiser restarts on resume.)
  assert resumed["eval_before"]["imitation_per_step"] > first["eval_before"]["imitation_per_step"] + 0.05


@pytest.mark.slow
def test_policy_loads_and_evaluates(tiny_train_run, tmp_path):
  out, _, _, _ = tiny_train_run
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
def test_a_diverged_epoch_stops_with_the_last_good_checkpoint_and_exports_nothing(tiny_train_run, tmp_path,
                                                                                 monkeypatch, capsys):
  """The second epoch reports a non-finite loss (as ppo.learning_rate=1e6 makes it): exit 2 with the step and the
  likely cause, the first epoch's checkpoint kept, no checkpoint of the diverged epoch, no policy folder."""
  del tiny_train_run  # Its programs are compiled: this run shares them.
  calls = []
  real = lean_ppo.non_finite
  def second_epoch_diverges(losses, params):
    calls.append(1)
    return ["total_loss"] if len(calls) == 2 else real(losses, params)
  monkeypatch.setattr(lean_ppo, "non_finite", second_epoch_diverges)
  out = tmp_path / "run"
  assert train_dance.main(["--out", str(out)] + TINY) == 2
  err = capsys.readouterr().err
  _, ppo = train_dance.configs("deepmimic", "tiny", None)
  step = train_lib.plan_epochs(ppo).epoch_steps
  assert err.startswith("error: training diverged: non-finite total_loss in the epoch ending at env step "
                        f"{2 * step:,d}") and "ppo.learning_rate = 0.003 too high" in err, err
  assert "Traceback" not in err
  assert [int(p.name) for p in (out / "checkpoints").iterdir()] == [step]
  assert not (out / "policy").exists() and not (out / "summary.json").exists()


@pytest.mark.slow
def test_run_ends_with_an_evaluation_and_a_video(tiny_train_run):
  finished_run = tiny_train_run[0]
  summary = json.loads((finished_run / "eval" / "summary.json").read_text())
  trained = json.loads((finished_run / "summary.json").read_text())
  assert trained["complete"]
  assert 0.0 < summary["mae_rad"]["deepmimic"] < 1.0 and summary["falls"]["deepmimic"] >= 0
  with (finished_run / "eval" / "mae.csv").open() as f:
    rows = list(csv.DictReader(f))
  assert len(rows) == summary["num_clips"]["deepmimic"] == len(json.loads((finished_run / "config.json").read_text())
                                                                ["clips"])
  assert "rad" in (finished_run / "eval" / "mae.md").read_text()
  if summary.get("gifs_skipped"):  # No GL library: the one line with the fix instead of the video.
    assert "apt-get install -y lib" in summary["gifs_skipped"] and not summary["gifs"]
  else:
    assert len(summary["gifs"]) == 1
    with Image.open(summary["gifs"][0]) as gif:
      assert gif.n_frames >= 2 and gif.size == (2 * 64, 48)  # policy | reference


@pytest.mark.slow
def test_rerunning_a_finished_run_leaves_its_folder_untouched(tiny_train_run, capsys):
  finished_run = tiny_train_run[0]
  before = folder_state.snapshot(finished_run)
  capsys.readouterr()
  assert train_dance.main(["--out", str(finished_run), *TINY]) == 0
  printed = capsys.readouterr().out
  assert "already finished" in printed and "tracking MAE" in printed
  assert folder_state.snapshot(finished_run) == before
  assert train_lib.finished_summary(finished_run)["env_steps"] > 0


@pytest.mark.parametrize("assignment,match", [
    ("ppo.learning_rate=nan", "PPOConfig.learning_rate: found nan; expected a finite number"),
    ("ppo.discounting=2", "PPOConfig.discounting: found 2.0"), ("ppo.num_envs=-16", "PPOConfig.num_envs"),
    ("env.noise_level=-1", "DanceEnvConfig.noise_level"), ("ppo.num_minibatches=0", "PPOConfig.num_minibatches"),
    ("ppo.episode_length=30", "PPOConfig.episode_length = 30 differs from DanceEnvConfig.episode_length = 20"),
    ("env.auto_reset=false", "auto_reset = False is for evaluation envs"),
    ("env.reset_pool_size=-1", "DanceEnvConfig.reset_pool_size")])
def test_cli_refuses_bad_configs_before_making_the_run_folder(tmp_path, capsys, assignment, match):
  out = tmp_path / "run"
  try:  # A bad value exits through argparse (SystemExit), a cross-field error through main's return.
    code = train_dance.main(["--out", str(out), "--set", assignment] + TINY)
  except SystemExit as e:
    code = e.code
  assert code == 2
  err = capsys.readouterr().err
  assert "error: " in err and match in err and "Traceback" not in err, err
  assert not out.exists()


def test_a_run_folder_saved_before_a_config_field_existed_still_resumes(tmp_path):
  env_cfg, ppo = train_dance.configs("deepmimic", "tiny", None)
  config = train_lib._run_config(env_cfg, ppo, train_dance.network_config("tiny"), ["a", "b"], "none")
  assert train_lib._prepare_run_dir(tmp_path, config) == 0  # Writes the config.
  assert train_lib._prepare_run_dir(tmp_path, config) == 0  # Reads it back: the same.
  older = json.loads((tmp_path / train_lib.CONFIG_FILE).read_text())
  del older["env"]["auto_reset"]  # As saved before the field was added: its default applies.
  older["ppo"]["trainer"] = "brax"  # A retired field, with the value that meant what the trainer does.
  (tmp_path / train_lib.CONFIG_FILE).write_text(json.dumps(older))
  assert train_lib._prepare_run_dir(tmp_path, config) == 0
  other = train_lib._run_config(env_cfg.replace(action_scale=0.3), ppo, train_dance.network_config("tiny"),
                                ["a", "b"], "none")
  with pytest.raises(ValueError, match=r"different config \(sections \['env'\] differ\)"):
    train_lib._prepare_run_dir(tmp_path, other)


def test_gpu_configuration_is_the_fast_one():
  env, ppo = train_dance.configs("dfm", "gpu", None)
  assert (ppo.num_envs, ppo.batch_size, ppo.num_evals, ppo.num_timesteps) == (8192, 2048, 18, 36_765_696)
  assert ppo.network_precision == "tensorfloat32" and env.reset_pool_refill == "iteration"
  assert env.physics_impl == "auto" and env.reset_pool_size == 0  # Resolved by train.check_config at start.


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
