"""The committed, GPU-trained representation models load without training code and keep their headline property:
DFM's fresh encoding reconstructs the rear-leg dance far better than FLD's encode-once propagation."""

import numpy as np
import pytest

from dfm_jax import representation as rep
from dfm_jax.motion import library


@pytest.fixture(scope="module")
def clip():
  return library.build_clip("rear_leg_alternate", speed=1.0)


@pytest.mark.slow
def test_committed_models_reconstruct_and_dfm_beats_fld(clip):
  dfm, fld = rep.load_committed("dfm"), rep.load_committed("fld")
  assert dfm.config.forecast_steps == 0 and fld.config.forecast_steps == 100
  assert (dfm.config.window, dfm.config.channels) == (100, 8)  # Table I: H = 100, c = 8
  q_dfm, latents = rep.dfm_reconstruct_clip(dfm, clip.qpos, clip.loop)
  q_fld, _ = rep.fld_reconstruct_clip(fld, clip.qpos)
  assert latents.phase.shape == (clip.num_frames, 8)
  mae_dfm = float(np.abs(np.asarray(q_dfm) - clip.qpos).mean())
  mae_fld = float(np.abs(np.asarray(q_fld) - clip.qpos).mean())
  # experiments/results/encode/per_clip.md (H100 run): 0.0355 rad (DFM) and 0.0966 rad (FLD) on this clip.
  assert mae_dfm < 0.05, mae_dfm
  assert mae_fld > 1.5 * mae_dfm, (mae_dfm, mae_fld)


def _committed_policy_folders():
  from dfm_jax.learning import policy as policy_lib  # pylint: disable=import-outside-toplevel
  return sorted(p.parent for p in policy_lib.POLICIES_DIR.rglob(policy_lib.META_FILE))


@pytest.mark.parametrize("folder", _committed_policy_folders(), ids=lambda p: p.name if p.parent.name == "policies"
                         else f"{p.parent.name}/{p.name}")
def test_committed_policies_load_and_act(folder):
  """Every committed policy loads without training code, names its robot's library clips, and acts on its observation
  size; the dance policies are the paper-scale ones, trained on every clip of the robot's library."""
  import jax  # pylint: disable=import-outside-toplevel
  import jax.numpy as jnp  # pylint: disable=import-outside-toplevel
  from dfm_jax import motion, policy_io  # pylint: disable=import-outside-toplevel
  from dfm_jax.learning import policy as policy_lib  # pylint: disable=import-outside-toplevel
  policy, env_cfg, meta = policy_lib.load_policy(folder)
  assert folder.parent == policy_lib.committed_dir(env_cfg.robot), folder  # where evaluate --robot looks
  clips_lib = motion.library_for(env_cfg.robot)
  assert len(clips_lib.clips_from_labels(meta["clips"])) == len(meta["clips"]) > 0
  if env_cfg.task == "imitation":
    speeds = library.SPEEDS if env_cfg.robot == "aibo" else (1.0,)  # the humanoid's gaits span their own speeds
    all_labels = [f"{name}@{speed:g}" for name in clips_lib.dance_names() for speed in speeds]
    assert sorted(meta["clips"]) == sorted(all_labels), folder
    assert len(all_labels) == {"aibo": 170, "mit_humanoid": 42}[env_cfg.robot]
  obs_size = policy_io.observation_size(env_cfg.conditioning, 8, env_cfg.task, env_cfg.spec)
  action, _ = policy(jnp.zeros(obs_size), jax.random.key(0))
  assert action.shape == (env_cfg.spec.num_joints,) and bool(jnp.all(jnp.abs(action) <= 1.0))
