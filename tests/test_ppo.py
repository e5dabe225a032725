"""brax PPO learns the tiny task (`train_dance --tiny`, shared `tiny_train_run`): brax's deterministic evaluator,
run before training and after the first epoch (fixed seed 0), must show a clear gain over the untrained policy.

The task (train_dance.TINY_TASK_OFFSET): hold knees +0.2 rad and head +0.3 rad off the home pose, with small sines
on top, from the home-pose action base, so the untrained policy (mean action ~0) is measurably off."""

import inspect

import numpy as np
import pytest
from brax.training.agents.ppo import train as ppo_train

from dfm_jax.learning import config as cfg_lib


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


def test_brax_kwargs_are_exactly_brax_ppo_train_arguments():
  kwargs = cfg_lib.PPOConfig().brax_kwargs()
  assert set(kwargs) <= set(inspect.signature(ppo_train.train).parameters), kwargs
  assert set(kwargs) | set(cfg_lib.NOT_BRAX_FIELDS) == set(cfg_lib.PPOConfig().to_json())


def test_an_indivisible_split_over_devices_is_refused_with_the_field_and_the_fix():
  ppo = cfg_lib.PPOConfig(num_envs=15, batch_size=15, num_minibatches=1)
  cfg_lib.check_split_over_devices(ppo, 1, "devices brax splits it over")  # one device takes any size
  cfg_lib.check_split_over_devices(ppo, 5, "devices brax splits it over")
  with pytest.raises(ValueError, match=r"PPOConfig.num_envs = 15 is not divisible by the 2 devices brax splits it "
                                       r"over; set --set ppo.num_envs=<a multiple of 2>"):
    cfg_lib.check_split_over_devices(ppo, 2, "devices brax splits it over")
  with pytest.raises(ValueError, match=r"PPOConfig.batch_size = 6 .* 4 devices"):
    cfg_lib.check_split_over_devices(cfg_lib.PPOConfig(num_envs=8, batch_size=6, num_minibatches=4), 4, "devices")
