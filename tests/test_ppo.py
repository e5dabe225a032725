"""brax PPO's configuration: PPOConfig's keyword arguments and the split over devices. That brax's PPO learns the tiny
task is tested in test_train_dance.py, which owns the tiny training run."""

import inspect

import pytest
from brax.training.agents.ppo import train as ppo_train

from dfm_jax.learning import config as cfg_lib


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
