"""The physics options of the speed study (DanceEnvConfig solver_iterations, integrator, self_collision_contacts) and
bench_physics: each variant must build the model it names, bad options must name the field, and the open-loop
playback must follow the reference and measure drift between variants."""

import json
import re

import mujoco
import numpy as np
import pytest

from dfm_jax import robots
from dfm_jax.experiments import bench_physics
from dfm_jax.learning import config as cfg_lib
from dfm_jax.learning import env as env_lib
from dfm_jax.learning import tiny


def _model(variant: str) -> mujoco.MjModel:
  return env_lib.load_model(cfg_lib.DanceEnvConfig(**bench_physics.VARIANTS[variant]))


def test_paper_variant_is_the_scene_xml():
  m = _model("paper")
  xml = mujoco.MjModel.from_xml_path(cfg_lib.DanceEnvConfig().scene_xml)
  assert (m.npair, m.opt.iterations, m.opt.integrator) == (xml.npair, xml.opt.iterations, xml.opt.integrator)
  assert (m.npair, m.opt.iterations, m.opt.integrator) == (18, 2, mujoco.mjtIntegrator.mjINT_IMPLICITFAST)
  assert m.opt.timestep == pytest.approx(0.0025)


def test_each_variant_builds_the_model_it_names():
  m = _model("all_three")
  names = {m.pair(i).name for i in range(m.npair)}
  assert m.npair == 6 and not any(n.startswith("selfcol_") for n in names)  # 4 paws and 2 fall pairs remain.
  assert (m.opt.iterations, m.opt.integrator) == (1, mujoco.mjtIntegrator.mjINT_EULER)
  assert _model("iterations_1").npair == 18 and _model("euler").opt.iterations == 2
  assert _model("physics_200hz").opt.timestep == pytest.approx(0.005)
  assert cfg_lib.DanceEnvConfig(**bench_physics.VARIANTS["physics_200hz"]).n_substeps == 2


@pytest.mark.parametrize("field, value, expected", [("integrator", "rk5", "expected one of ('euler', 'implicitfast')"),
                                                    ("solver_iterations", -1, "expected >= 1, or 0")])
def test_bad_physics_options_name_the_field(field, value, expected):
  with pytest.raises(ValueError, match=rf"DanceEnvConfig\.{field}: found .*{re.escape(expected)}"):
    cfg_lib.DanceEnvConfig(**{field: value})


def test_drift_counts_only_steps_before_either_fall():
  q_paper = np.zeros((2, 3, 14))
  q = q_paper + 0.1
  q[1, 2] = 5.0  # After clip 1 fell in the variant: not counted.
  ended = np.array([[False, False, False], [False, False, True]])
  assert bench_physics.drift(q, ended, q_paper, np.zeros_like(ended)) == pytest.approx(0.1)
  assert bench_physics.drift(q_paper, ended, q_paper, ended) == 0.0


@pytest.mark.slow
def test_playback_tracks_the_reference_and_measures_drift_from_the_paper_physics():
  paper = tiny.tiny_env("deepmimic")
  fast = tiny.tiny_env("deepmimic", **bench_physics.VARIANTS["all_three"])
  q, q_ref, ended = bench_physics.playback(paper, 5)
  clips = paper.table.q_ref.shape[0]
  assert q.shape == q_ref.shape == (clips, 5, 14) and ended.shape == (clips, 5)
  np.testing.assert_allclose(q_ref, np.asarray(paper.table.q_ref)[:, 1:6])
  assert not ended.any() and np.abs(q - q_ref).mean() < 0.1  # PD playback of a gentle sine stays close.
  q_fast, _, ended_fast = bench_physics.playback(fast, 5)
  assert np.isfinite(q_fast).all() and not ended_fast.any()
  assert 0.0 < bench_physics.drift(q_fast, ended_fast, q, ended) < 0.05


@pytest.mark.slow
def test_main_writes_the_paper_variant_by_a_smoke_call(tmp_path):
  # One variant at the smallest size: each variant runs the same code with its own programs (minutes to compile on
  # CPU); the drift between variants is tested on the tiny env above. On the humanoid, so that --robot's path (its
  # scene, trunk and library) runs; aibo's playback is the tiny env's above.
  out = tmp_path / "bench_physics.json"
  assert bench_physics.main(["--out", str(out), "--envs", "2", "--steps", "1", "--repeats", "1",
                             "--playback-steps", "2", "--variants", "paper", "--robot", "mit_humanoid"]) == 0
  results = json.loads(out.read_text())
  assert (results["envs"], results["steps"], results["playback_steps"]) == (2, 1, 2)
  assert results["robot"] == "mit_humanoid" and results["playback_clips"] == 42
  assert set(results["variants"]) == {"paper"}
  paper = results["variants"]["paper"]
  substeps = robots.load_robot("mit_humanoid").n_substeps
  assert paper["changes"] == {} and paper["n_substeps"] == substeps and paper["speedup"] == 1.0
  assert paper["playback_drift_rad"] == 0.0 and 0.0 <= paper["playback_fell_share"] <= 1.0
  assert 0.0 < paper["playback_tracking_mae_rad"] < 0.1
  assert paper["env_steps_per_s"] > 0 and np.isfinite(paper["compile_s"])
  assert paper["physics_steps_per_s"] == pytest.approx(substeps * paper["env_steps_per_s"])


def test_main_needs_the_paper_variant(capsys):
  with pytest.raises(SystemExit):
    bench_physics.main(["--out", "unused.json", "--variants", "euler"])
  assert "expected 'paper' among them" in capsys.readouterr().err
