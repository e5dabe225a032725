"""A user's folder of clips through the four commands, one each, at a CPU size: `motion check --fix-speed --extend`,
`encode --motions`, `train_dance --motions --models-dir` (DFM conditioned on that PAE) and `evaluate --motions`; the
policy's own PAE is what the transition and sim-to-sim pieces load for it."""

import json
import shutil

import numpy as np
import pytest

from dfm_jax import readers
from dfm_jax import representation as rep
from dfm_jax.experiments import encode, evaluate, export_bundle, pieces, train_dance
from dfm_jax.inference import bundle as bundle_lib
from dfm_jax.learning import policy as policy_lib
from dfm_jax.motion import gait_example, io
from dfm_jax.motion.__main__ import main as motion_main
from test_encode_motions import TINY_FLAGS  # pylint: disable=wrong-import-order


@pytest.mark.slow
def test_a_users_folder_goes_through_check_encode_train_and_evaluate(tmp_path, capsys):
  # A looping gait and a non-looping one-shot of other lengths, both at 60 fps and faster than the servos.
  every = tmp_path / "every"
  gait_example.write_example(every)
  src = tmp_path / "src"
  src.mkdir()
  for name in ("trot", "pounce"):
    shutil.copy(every / f"{name}.npz", src / f"{name}.npz")
  fixed = tmp_path / "fixed"
  assert motion_main(["check", str(src)]) == 1
  assert motion_main(["check", str(src), "--fix-speed", "--extend", "mirror", "--out-dir", str(fixed)]) == 0
  assert "2 of 2 files passed" in capsys.readouterr().out
  lengths = {f.stem: io.read(f).num_frames for f in fixed.glob("*.npz")}
  assert set(lengths) == {"trot", "pounce"} and len(set(lengths.values())) == 2, lengths

  models = tmp_path / "models"
  encoded = encode.main(["--out", str(tmp_path / "encode"), "--motions", str(fixed), "--iterations", "20",
                         "--save-models", str(models), *TINY_FLAGS])
  assert encoded["num_clips_evaluated"] == 2 and np.isfinite(encoded["dfm_recon_mae_rad"])

  run = tmp_path / "run"
  assert train_dance.main(["--out", str(run), "--cpu", "--motions", str(fixed), "--models-dir", str(models),
                           "--no-eval", "--num-timesteps", "480", "--set", "ppo.num_envs=8", "ppo.batch_size=4",
                           "ppo.num_minibatches=2", "ppo.unroll_length=10", "ppo.num_updates_per_batch=1",
                           "ppo.num_evals=2", "env.episode_length=20", "network.hidden=16,16"]) == 0
  trained = json.loads((run / "summary.json").read_text())
  assert trained["complete"] and trained["env_steps"] >= 480 and np.isfinite(trained["imitation_reward"]), trained
  _, cfg, meta = policy_lib.load_policy(run / "policy")
  assert cfg.conditioning == "dfm" and meta["representation"] == f"path:{models / 'dfm'}"
  assert sorted({c.partition("@")[0] for c in meta["clips"]}) == ["pounce", "trot"]

  # The gate before training: the set against the PAE's own training clips (the set), as encode measured them.
  assert f"(its training clips {encoded['motion_set_gate']['baseline_dfm_mae_rad']:.4f})" in capsys.readouterr().out

  # transitions and sim2sim take the PAE the policy was trained with unless --pae names another, and refuse one whose
  # latents do not fit the policy's observation.
  model, _, _, source = pieces.policy_and_pae(run / "policy", None)
  assert model.config.channels == 4 and source == str(models / "dfm")
  with pytest.raises(readers.FileFormatError, match=r"field 'observation_size': found 69; expected 89, what the PAE"):
    pieces.policy_and_pae(run / "policy", rep.committed_dir() / "dfm")
  # The exported controller takes the same PAE (the committed one's 8 channels would not fit the policy).
  assert export_bundle.main(["--policy", str(run / "policy"), "--out", str(tmp_path / "mine.npz")]) == 0
  assert bundle_lib.load_bundle(tmp_path / "mine.npz", "aibo").pae.channels == 4

  out = tmp_path / "evaluate"
  assert evaluate.main(["--policy", str(run / "policy"), "--motions", str(fixed), "--out", str(out)]) == 0
  assert "(its training clips" in capsys.readouterr().out  # evaluate's gate, against the same yardstick
  summary = json.loads((out / "summary.json").read_text())
  (label,) = summary["mae_rad"]
  assert 0.0 < summary["mae_rad"][label] < 1.0 and summary["num_clips"][label] == 2
  assert set(summary["falls_by_group"][label]) == {evaluate.OWN}
  rows = (out / "mae.csv").read_text().splitlines()
  assert rows[0].startswith("policy,clip") and sorted(r.split(",")[1] for r in rows[1:]) == ["pounce", "trot"]
