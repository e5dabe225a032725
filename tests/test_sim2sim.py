"""Sim-to-sim: the exported controller in plain MuJoCo vs the policy in MJX, at a tiny size."""

import json

import numpy as np
import pytest

from dfm_jax.experiments import sim2sim


def test_tracking_mae_stops_at_first_fall():
  q = np.zeros((4, 14))
  q_ref = np.ones((4, 14))
  q_ref[2:] = 5.0
  assert sim2sim.tracking_mae(q, q_ref, np.array([False, False, True, True])) == pytest.approx(1.0)
  assert sim2sim.tracking_mae(q, q_ref, np.zeros(4, bool)) == pytest.approx(3.0)


@pytest.mark.slow
def test_tiny_sim2sim_runs(tmp_path):
  assert sim2sim.main(["--out", str(tmp_path), "--tiny", "--seconds", "0.5", "--dances", "head_bob"]) == 0
  s = json.loads((tmp_path / "summary.json").read_text())
  assert np.isfinite(s["mujoco_mae_rad"]) and np.isfinite(s["mjx_mae_rad"])
  assert s["control_step_ms"]["median"] > 0 and s["control_step_ms"]["samples"] == 49
  # Same initial state, same policy, same reference: the two simulators agree closely over 0.5 s.
  assert s["within_tolerance"], s


def test_missing_models_say_so(capsys, tmp_path):
  missing = tmp_path / "nothing_here"
  assert sim2sim.main(["--out", str(tmp_path / "out"), "--pae", str(missing), "--policy", str(missing),
                       "--bundle", str(missing)]) == 2
  err = capsys.readouterr().err
  assert str(missing) in err and "python -m" in err
