"""PAE training that diverges stops cleanly (last good checkpoint kept, nothing NaN saved); a torn history line does
not block a resume; `encode` refuses bad flags before any folder exists and exits 2 with `error: ...`."""

import json

import jax
import numpy as np
import pytest

from dfm_jax import readers
from dfm_jax import representation as rep
from dfm_jax.experiments import encode
from dfm_jax.representation import data, synthetic, training

# As tests/test_representation_train.py (the same compiled step); only the learning rate differs in the guard test.
TINY = rep.PAEConfig(window=16, channels=4, hidden=(8, 8), batch_size=16, learning_rate=1e-3, val_every=50,
                     checkpoint_every=50)


# As tests/test_encode_experiment.py's TINY_FLAGS (the same compiled steps).
TINY_FLAGS = ["--synthetic-dances", "2", "--clips", "2", "--window", "16", "--channels", "4", "--hidden", "8,8",
              "--batch-size", "16", "--fld-forecast-steps", "4", "--val-every", "10", "--checkpoint-every", "10",
              "--no-progress"]


@pytest.fixture(scope="module")
def clips():
  return synthetic.SyntheticLibrary(num_dances=3, num_frames=120).all_clips(speeds=(0.75, 1.25))


def test_diverging_training_stops_naming_the_step_and_keeps_the_last_good_checkpoint(clips, tmp_path):
  cfg = TINY.replace(learning_rate=1e6, iterations=40, checkpoint_every=1, val_every=1)
  with pytest.raises(training.TrainingDivergedError, match=r"non-finite .* at step (\d+); likely cause: "
                     r"learning_rate 1e\+06") as err:
    rep.train(cfg, clips, tmp_path, progress=False)
  bad_step = int(err.value.args[0].split("at step ")[1].split(";")[0])
  manager = training._manager(tmp_path)
  assert manager.latest_step() == bad_step - 1 and f"step {bad_step - 1}) is kept" in str(err.value)
  mean, std = data.state_statistics(clips, cfg)
  state, step = training._restore(manager, training.init_train_state(cfg), cfg, mean, std)
  assert step == bad_step - 1
  assert all(np.all(np.isfinite(np.asarray(x))) for x in jax.tree.leaves(state.params))
  history = training._read_history(tmp_path)
  assert [h["step"] for h in history] == list(range(1, bad_step)) and all(np.isfinite(h["loss"]) for h in history)
  # Rerunning the same command resumes from the good checkpoint and stops at the same step again.
  with pytest.raises(training.TrainingDivergedError, match=f"at step {bad_step};"):
    rep.train(cfg, clips, tmp_path, progress=False)
  assert training._manager(tmp_path).latest_step() == bad_step - 1
  # A damaged checkpoint is named, with the way out.
  for f in (tmp_path / "checkpoints" / str(bad_step - 1)).rglob("*"):
    if f.is_file() and f.stat().st_size > 0:
      f.write_bytes(f.read_bytes()[:f.stat().st_size // 2])
  with pytest.raises(readers.FileFormatError, match=f"checkpoints/{bad_step - 1}: field '(config|state)'"):
    rep.train(cfg, clips, tmp_path, progress=False)


def test_torn_last_history_line_is_dropped_on_resume(clips, tmp_path):
  cfg = TINY.replace(iterations=20, val_every=10, checkpoint_every=10)
  rep.train(cfg, clips, tmp_path, progress=False)
  path = tmp_path / "history.jsonl"
  with open(path, "a") as f:
    f.write('{"step": 30, "loss": 0.1')  # A kill during the append.
  result = rep.train(cfg.replace(iterations=30), clips, tmp_path, progress=False)
  assert [h["step"] for h in result.history] == [10, 20, 30]
  assert [json.loads(line)["step"] for line in path.read_text().splitlines()] == [10, 20, 30]
  # A damaged line that is not the last one is not a torn append: named, never skipped silently.
  lines = path.read_text().splitlines()
  path.write_text("\n".join([lines[0], "{garbage", *lines[1:]]) + "\n")
  with pytest.raises(readers.FileFormatError, match="history.jsonl: field 'line 2'"):
    rep.train(cfg.replace(iterations=30), clips, tmp_path, progress=False)


@pytest.mark.parametrize("flags, message", [
    (["--seed", "-1"], "seed must be in"), (["--clips", "0"], "--clips 0"), (["--clips", "-3"], "--clips -3"),
    (["--eval-only", "--models-dir", "{tmp}/nowhere"], "no PAE model at"),
    (["--learning-rate", "nan"], "learning_rate must be finite"),
    (["--learning-rate", "-1"], "learning_rate must be > 0"),
    (["--learning-rate", "inf"], "learning_rate must be finite"), (["--set", "pae.noise=inf"], "noise must be finite"),
    (["--window", "15"], "window must be even"), (["--dance", "nope"], "unknown dance 'nope'"),
    (["--speed-dance", "nope"], "unknown dance 'nope'"),
])
def test_encode_refuses_bad_flags_before_creating_anything(flags, message, tmp_path, capsys):
  out = tmp_path / "run"
  argv = ["--out", str(out), "--synthetic-dances", "2", *[f.format(tmp=tmp_path) for f in flags]]
  with pytest.raises(SystemExit) as exit_:
    encode.main(argv)
  assert exit_.value.code == 2
  err = capsys.readouterr().err
  assert "error: " in err and message in err and "Traceback" not in err
  assert not out.exists()


def test_encode_with_a_diverging_learning_rate_exits_2_and_saves_nothing(tmp_path, capsys):
  models = tmp_path / "models"
  with pytest.raises(SystemExit) as exit_:
    encode.main(["--out", str(tmp_path / "run"), "--iterations", "20", "--save-models", str(models), *TINY_FLAGS,
                 "--learning-rate", "1e6"])
  assert exit_.value.code == 2
  err = capsys.readouterr().err
  assert err.startswith("error: DFM N=0 training diverged: non-finite") and "no model was saved" in err
  assert not models.exists() and not (tmp_path / "run" / "summary.json").exists()
