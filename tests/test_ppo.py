"""PPO and env configuration: every field's range checked at construction (issue 39), the split over devices, and
the saved configs of the committed policies and of older run folders still loading. No jit, no training."""

import json
import math

import pytest

from dfm_jax.learning import config as cfg_lib
from dfm_jax.learning import policy as policy_lib


@pytest.mark.parametrize("field,value,expected", [
    ("learning_rate", math.nan, "finite"), ("learning_rate", math.inf, "finite"), ("learning_rate", -1.0, "> 0"),
    ("learning_rate", 0.0, "> 0"), ("discounting", 2.0, "0 < value <= 1"), ("discounting", 0.0, "0 < value <= 1"),
    ("gae_lambda", -0.1, "0 <= value <= 1"), ("entropy_cost", math.inf, "finite"),
    ("num_envs", 0, "integer >= 1"), ("num_envs", -16, "integer >= 1"), ("num_minibatches", 0, "integer >= 1"),
    ("unroll_length", 0, "integer >= 1"), ("num_timesteps", 0, "integer >= 1"), ("batch_size", 0, "integer >= 1"),
    ("num_updates_per_batch", 0, "integer >= 1"), ("max_grad_norm", math.nan, "finite"),
    ("clipping_epsilon", 0.0, "> 0"), ("num_evals", 1, ">= 2"), ("network_precision", "bf16", "expected one of"),
    ("learning_rate_schedule", "COSINE", "expected one of")])
def test_every_ppo_field_out_of_range_is_refused_with_its_name(field, value, expected):
  with pytest.raises(cfg_lib.ConfigError, match=rf"PPOConfig.{field}: found .*{expected}"):
    cfg_lib.PPOConfig().replace(**{field: value})


@pytest.mark.parametrize("changes,match", [
    ({"noise_level": -1.0}, "noise_level: found -1.0; expected >= 0"),
    ({"noise_level": math.inf}, "noise_level: found inf; expected a finite number"),
    ({"noise": cfg_lib.NoiseScales(joint_vel=math.nan)}, "NoiseScales.joint_vel"),
    ({"reward_scales": cfg_lib.RewardScales(torque=math.inf)}, "RewardScales.torque"),
    ({"action_scale": 0.0}, "action_scale: found 0.0; expected > 0"), ({"sim_dt": -0.0025}, "sim_dt"),
    ({"episode_length": 0}, "episode_length: found 0"), ({"zero_command_prob": 1.5}, "zero_command_prob"),
    ({"head_pitch_cmd_min": 0.5}, "head_pitch_cmd_min = 0.5 is above"), ({"reset_pool_size": -1}, "reset_pool_size"),
    ({"physics_impl": "bullet"}, "physics_impl")])
def test_env_fields_out_of_range_are_refused(changes, match):
  with pytest.raises(cfg_lib.ConfigError, match=match):
    cfg_lib.DanceEnvConfig().replace(**changes)


def test_batch_that_does_not_cover_the_envs_is_refused():
  with pytest.raises(cfg_lib.ConfigError, match="batch_size \\* num_minibatches = 12 must be a multiple of"):
    cfg_lib.PPOConfig(num_envs=8, batch_size=3, num_minibatches=4)


def test_an_indivisible_split_over_devices_is_refused_with_the_field_and_the_fix():
  ppo = cfg_lib.PPOConfig(num_envs=15, batch_size=15, num_minibatches=1)
  cfg_lib.check_split_over_devices(ppo, 1, "local devices")  # one device takes any size
  cfg_lib.check_split_over_devices(ppo, 5, "local devices")
  with pytest.raises(cfg_lib.ConfigError, match=r"PPOConfig.num_envs = 15 is not divisible by the 2 local devices; "
                                                r"set --set ppo.num_envs=<a multiple of 2>"):
    cfg_lib.check_split_over_devices(ppo, 2, "local devices")
  with pytest.raises(cfg_lib.ConfigError, match=r"PPOConfig.batch_size = 6 .* 4 devices"):
    cfg_lib.check_split_over_devices(cfg_lib.PPOConfig(num_envs=8, batch_size=6, num_minibatches=4), 4, "devices")


def test_fast_settings_are_the_defaults_and_cpu_resolves_to_mjx_jax():
  env, ppo = cfg_lib.DanceEnvConfig(), cfg_lib.PPOConfig()
  assert env.reset_pool_refill == "iteration" and ppo.network_precision == "tensorfloat32"
  resolved, line = cfg_lib.resolve_physics_impl(env)
  assert resolved.physics_impl == "jax" and line.startswith("physics: MJX-JAX (no GPU")  # The tests run on CPU.
  assert cfg_lib.resolve_physics_impl(env.replace(physics_impl="jax"))[0].physics_impl == "jax"
  # The pool: a quarter of the envs (2048 at 8192, the size measured), a multiple of the devices that share it.
  assert cfg_lib.reset_pool_for(env, 8192).reset_pool_size == 2048
  assert cfg_lib.reset_pool_for(env, 20, num_devices=8).reset_pool_size == 8
  assert cfg_lib.reset_pool_for(env.replace(reset_pool_size=5), 8192).reset_pool_size == 5


def test_committed_policies_configs_load_with_the_values_they_trained_with():
  folders = sorted(p.parent for p in policy_lib.POLICIES_DIR.rglob(policy_lib.ENV_CONFIG_FILE))
  assert folders
  for folder in folders:
    saved_env = json.loads((folder / policy_lib.ENV_CONFIG_FILE).read_text())
    env = cfg_lib.DanceEnvConfig.from_json(saved_env)
    # A field the file lacks (saved before it existed) loads as what that policy trained with, not today's default.
    want = {**cfg_lib.LEGACY_ENV_DEFAULTS, "reset_pool_size": 0, **saved_env}
    assert (env.physics_impl, env.reset_pool_refill, env.reset_pool_size) == (
        "jax", want["reset_pool_refill"], want["reset_pool_size"]), folder
    if (folder / "train_config.json").exists():
      saved = json.loads((folder / "train_config.json").read_text())
      ppo = cfg_lib.PPOConfig.from_json(saved["ppo"], str(folder))
      assert ppo.network_precision == "highest" and ppo.num_envs == saved["ppo"]["num_envs"]


def test_retired_ppo_fields_load_when_they_meant_what_the_trainer_does():
  saved = {**cfg_lib.PPOConfig().to_json(), "trainer": "brax", "bootstrap_on_timeout": False,
           "num_resets_per_eval": 0}
  assert cfg_lib.PPOConfig.from_json(saved) == cfg_lib.PPOConfig()
  with pytest.raises(cfg_lib.ConfigError, match="x.json: PPOConfig.bootstrap_on_timeout = True is no longer"):
    cfg_lib.PPOConfig.from_json({**saved, "bootstrap_on_timeout": True}, "x.json")
  with pytest.raises(cfg_lib.ConfigError, match="x.json: unknown PPOConfig fields \\['typo'\\]"):
    cfg_lib.PPOConfig.from_json({"typo": 1}, "x.json")
  with pytest.raises(cfg_lib.ConfigError, match="x.json: PPOConfig.num_envs: found 'many'"):
    cfg_lib.PPOConfig.from_json({"num_envs": "many"}, "x.json")
