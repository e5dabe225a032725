"""`dfm_jax.overrides` on the real configs: values parsed by the declared type, nested fields, errors that name the
path and the accepted names, the configs' own validation still applied, originals untouched; and train_dance's
`--set` rejecting a typo before it creates the run folder. No jit, no training."""

import dataclasses
import re

import pytest

from dfm_jax import overrides
from dfm_jax.inference.runtime import RuntimeConfig
from dfm_jax.learning import config as cfg_lib
from dfm_jax.representation import PAEConfig


@pytest.fixture
def sections():
  return {"env": cfg_lib.DanceEnvConfig(), "ppo": cfg_lib.PPOConfig(), "network": cfg_lib.NetworkConfig()}


def test_values_parsed_by_declared_type(sections):
  got = overrides.apply_all(sections, ["ppo.num_envs=8192", "ppo.batch_size=2048", "env.action_scale=0.3",
                                       "ppo.normalize_observations=false", "env.action_mode=home",
                                       "network.hidden=512,256", "ppo.num_timesteps=1e8"])
  assert got["ppo"].num_envs == 8192 and type(got["ppo"].num_envs) is int
  assert got["ppo"].num_timesteps == 100_000_000 and type(got["ppo"].num_timesteps) is int
  assert got["env"].action_scale == 0.3 and type(got["env"].action_scale) is float
  assert got["ppo"].normalize_observations is False
  assert got["env"].action_mode == "home"
  assert got["network"].hidden == (512, 256)
  assert got["env"].conditioning == "dfm"  # Untouched fields keep the paper's defaults.
  assert got["ppo"].learning_rate == cfg_lib.PPOConfig().learning_rate


@pytest.mark.parametrize("text,expected", [("true", True), ("Yes", True), ("1", True), ("on", True),
                                           ("false", False), ("NO", False), ("0", False), ("off", False)])
def test_bool_spellings(text, expected):
  assert overrides.apply(cfg_lib.PPOConfig(), "run_evals", text).run_evals is expected


def test_int_is_exact_and_float_accepts_exponents():
  big = 2**60 + 1  # float() would round it.
  assert overrides.apply(cfg_lib.PPOConfig(), "seed", str(big)).seed == big
  assert overrides.apply(cfg_lib.PPOConfig(), "learning_rate", "3e-4").learning_rate == pytest.approx(3e-4)
  assert overrides.apply(cfg_lib.DanceEnvConfig(), "episode_length", "1000").episode_length == 1000


def test_tuples_any_length_and_fixed_length():
  for text in ("64", "(128, 64, 32)", "[8,8]"):
    hidden = overrides.apply(PAEConfig(), "hidden", text).hidden
    assert hidden == tuple(int(w) for w in text.strip("()[]").split(","))
  runtime = overrides.apply(RuntimeConfig(), "speed_range", "0.4,1.6")
  assert runtime.speed_range == (0.4, 1.6) and all(type(v) is float for v in runtime.speed_range)
  with pytest.raises(ValueError, match=r"speed_range=0\.4: expected 2 comma-separated values, found 1"):
    overrides.apply(RuntimeConfig(), "speed_range", "0.4")
  with pytest.raises(ValueError, match="network.hidden=64,x: expected comma-separated values of type int"):
    overrides.apply_all({"network": cfg_lib.NetworkConfig()}, ["network.hidden=64,x"])


def test_nested_fields(sections):
  got = overrides.apply_all(sections, ["env.reward_scales.torque=-0.002", "env.noise.joint_vel=0.5"])
  assert got["env"].reward_scales.torque == -0.002
  assert got["env"].noise.joint_vel == 0.5
  assert got["env"].reward_scales.action_rate == cfg_lib.RewardScales().action_rate
  runtime = overrides.apply(RuntimeConfig(), "gravity_filter.time_constant_s", "0.25")
  assert runtime.gravity_filter.time_constant_s == 0.25


def test_later_assignment_wins(sections):
  got = overrides.apply_all(sections, ["env.action_scale=0.3", "env.action_scale=0.4"])
  assert got["env"].action_scale == 0.4


def test_originals_unchanged(sections):
  before = {name: dataclasses.asdict(c) for name, c in sections.items()}
  got = overrides.apply_all(sections, ["env.reward_scales.torque=-0.5", "ppo.seed=7", "network.hidden=8"])
  assert {name: dataclasses.asdict(c) for name, c in sections.items()} == before
  assert got["env"] is not sections["env"] and got["env"].reward_scales is not sections["env"].reward_scales
  assert sections["env"].reward_scales.torque == -0.001
  with pytest.raises(dataclasses.FrozenInstanceError):
    got["ppo"].seed = 3  # type: ignore[misc]


def test_unknown_field_names_path_and_accepted_fields(sections):
  with pytest.raises(ValueError) as err:
    overrides.apply_all(sections, ["ppo.num_env=8"])
  msg = str(err.value)
  assert "ppo.num_env" in msg and "PPOConfig has no field 'num_env'" in msg and "'num_envs'" in msg
  with pytest.raises(ValueError) as err:
    overrides.apply_all(sections, ["env.reward_scales.torq=-1"])
  msg = str(err.value)
  assert "env.reward_scales.torq" in msg and "RewardScales" in msg and "'torque'" in msg


def test_unknown_section_lists_sections(sections):
  with pytest.raises(ValueError, match=r"unknown section 'pae'; expected one of \['env', 'network', 'ppo'\]"):
    overrides.apply_all(sections, ["pae.window=50"])


@pytest.mark.parametrize("item,pattern", [
    ("ppo.num_envs=many", r"--set ppo.num_envs=many: expected a value of type int"),
    ("ppo.num_envs=8.5", r"--set ppo.num_envs=8.5: expected a value of type int"),
    ("env.action_scale=big", r"--set env.action_scale=big: expected a value of type float"),
    ("ppo.run_evals=maybe", r"--set ppo.run_evals=maybe: expected a value of type bool"),
    ("ppo.num_envs", r"--set ppo.num_envs: expected SECTION.FIELD=VALUE"),
    ("ppo=3", r"--set ppo=3: expected SECTION.FIELD=VALUE"),
    ("env.reward_scales=1", r"--set env.reward_scales: is a section; expected one of its fields"),
    ("env.action_scale.x=1", r"'env.action_scale' is not a section"),
])
def test_bad_values_and_forms(sections, item, pattern):
  with pytest.raises(ValueError, match=pattern):
    overrides.apply_all(sections, [item])


def test_config_validation_still_runs(sections):
  with pytest.raises(ValueError, match=r"DanceEnvConfig.conditioning: found 'bogus'"):
    overrides.apply_all(sections, ["env.conditioning=bogus"])
  with pytest.raises(ValueError, match="PPOConfig: batch_size"):
    overrides.apply_all(sections, ["ppo.num_envs=3000"])
  with pytest.raises(ValueError, match="NetworkConfig.hidden"):
    overrides.apply_all(sections, ["network.hidden=64,0"])
  with pytest.raises(ValueError, match="PAEConfig.window must be >= 4"):
    overrides.apply(PAEConfig(), "window", "2")


def test_train_dance_rejects_unknown_field_before_creating_run(tmp_path, capsys):
  from dfm_jax.experiments import train_dance  # pylint: disable=import-outside-toplevel
  out = tmp_path / "run"
  with pytest.raises(SystemExit) as exit_info:
    train_dance.main(["--set", "ppo.bogus=1", "--out", str(out)])
  assert exit_info.value.code == 2  # argparse's usage error.
  err = capsys.readouterr().err
  assert "--set ppo.bogus" in err and "PPOConfig has no field 'bogus'" in err and "'num_envs'" in err
  assert not out.exists()


def test_encode_sections_apply_after_explicit_flags(tmp_path):
  from dfm_jax.experiments import encode  # pylint: disable=import-outside-toplevel
  args = encode.parse_args(["--out", str(tmp_path / "run"), "--iterations", "20", "--noise", "0.3", "--set",
                            "pae.iterations=30", "fld.noise=0.2", "dfm.seed=4", "pae.hidden=16,16"])
  configs = encode.model_configs(args)
  assert {n: c.iterations for n, c in configs.items()} == {"dfm": 30, "fld": 30}  # --set after the flag.
  assert configs["dfm"].noise == 0.3 and configs["fld"].noise == 0.2
  assert configs["dfm"].seed == 4 and configs["fld"].seed == 0
  assert configs["dfm"].hidden == configs["fld"].hidden == (16, 16)
  assert configs["dfm"].forecast_steps == 0 and configs["fld"].forecast_steps == 100
  assert encode.model_configs(encode.parse_args(["--out", "x", "--set", "fld.forecast_steps=50"]))[
      "fld"].forecast_steps == 50


@pytest.mark.parametrize("item,pattern", [
    ("pae.forecast_steps=5", "differ per model"),
    ("pae.windw=50", "PAEConfig has no field 'windw'"),
    ("ppo.seed=1", r"unknown section 'ppo'; expected one of \['dfm', 'fld', 'pae'\]"),
    ("fld.forecast_sample_steps=500", "PAEConfig.forecast_sample_steps must be in"),
])
def test_encode_bad_override_fails_before_run_folder(tmp_path, capsys, item, pattern):
  from dfm_jax.experiments import encode  # pylint: disable=import-outside-toplevel
  out = tmp_path / "run"
  with pytest.raises(SystemExit) as exit_info:
    encode.main(["--out", str(out), "--set", item])
  assert exit_info.value.code == 2
  assert re.search(pattern, capsys.readouterr().err)
  assert not out.exists()


def _parse_error(parse, argv) -> None:
  with pytest.raises(SystemExit) as exit_info:
    parse(argv)
  assert exit_info.value.code == 2


def test_other_entry_points_parse_their_sections(tmp_path, capsys):
  from dfm_jax.experiments import bench_encoder, sim2sim, transitions  # pylint: disable=import-outside-toplevel
  out = str(tmp_path / "run")
  cfg = bench_encoder.parse_args(["--window", "50", "--set", "pae.window=60", "pae.batch_size=8"]).config
  assert (cfg.window, cfg.batch_size) == (60, 8)
  runtime = sim2sim.parse_args(["--out", out, "--set", "runtime.gravity_filter.time_constant_s=0.25",
                                "runtime.speed_range=0.4,1.6"]).runtime_config
  assert runtime.gravity_filter.time_constant_s == 0.25 and runtime.speed_range == (0.4, 1.6)
  args = transitions.parse_args(["--out", out, "--set", "env.noise_level=1", "env.tilt_limit_rad=1.0"])
  got = transitions._env_overrides(args, cfg_lib.DanceEnvConfig(conditioning="deepmimic", noise_level=0.0))
  assert (got.noise_level, got.tilt_limit_rad, got.conditioning) == (1.0, 1.0, "deepmimic")
  for parse, argv, pattern in [
      (bench_encoder.parse_args, ["--set", "pae.forecast_steps=3"], "--fld-forecast-steps"),
      (bench_encoder.parse_args, ["--set", "env.window=3"], "unknown section 'env'"),
      (sim2sim.parse_args, ["--out", out, "--set", "runtime.speed_range=2"], "expected 2 comma-separated"),
      (sim2sim.parse_args, ["--out", out, "--set", "runtime.gravity_filter.tau=1"], "GravityFilterConfig has no"),
      (transitions.parse_args, ["--out", out, "--set", "env.conditioning=bogus"], "conditioning: found 'bogus'"),
      (transitions.parse_args, ["--out", out, "--set", "env.noise_level"], "expected SECTION.FIELD=VALUE"),
  ]:
    _parse_error(parse, argv)
    assert pattern in capsys.readouterr().err
  assert not (tmp_path / "run").exists()
