"""encode --motions at a tiny size: train on a user's folder of mixed clips, fine-tune from a saved model, the
per-clip report and the quality gate, and refusals before the run folder exists."""

import csv
import json
import types

import jax
import numpy as np
import pytest

from dfm_jax import readers
from dfm_jax import representation as rep
from dfm_jax.experiments import cli, encode
from dfm_jax.motion import io, library, motion_set

# The tiny step settings of tests/test_encode_experiment.py, so compiled steps are shared (minus --clips: every
# clip of a motion set is evaluated).
TINY_FLAGS = ["--synthetic-dances", "2", "--window", "16", "--channels", "4", "--hidden", "8,8", "--batch-size", "16",
              "--learning-rate", "1e-3", "--fld-forecast-steps", "4", "--val-every", "10", "--checkpoint-every", "10",
              "--no-progress"]


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
  root = tmp_path_factory.mktemp("motions")
  q, v = library.get("side_sway").evaluate(np.arange(148) / 100.0 * (3.0 / 1.48))
  io.save_npz(library.build_clip("side_sway").replace(qpos=q, qvel=v * 3.0 / 1.48, loop=True), root / "gait.npz")
  q, v = library.get("bounce").evaluate(np.arange(73) / 100.0)
  io.save_npz(library.build_clip("bounce").replace(qpos=q, qvel=v, loop=False), root / "hop.npz")
  return root


def test_encode_on_a_motion_set_reports_every_clip_then_finetunes(folder, tmp_path, capsys):
  summary = encode.main(["--out", str(tmp_path / "run"), "--motions", str(folder), "--extend", "hold",
                         "--iterations", "20", "--save-models", str(tmp_path / "models"), *TINY_FLAGS])
  with open(tmp_path / "run" / "per_clip.csv") as f:
    rows = list(csv.DictReader(f))
  assert [r["clip"] for r in rows] == ["gait", "hop"] and summary["num_training_clips"] == 2
  gate = json.loads((tmp_path / "run" / "summary.json").read_text())["motion_set_gate"]
  # Trained on the set alone, the model is gated against the set it trained on, not against the library, which it
  # may encode far worse than anything it saw (hundreds of rad); its saved folder keeps that yardstick for
  # train_dance and evaluate. Two clips cannot both be over twice their own mean: nothing is flagged.
  assert gate["factor"] == 2.0 and gate["flagged"] == [] and gate["warning"] is None
  assert gate["baseline_clips"] == "its training clips"
  assert gate["baseline_dfm_mae_rad"] == pytest.approx(np.mean([float(r["dfm_mae_rad"]) for r in rows]), rel=1e-5)
  assert rep.saved_baseline(tmp_path / "models" / "dfm") == pytest.approx(gate["baseline_dfm_mae_rad"])
  assert encode.model_baseline(None, tmp_path / "models" / "dfm", "aibo") == (
      rep.saved_baseline(tmp_path / "models" / "dfm"), "its training clips")
  out = capsys.readouterr().out
  assert "gait: DFM" in out and "hop: DFM" in out and "baseline, the DFM model on its training clips" in out
  tuned = encode.main(["--out", str(tmp_path / "tuned"), "--motions", str(folder / "gait.npz"), "--finetune",
                       "--models-dir", str(tmp_path / "models"), "--include-library", "--iterations", "10",
                       *TINY_FLAGS])
  assert tuned["models"]["dfm"]["finetuned_from"] == str(tmp_path / "models" / "dfm")
  assert tuned["models"]["dfm"]["final_step"] == 10 and tuned["num_training_clips"] == 1 + 10
  assert tuned["num_training_draws_per_pass"] == 10 + 10  # the one clip drawn as often as the 10 library clips.
  assert tuned["num_clips_evaluated"] == 1


def test_a_saved_models_baseline_is_read_back_or_refused_naming_the_field(folder, tmp_path, capsys):
  model = rep.init_model(rep.PAEConfig(window=16, hidden=(8,), channels=4), jax.random.key(0))
  assert rep.saved_baseline(rep.save_model(model, tmp_path / "plain", format="npz")) is None
  kept = tmp_path / "models" / "dfm"
  assert rep.saved_baseline(rep.save_model(model, kept, format="npz", baseline_mae_rad=0.03)) == 0.03
  # The gate reads it: an untrained model encodes the gait far worse than the 0.03 rad it claims for its own clips.
  warning, line = encode.quality_gate(model, motion_set.load_motion_set(folder / "gait.npz"), "aibo", kept)
  assert warning is not None and "gait" in warning and "(its training clips 0.0300)" in line
  assert rep.recorded_dir(f"path:{kept}") == kept
  assert rep.recorded_dir("committed:dfm") is None and rep.recorded_dir("tiny-untrained") is None
  config = kept / "config.json"
  config.write_text(config.read_text().replace('"baseline_mae_rad": 0.03', '"baseline_mae_rad": -1'))
  says = r"config.json: field 'baseline_mae_rad': found -1; expected a positive reconstruction MAE"
  with pytest.raises(readers.FileFormatError, match=says):
    rep.saved_baseline(kept)
  with pytest.raises(readers.FileFormatError, match=says):  # refused with the rest of the folder, where it loads
    rep.load_model(kept)
  # train_dance says so in one line, before its run folder exists.
  from dfm_jax.experiments import train_dance  # pylint: disable=import-outside-toplevel
  assert train_dance.main(["--out", str(tmp_path / "run"), "--cpu", "--motions", str(folder),
                           "--models-dir", str(tmp_path / "models")]) == 2
  err = capsys.readouterr().err
  assert "error: " in err and "'baseline_mae_rad'" in err and "Traceback" not in err
  assert not (tmp_path / "run").exists()


def test_finetune_trains_without_weight_decay_unless_one_is_given(folder):
  def decay(*extra):
    args = encode.parse_args(["--out", "unused", "--motions", str(folder / "gait.npz"), *extra])
    return {name: c.weight_decay for name, c in encode.model_configs(args).items()}
  table_i = rep.PAEConfig().weight_decay
  assert decay() == {"dfm": table_i, "fld": table_i}  # Training from scratch: Table I's.
  assert decay("--finetune") == {"dfm": encode.FINETUNE_WEIGHT_DECAY, "fld": encode.FINETUNE_WEIGHT_DECAY} == {
      "dfm": 0.0, "fld": 0.0}
  assert decay("--finetune", "--weight-decay", "1e-4") == {"dfm": 1e-4, "fld": 1e-4}
  assert decay("--finetune", "--set", "dfm.weight_decay=2e-4") == {"dfm": 2e-4, "fld": 0.0}
  assert decay("--finetune", "--set", "pae.weight_decay=3e-4") == {"dfm": 3e-4, "fld": 3e-4}
  # The fine-tuned config takes it over the loaded model's own (Table I's).
  loaded = types.SimpleNamespace(config=rep.PAEConfig())
  assert encode.training_config(rep.PAEConfig(weight_decay=0.0), loaded).weight_decay == 0.0


def test_quality_warning_names_the_clips_far_worse_than_the_baseline():
  warning = motion_set.quality_warning(["a", "b", "c"], [0.03, 0.19, 0.07], baseline_mae=0.032)
  assert "2 of 3 clips" in warning and "b 0.190 rad (5.9x)" in warning and "c 0.070" in warning and " a " not in warning
  assert "--finetune" in warning
  assert motion_set.quality_warning(["a"], [0.05], baseline_mae=0.032) is None


def test_bad_motion_flags_and_files_exit_2_before_the_run_folder(folder, tmp_path, capsys):
  with pytest.raises(SystemExit) as e:
    encode.main(["--out", str(tmp_path / "a"), "--finetune", *TINY_FLAGS])
  assert e.value.code == 2 and "only with --motions" in capsys.readouterr().err
  with pytest.raises(SystemExit) as e:
    encode.main(["--out", str(tmp_path / "b"), "--motions", str(folder), *TINY_FLAGS])  # hop is 73 frames.
  assert e.value.code == 2 and "hop.npz: field 'qpos'" in capsys.readouterr().err
  assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()


def test_a_one_shot_with_no_room_for_flds_forecast_trains_dfm_and_is_still_scored(folder, tmp_path, capsys):
  # `--extend hold` makes hop one window (100 frames) long: no window of it has N = 100 frames after it.
  summary = encode.main(["--out", str(tmp_path / "run"), "--motions", str(folder), "--extend", "hold",
                         "--iterations", "4", *TINY_FLAGS, "--fld-forecast-steps", "100"])
  assert summary["models"]["fld"]["left_out_of_training"] == ["hop"] and summary["models"]["fld"][
      "num_training_clips"] == 1
  assert "left_out_of_training" not in summary["models"]["dfm"] and summary["models"]["dfm"]["num_training_clips"] == 2
  assert "FLD model: 1 one-shot clip(s) too short for its N=100 forecast" in capsys.readouterr().out
  with open(tmp_path / "run" / "per_clip.csv") as f:
    assert [r["clip"] for r in csv.DictReader(f)] == ["gait", "hop"]


def test_a_small_set_beside_the_library_gets_its_share_of_the_training_draws():
  assert cli.motion_repeats(8, 170, 0.5) == 21 and cli.motion_repeats(1, 10, 0.5) == 10
  assert cli.motion_repeats(8, 170, 0.2) == 5 and cli.motion_repeats(200, 170, 0.5) == 1


def test_motions_share_is_refused_without_the_library_or_out_of_range(folder, tmp_path, capsys):
  for flags, expected in ((["--motions-share", "0.5"], "only with --motions PATH... --include-library"),
                          (["--include-library", "--motions-share", "1"], "strictly between 0 and 1")):
    with pytest.raises(SystemExit) as e:
      encode.main(["--out", str(tmp_path / "a"), "--motions", str(folder), *flags, *TINY_FLAGS])
    assert e.value.code == 2 and expected in capsys.readouterr().err
  from dfm_jax.experiments import train_dance  # pylint: disable=import-outside-toplevel  # the same flag, refused alike
  with pytest.raises(SystemExit) as e:
    train_dance.main(["--out", str(tmp_path / "a"), "--tiny", "--motions", str(folder), "--motions-share", "0.3"])
  assert e.value.code == 2 and "only with --motions PATH... --include-library" in capsys.readouterr().err
  assert not (tmp_path / "a").exists()
