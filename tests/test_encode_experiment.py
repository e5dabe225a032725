"""The encode experiment end to end at a tiny size: train both models, evaluate, plot, save, reload, resume."""

import csv
import json

import pytest

from dfm_jax.experiments import encode

# Same step settings as tests/test_representation_train.py, so the compiled steps are shared.
TINY_FLAGS = ["--synthetic-dances", "2", "--clips", "2", "--window", "16", "--channels", "4", "--hidden", "8,8",
              "--batch-size", "16", "--learning-rate", "1e-3", "--fld-forecast-steps", "4", "--val-every", "10",
              "--checkpoint-every", "10", "--no-progress"]


@pytest.fixture(scope="module")
def run(tmp_path_factory):
  root = tmp_path_factory.mktemp("encode")
  summary = encode.main(["--out", str(root / "run"), "--iterations", "20", "--save-models", str(root / "models"),
                         *TINY_FLAGS])
  return root, summary


def test_summary_tables_and_figures_are_written(run):
  root, summary = run
  on_disk = json.loads((root / "run" / "summary.json").read_text())
  assert on_disk["dfm_recon_mae_rad"] == pytest.approx(summary["dfm_recon_mae_rad"])
  for key in ("dfm_recon_mae_rad", "fld_recon_mae_rad", "fld_model_fresh_encoding_mae_rad"):
    assert 0 < on_disk[key] < 1.0
  assert on_disk["num_clips_evaluated"] == 2 and on_disk["num_training_clips"] == 10
  for name in ("dfm", "fld"):
    assert on_disk["training_speed"][name]["iterations_per_s"] > 0
    assert on_disk["models"][name]["final_step"] == 20
  with open(root / "run" / "per_clip.csv") as f:
    rows = list(csv.DictReader(f))
  assert len(rows) == 2 and {"clip", "dfm_mae_rad", "fld_mae_rad"} <= set(rows[0])
  assert (root / "run" / "per_clip.md").read_text().count("\n") == 5  # Header, rule, 2 clips, mean.
  for fig in on_disk["files"]["figures"]:
    assert (root / "run" / fig.split("/")[-1]).stat().st_size > 10_000
  speeds = on_disk["frequency_vs_speed"]["speeds"]
  assert {0.6, 0.9, 1.1, 1.4} <= set(speeds) and len(on_disk["frequency_vs_speed"]["dfm"]) == len(speeds)


def test_eval_only_with_saved_models_reproduces_the_numbers(run, tmp_path):
  root, summary = run
  again = encode.main(["--out", str(tmp_path / "eval"), "--eval-only", "--models-dir", str(root / "models"),
                       *TINY_FLAGS])
  assert again["dfm_recon_mae_rad"] == pytest.approx(summary["dfm_recon_mae_rad"], abs=1e-6)
  assert again["fld_recon_mae_rad"] == pytest.approx(summary["fld_recon_mae_rad"], abs=1e-6)


def test_rerun_resumes_and_continues_to_more_iterations(run):
  root, _ = run
  more = encode.main(["--out", str(root / "run"), "--iterations", "25", *TINY_FLAGS])
  assert more["models"]["dfm"]["resumed_from"] == 20 and more["models"]["dfm"]["final_step"] == 25
