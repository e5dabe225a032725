"""The PAE on the humanoid's 18 joints: a tiny model learns a few gaits; `encode --robot mit_humanoid` end to end."""

import json

import numpy as np
import pytest

from dfm_jax import representation as rep
from dfm_jax import robots
from dfm_jax.experiments import encode
from dfm_jax.motion import humanoid_gaits

TINY = rep.PAEConfig(window=16, channels=4, hidden=(8, 8), batch_size=16, learning_rate=1e-3, iterations=60,
                     val_every=20, noise=0.0, state_dim=18)


def test_tiny_pae_learns_humanoid_gaits():
  clips = [humanoid_gaits.build_clip(n) for n in ("walk_0.6", "jog_1.2", "side_left_0.2")]
  assert clips[0].qpos.shape[1] == robots.load_robot("mit_humanoid").num_joints == TINY.state_dim
  result = rep.train(TINY, clips, progress=False)
  q_star, latents = rep.dfm_reconstruct_clip(result.model, clips[0].qpos.astype(np.float32), clips[0].loop)
  assert q_star.shape == clips[0].qpos.shape and latents.phase.shape == (clips[0].num_frames, TINY.channels)
  assert np.all(np.isfinite(q_star))
  val = [h["val_mae_rad"] for h in result.history]
  assert len(val) == 3 and val[-1] < 0.8 * val[0], val


def test_aibo_width_rejects_humanoid_clips():
  with pytest.raises(ValueError, match=r"\[T, 14\]"):
    rep.train(TINY.replace(state_dim=14), [humanoid_gaits.build_clip("walk_0.6")], progress=False)


def test_encode_cli_on_the_humanoid(tmp_path):
  flags = ["--robot", "mit_humanoid", "--clips", "2", "--window", "16", "--channels", "4", "--hidden", "8,8",
           "--batch-size", "16", "--fld-forecast-steps", "4", "--iterations", "4", "--val-every", "2",
           "--checkpoint-every", "4", "--no-progress"]
  summary = encode.main(["--out", str(tmp_path / "run"), *flags])
  assert summary["robot"] == "mit_humanoid" and summary["num_training_clips"] == len(humanoid_gaits.gaits())
  assert np.isfinite(summary["dfm_recon_mae_rad"]) and summary["figure_dance"] == "walk_0.6"
  config = json.loads((tmp_path / "run" / "config.json").read_text())
  assert config["dfm"]["state_dim"] == config["fld"]["state_dim"] == 18
  args = encode.parse_args(["--out", str(tmp_path / "x"), "--robot", "mit_humanoid", "--eval-only"])
  models, info = encode.obtain_models(args, None, None, tmp_path / "x")  # the humanoid's committed models
  assert {m.config.state_dim for m in models.values()} == {18}
  assert info["fld"]["source"] == "committed:mit_humanoid/fld"
