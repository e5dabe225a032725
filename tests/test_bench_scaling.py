"""The scaling benchmark's pieces (issue #41): larger reference tables repeat the synthetic clips exactly, and bad
sizes are refused before anything is built. The sweep itself runs on the GPU (experiments/RESULTS.md, "Scaling")."""

import json

import numpy as np
import pytest

from dfm_jax.experiments import bench_scaling
from dfm_jax.learning import config as cfg_lib


@pytest.fixture(autouse=True)
def fresh_tables():
  """No table built under a test's settings outlives it."""
  bench_scaling.table_for.cache_clear()
  yield
  bench_scaling.table_for.cache_clear()


def test_a_larger_table_repeats_the_distinct_clips(monkeypatch):
  monkeypatch.setattr(bench_scaling, "SYNTHETIC_DISTINCT", 2)
  cfg = cfg_lib.DanceEnvConfig(conditioning="fld", episode_length=100, fld_start_stride=50)
  small, big = bench_scaling.table_for(2, 2.0, cfg), bench_scaling.table_for(5, 2.0, cfg)
  assert (small.num_clips, big.num_clips, big.num_frames) == (2, 5, 200)
  for name in ("q_ref", "qvel_ref", "q_star", "phase", "amplitude", "loop", "length", "fld_q_star", "fld_latents0"):
    a, b = np.asarray(getattr(small, name)), np.asarray(getattr(big, name))
    np.testing.assert_array_equal(b, a[[0, 1, 0, 1, 0]], err_msg=name)
  np.testing.assert_array_equal(big.fld_starts, small.fld_starts)  # per start frame, not per clip
  assert bench_scaling.table_bytes(big) > 2 * bench_scaling.table_bytes(small)


@pytest.mark.parametrize("argv, says", [(["--envs", "0"], "--envs 0"), (["--clip-seconds", "-1"], "--clip-seconds -1"),
                                        (["--set", "ppo.num_envs=abc"], "num_envs")])
def test_bad_sizes_are_refused_before_anything_is_built(argv, says, tmp_path, capsys):
  with pytest.raises(SystemExit) as e:
    bench_scaling.main(["--out", str(tmp_path / "s"), *argv])
  err = capsys.readouterr().err
  assert e.value.code == 2 and says in err and "Traceback" not in err
  assert not (tmp_path / "s").exists()


def test_the_benchmarks_tables_take_the_env_configs_robot():
  from dfm_jax import robots  # pylint: disable=import-outside-toplevel
  spec = robots.load_robot("mit_humanoid")
  table = bench_scaling.table_for(3, 1.5, cfg_lib.DanceEnvConfig(robot="mit_humanoid"))
  q = np.asarray(table.q_ref)
  assert q.shape == (3, 150, spec.num_joints) and np.isfinite(np.asarray(table.q_star)).all()
  assert (q >= spec.joint_lower - 1e-6).all() and (q <= spec.joint_upper + 1e-6).all()


def test_a_cut_off_sweep_keeps_its_points_and_resumes_where_it_stopped(monkeypatch, tmp_path, capsys):
  calls = []

  def ppo_point(env_cfg, ppo, network, envs, clips, seconds, repeats):
    if len(calls) == 2 and "cut" in flags:
      raise KeyboardInterrupt  # the device's time limit, mid-sweep
    calls.append((envs, clips, seconds))
    return {"num_envs": envs, "num_clips": clips, "clip_seconds": seconds, "env_steps_per_s": 1000.0 * envs / clips,
            "program_bytes": 1, "table_bytes": 1, "compile_s": 0.0}

  monkeypatch.setattr(bench_scaling, "ppo_point", ppo_point)
  monkeypatch.setattr(bench_scaling, "pae_point", lambda c, s, n, spec: {"num_clips": c, "step_s": 0.001, "bank_bytes": 1})
  monkeypatch.setattr(bench_scaling, "plot", lambda out, rows: out / "scaling.png")
  argv = ["--out", str(tmp_path / "s"), "--envs", "4", "8", "--clips", "2", "3", "--clip-seconds", "2", "--base-envs",
          "4", "--pae-clips", "2"]
  flags = {"cut"}
  with pytest.raises(KeyboardInterrupt):
    bench_scaling.main(argv)
  saved = json.loads((tmp_path / "s" / "summary.json").read_text())
  assert not saved["complete"] and [p["key"] for p in saved["points"]] == [[4, 2, 2.0], [4, 3, 2.0]]
  flags.clear()
  assert bench_scaling.main(argv) == 0
  assert calls == [(4, 2, 2.0), (4, 3, 2.0), (8, 2, 2.0)]  # the shared point ran once, the kept ones not again
  done = json.loads((tmp_path / "s" / "summary.json").read_text())
  assert done["complete"] and [p["num_envs"] for p in done["envs"]] == [4, 8] and done["clips_ratio_last_to_first"] == (
      pytest.approx(2 / 3))
  with pytest.raises(SystemExit) as e:  # other settings do not mix into these points
    bench_scaling.main(argv + ["--set", "ppo.unroll_length=8"])
  assert e.value.code == 2 and "ppo_config" in capsys.readouterr().err
