"""The scaling benchmark's pieces (issue #41): larger reference tables repeat the synthetic clips exactly, and bad
sizes are refused before anything is built. The sweep itself runs on the GPU (experiments/RESULTS.md, "Scaling")."""

import numpy as np
import pytest

from dfm_jax.experiments import bench_scaling
from dfm_jax.learning import config as cfg_lib


def test_a_larger_table_repeats_the_distinct_clips(monkeypatch):
  monkeypatch.setattr(bench_scaling, "SYNTHETIC_DISTINCT", 2)
  bench_scaling.table_for.cache_clear()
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
