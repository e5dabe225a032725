"""`--robot mit_humanoid` through export_bundle, latency and sim2sim with the humanoid's committed DFM policy, at tiny
sizes; and the refusal of another robot's policy or bundle: one line naming the flag or file, nothing written."""

import json
import os
import pathlib
import subprocess
import sys

import mujoco
import numpy as np
import pytest

from dfm_jax import readers, robots
from dfm_jax.experiments import export_bundle, latency, sim2sim
from dfm_jax.inference import bundle as bundle_lib
from dfm_jax.inference import imu, runtime
from dfm_jax.learning import config as config_lib
from dfm_jax.learning import policy as policy_lib

HUMANOID = "mit_humanoid"


@pytest.fixture(scope="module")
def humanoid_bundle(tmp_path_factory):
  """The humanoid's committed PAE and DFM policy exported to a temporary bundle (a few seconds, no jax compile)."""
  path = tmp_path_factory.mktemp("bundle") / "humanoid.npz"
  assert export_bundle.main(["--robot", HUMANOID, "--out", str(path)]) == 0
  return path


def _refused(err: str, *names: str) -> None:
  assert "Traceback" not in err and all(n in err for n in names), err


def test_humanoid_bundle_acts_with_its_18_joints(humanoid_bundle):
  spec = robots.load_robot(HUMANOID)
  b = bundle_lib.load_bundle(humanoid_bundle, HUMANOID)
  assert b.robot == HUMANOID and b.header["joint_names"] == list(spec.joint_names)
  assert "walk_0.6" in b.dance_names and b.policy.action_size == spec.num_joints == 18
  controller = runtime.DanceController(bundle_lib.load_bundle(humanoid_bundle))  # the robot comes from the header
  assert controller.config.gravity_filter == imu.GravityFilterConfig.for_robot(spec)  # robot.json's imu_filter
  assert controller.play("walk_0.6").accepted
  q = spec.home_qpos.copy()
  for _ in range(3):
    q = controller.step(runtime.SensorReading(q, np.zeros(18), np.ones(len(spec.feet)), np.array([0, 0, 9.81]),
                                              np.zeros(3)))
  assert controller.status.mode == "dancing" and not controller.status.faults
  assert q.shape == (18,) and np.all(q >= spec.joint_lower - 1e-6) and np.all(q <= spec.joint_upper + 1e-6)
  with pytest.raises(readers.FileFormatError, match="field 'robot': found 'mit_humanoid'; expected 'aibo'"):
    bundle_lib.load_bundle(humanoid_bundle, "aibo")


def test_humanoid_latency_writes_its_summary(humanoid_bundle, tmp_path, run_in_fresh_process):
  out = tmp_path / "lat"
  # As a user runs it: the module limits NumPy to one BLAS thread before NumPy loads, which in this process (NumPy
  # loaded long before) it cannot, and BLAS threads sharing the one pinned core made 40 steps take 75 s.
  run_in_fresh_process(["-m", "dfm_jax.experiments.latency", "--robot", HUMANOID, "--bundle", str(humanoid_bundle),
                        "--steps", "40", "--out", str(out)], tmp_path)
  summary = json.loads((out / "summary.json").read_text())
  assert summary["robot"] == HUMANOID and summary["joints"] == 18 and summary["all"]["samples"] == 40
  assert 0 < summary["all"]["median_ms"] <= summary["all"]["max_ms"]


def test_humanoid_sim2sim_writes_its_summary(humanoid_bundle, tmp_path):
  out = tmp_path / "s2s"
  assert sim2sim.main(["--robot", HUMANOID, "--bundle", str(humanoid_bundle), "--dances", "walk_0.6",
                       "--seconds", "0.1", "--out", str(out)]) == 0
  summary = json.loads((out / "summary.json").read_text())
  assert summary["robot"] == HUMANOID and summary["dances"] == ["walk_0.6"] and summary["steps_per_dance"] == 10
  assert np.isfinite(summary["mujoco_mae_rad"]) and np.isfinite(summary["mjx_mae_rad"])
  assert summary["control_step_ms"]["samples"] == 9 and (out / "tracking.png").is_file()


def _reset_state(sim: sim2sim.MujocoRobot, track) -> tuple[np.ndarray, np.ndarray]:
  """(qpos, qvel) as `DanceEnv.reset_to` at frame 0: home root, the dance's first pose, the lowest foot on the floor."""
  m, d = sim.model, sim.data
  qpos, qvel = m.key("home").qpos.copy(), np.zeros(m.nv)
  qpos[sim.qadr], qvel[sim.dadr] = track.qpos[0], track.qvel[0]
  d.qpos[:] = qpos
  mujoco.mj_kinematics(m, d)
  feet = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f) for f in sim.spec.feet]
  qpos[2] -= min(d.geom_xpos[f, 2] - m.geom_size[f, 0] for f in feet)
  return qpos, qvel


def _gaits_in_mujoco(bundle_path: str, tilt_limit: float) -> dict:
  """{run: [fell, mean gravity error]}: the default gaits for 5 s with the robot's filter, the jog for 1.5 s with
  aibo's (the runtime's defaults), each as sim2sim's MuJoCo side from the env's reset state."""
  b = bundle_lib.load_bundle(bundle_path)
  tracks = {t.name: t for t in b.dances}
  runs = [(d, d, None, 500) for d in robots.load_robot(HUMANOID).figures.sim2sim_dances] + [
      ("jog_1.2 aibo filter", "jog_1.2", runtime.RuntimeConfig(), 150)]
  out = {}
  for label, dance, config, steps in runs:
    qpos0, qvel0 = _reset_state(sim2sim.MujocoRobot(b.spec.scene, b.spec), tracks[dance])
    _, fallen, _, g_err = sim2sim.mujoco_rollout(b, b.spec.scene, dance, 1.0, steps, qpos0, qvel0, tilt_limit,
                                                 config)
    out[label] = [bool(fallen.any()), float(g_err.mean())]
  return out


def test_humanoid_gravity_estimate_keeps_its_default_gaits_up_for_5_s(humanoid_bundle):
  """With aibo's filter (its start taken from one mid-stride reading, tau 0.5 s) the humanoid fell within 1 s on every
  default gait; with its robot.json's it stays up. In a subprocess with one BLAS thread, as sim2sim runs: this
  process's multi-threaded BLAS makes the controller about 5 times slower on 2 busy cores."""
  tilt = config_lib.DanceEnvConfig(robot=HUMANOID).tilt_limit_rad
  code = (f"import json, sys; sys.path.insert(0, {str(pathlib.Path(__file__).parent)!r}); "
          f"import {pathlib.Path(__file__).stem} as t; print(json.dumps(t._gaits_in_mujoco(sys.argv[1], {tilt})))")
  env = dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1", MKL_NUM_THREADS="1")
  done = subprocess.run([sys.executable, "-c", code, str(humanoid_bundle)], env=env, capture_output=True, text=True,
                        check=False, timeout=300)
  assert done.returncode == 0, done.stderr
  runs = json.loads(done.stdout.strip().splitlines()[-1])
  assert runs.pop("jog_1.2 aibo filter")[0], "the check no longer tells the two filters apart"
  assert sorted(runs) == sorted(robots.load_robot(HUMANOID).figures.sim2sim_dances)
  for dance, (fell, gravity_error) in runs.items():
    assert not fell and gravity_error < 0.05, (dance, fell, gravity_error)


def test_another_robots_policy_is_refused(tmp_path, capsys):
  aibo_policy = policy_lib.committed_dir("aibo") / "dfm"
  with pytest.raises(SystemExit) as e:
    sim2sim.parse_args(["--robot", HUMANOID, "--policy", str(aibo_policy), "--out", str(tmp_path / "s")])
  assert e.value.code == 2
  _refused(capsys.readouterr().err, f"--policy {aibo_policy}", "'aibo'", f"'{HUMANOID}'", "--robot")
  with pytest.raises(SystemExit) as e:
    export_bundle.main(["--robot", HUMANOID, "--policy", str(aibo_policy), "--out", str(tmp_path / "b.npz")])
  assert e.value.code == 2
  _refused(capsys.readouterr().err, f"--policy {aibo_policy}", "'aibo'", f"'{HUMANOID}'", "train_dance --robot")
  assert not list(tmp_path.iterdir())


def test_another_robots_bundle_is_refused(humanoid_bundle, tmp_path, capsys):
  with pytest.raises(SystemExit) as e:
    latency.main(["--robot", HUMANOID, "--bundle", str(bundle_lib.COMMITTED_BUNDLE), "--out", str(tmp_path / "l")])
  assert e.value.code == 2
  err = capsys.readouterr().err
  _refused(err, "--bundle", str(bundle_lib.COMMITTED_BUNDLE), "field 'robot'", "found 'aibo'",
           f"expected '{HUMANOID}'", f"export_bundle --robot {HUMANOID}")
  assert len(err.strip().splitlines()) == 1
  assert sim2sim.main(["--bundle", str(humanoid_bundle), "--seconds", "0.1", "--out", str(tmp_path / "s")]) == 2
  _refused(capsys.readouterr().err, str(humanoid_bundle), f"found '{HUMANOID}'", "expected 'aibo'")
  assert not list(tmp_path.iterdir())
