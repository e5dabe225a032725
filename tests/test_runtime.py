"""The 100 Hz runtime: NumPy PAE/policy against jax, gravity filter, controller behaviour, faults, export."""

import dataclasses
import json
import shutil

import numpy as np
import pytest

import jax
import jax.numpy as jnp

from dfm_jax import robot, robots
from dfm_jax.inference import bundle as bundle_lib
from dfm_jax.experiments import untrained
from dfm_jax.representation import latent_blend
from dfm_jax.inference import imu, runtime
from dfm_jax.inference.numpy_pae import NumpyPAE
from dfm_jax.representation.types import Latents


@pytest.fixture(scope="module")
def tiny():
  return untrained.tiny_bundle()


def _reading(q=None, stamp=None):
  return runtime.SensorReading(q=robot.HOME_QPOS.copy() if q is None else q, qd=np.zeros(14), foot_contact=np.ones(4),
                               accel=np.array([0.0, 0.0, 9.81]), gyro=np.zeros(3), imu_stamp=stamp)


def test_numpy_pae_matches_jax(tiny):
  from dfm_jax import representation as rep
  _, model, _ = tiny
  npm = NumpyPAE.from_model(model)
  windows = robot.HOME_QPOS + 0.3 * np.random.RandomState(0).randn(3, model.config.window, 14).astype(np.float32)
  ref = rep.encode(model, jnp.asarray(windows))
  q_ref = np.asarray(rep.decode(model, ref))[:, -1]
  for i in range(3):
    mine = npm.encode(windows[i])
    theirs = (ref.phase[i], ref.frequency[i], ref.amplitude[i], ref.offset[i])
    np.testing.assert_allclose(latent_blend.wrap_phase(mine[0] - np.asarray(theirs[0])), 0.0, atol=2e-5)
    for a, b in zip(mine[1:], theirs[1:]):
      np.testing.assert_allclose(a, np.asarray(b), rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(npm.decode_last(*theirs), q_ref[i], atol=1e-4)


def test_blend_latents_matches_transitions_blend():
  rng = np.random.RandomState(1)
  a = tuple(rng.uniform(-0.5, 0.5, 8).astype(np.float32) for _ in range(4))
  b = tuple(rng.uniform(-0.5, 0.5, 8).astype(np.float32) for _ in range(4))
  for alpha in (0.0, 0.3, 1.0):
    mine = runtime.blend_latents(a, b, alpha)
    ref = latent_blend.blend(Latents(*a), Latents(*b), alpha)
    for x, y in zip(mine, (ref.phase, ref.frequency, ref.amplitude, ref.offset)):
      np.testing.assert_allclose(x, np.asarray(y), atol=1e-6)


def test_gravity_filter_converges_on_tilted_static_imu():
  tilt = 0.4  # rad about x: gravity in body frame (0, -sin, -cos)
  true_g = np.array([0.0, -np.sin(tilt), -np.cos(tilt)])
  f = imu.GravityFilter(0.01)
  f.gravity = np.array([0.0, 0.0, -1.0])
  f.initialised = True  # Start from the wrong (upright) estimate.
  for _ in range(400):  # 4 s = 8 time constants
    g = f.update(-9.81 * true_g, np.zeros(3))
  np.testing.assert_allclose(g, true_g, atol=1e-3)


def test_gravity_filter_tracks_rotation_with_gyro_alone():
  f = imu.GravityFilter(0.01)
  f.update(np.array([0.0, 0.0, 9.81]), np.zeros(3))
  omega = np.array([0.5, 0.0, 0.0])  # rad/s about body x for 1 s
  for _ in range(100):
    g = f.update(np.full(3, np.nan), omega)  # no accelerometer: pure gyro integration
  angle = 0.5
  # Body rotates +angle about x, so world-down seen in the body frame rotates by -angle.
  np.testing.assert_allclose(g, [0.0, -np.sin(angle), -np.cos(angle)], atol=1e-6)


def test_gravity_filter_rejects_impacts():
  f = imu.GravityFilter(0.01)
  f.update(np.array([0.0, 0.0, 9.81]), np.zeros(3))
  g = f.update(np.array([30.0, 0.0, 9.81]), np.zeros(3))  # |a| ~ 3.2 g: not a gravity reading
  np.testing.assert_allclose(g, [0.0, 0.0, -1.0], atol=1e-12)


def _angle(a, b) -> float:
  return float(np.arccos(np.clip(np.dot(a, b), -1.0, 1.0)))


def test_gravity_filter_upright_start_is_not_captured_by_a_reading_far_off():
  sideways = np.array([9.81, 0.0, 0.0])  # 1 g, but 90 degrees off: a mid-stride reading at a reset.
  captured = imu.GravityFilter(0.01)  # 'first_reading' (aibo's): takes the reading wholesale.
  np.testing.assert_allclose(captured.update(sideways, np.zeros(3)), [-1.0, 0.0, 0.0], atol=1e-12)
  config = imu.GravityFilterConfig(time_constant_s=2.0, accel_tolerance=0.1, start="upright")
  f = imu.GravityFilter(0.01, config)
  g = f.update(sideways, np.zeros(3))
  assert _angle(g, imu.UPRIGHT) == pytest.approx(np.arctan(f.gain / (1.0 - f.gain)), rel=1e-9)  # One gain step.
  for _ in range(5):
    g = f.update(sideways, np.zeros(3))
  assert _angle(g, imu.UPRIGHT) < 0.1  # Six small steps towards the reading, far from captured (pi / 2).
  f.reset()
  assert f.initialised and np.array_equal(f.gravity, imu.UPRIGHT)


def test_gravity_filter_upright_start_converges_at_rest():
  true_g = np.array([0.0, -np.sin(0.4), -np.cos(0.4)])  # Resting 0.4 rad about x.
  f = imu.GravityFilter(0.01, imu.GravityFilterConfig(time_constant_s=2.0, accel_tolerance=0.1, start="upright"))
  for _ in range(1600):  # 16 s = 8 time constants.
    g = f.update(-9.81 * true_g, np.zeros(3))
  np.testing.assert_allclose(g, true_g, atol=1e-3)


def _robot_copy(tmp_path, name: str, imu_filter) -> robots.RobotSpec:
  """robots/<name>/ copied under tmp_path with `imu_filter` in its robot.json (KeyError: without one)."""
  shutil.copytree(robots.ROBOTS_DIR / name, tmp_path / name)
  path = tmp_path / name / robots.ROBOT_FILE
  raw = json.loads(path.read_text())
  raw.pop("imu_filter", None)
  if imu_filter is not KeyError:
    raw["imu_filter"] = imu_filter
  path.write_text(json.dumps(raw))
  return robots.load_robot(name, tmp_path)


def test_gravity_filter_config_comes_from_robot_json_with_defaults(tmp_path, tiny):
  assert robots.IMU_FILTER_FIELDS == tuple(f.name for f in dataclasses.fields(imu.GravityFilterConfig))
  assert robots.load_robot("aibo").imu_filter == ()
  assert imu.GravityFilterConfig.for_robot(robots.load_robot("aibo")) == imu.GravityFilterConfig()
  humanoid = imu.GravityFilterConfig.for_robot(robots.load_robot("mit_humanoid"))
  assert humanoid == imu.GravityFilterConfig(time_constant_s=2.0, accel_tolerance=0.1, start="upright")
  partial = _robot_copy(tmp_path, "mit_humanoid", {"time_constant_s": 1.5})
  assert imu.GravityFilterConfig.for_robot(partial) == imu.GravityFilterConfig(time_constant_s=1.5)
  assert imu.GravityFilterConfig.for_robot(_robot_copy(tmp_path / "none", "mit_humanoid", KeyError)) == (
      imu.GravityFilterConfig())
  b, _, _ = tiny  # aibo's: the controller takes its robot's filter unless given a config.
  assert runtime.DanceController(b).config == runtime.RuntimeConfig()
  given = runtime.RuntimeConfig(gravity_filter=imu.GravityFilterConfig(start="upright"))
  assert runtime.DanceController(b, given).gravity.config.start == "upright"
  with pytest.raises(ValueError, match="GravityFilterConfig.start: found 'sideways'; expected one of first_reading"):
    imu.GravityFilterConfig(start="sideways")


@pytest.mark.parametrize("imu_filter, message", [
    ({"start": "sideways"}, "field 'imu_filter.start': found 'sideways'; expected one of first_reading, upright"),
    ({"accel_tolerance": 1.5}, "field 'imu_filter.accel_tolerance': found 1.5; expected a fraction of g in (0, 1)"),
    ({"time_constant_s": -1.0}, "field 'imu_filter.time_constant_s': found -1.0; expected a number > 0"),
    ({"time_constant_s": "slow"}, "field 'imu_filter.time_constant_s': found 'slow'; expected a finite number"),
    ({"tau": 2.0}, "field 'imu_filter.tau': found 'an unknown field'; remove it or use one of time_constant_s"),
    ([2.0, 0.1], "field 'imu_filter': found [2.0, 0.1]; expected an object with some of time_constant_s"),
])
def test_bad_imu_filter_in_robot_json_names_file_field_and_fix(tmp_path, imu_filter, message):
  with pytest.raises(robots.RobotSpecError) as err:
    _robot_copy(tmp_path, "mit_humanoid", imu_filter)
  assert str(tmp_path / "mit_humanoid" / robots.ROBOT_FILE) in str(err.value) and message in str(err.value)


def test_controller_targets_finite_and_within_limits(tiny):
  b, _, _ = tiny
  c = runtime.DanceController(b)
  assert c.step(_reading()).tolist() == pytest.approx(robot.HOME_QPOS.tolist())  # idle: home
  assert c.status.mode == "idle"
  assert c.play("head_bob").accepted
  rng = np.random.RandomState(0)
  for _ in range(30):
    q = np.clip(robot.HOME_QPOS + 0.5 * rng.randn(14), robot.JOINT_LOWER, robot.JOINT_UPPER)  # Plausible readings.
    qd = np.clip(3 * rng.randn(14), -robot.JOINT_SPEED_LIMIT, robot.JOINT_SPEED_LIMIT)
    t = c.step(runtime.SensorReading(q, qd, rng.rand(4) > 0.5, rng.randn(3) + [0, 0, 9.81], rng.randn(3)))
    assert np.all(np.isfinite(t)) and np.all(t >= robot.JOINT_LOWER - 1e-6) and np.all(t <= robot.JOINT_UPPER + 1e-6)
  assert c.status.mode == "dancing" and c.status.faults == ()


def test_controller_action_mapping_matches_env(tiny):
  """target = clip(q* + action_scale * policy(obs)), obs built from the reading and the encoded window."""
  b, _, params = tiny
  _, policy = untrained.random_policy(b.policy.observation_size)  # same seed: same params as the bundle's
  c = runtime.DanceController(b)
  c.play("side_sway")
  r = _reading()
  targets = c.step(r)
  obs = runtime.build_observation(r.q, r.qd, np.zeros(14), r.foot_contact, c.gravity.gravity, c.latents)
  action = np.asarray(policy(jnp.asarray(obs), jax.random.PRNGKey(0))[0])
  expected = np.clip(c.q_star + b.header["action_scale"] * action, robot.JOINT_LOWER, robot.JOINT_UPPER)
  np.testing.assert_allclose(targets, expected, atol=1e-5)
  assert obs.shape == (89,)
  del params


def test_switch_blends_latents_over_50_steps(tiny):
  b, _, _ = tiny
  c = runtime.DanceController(b)
  c.play("head_bob")
  for _ in range(20):
    c.step(_reading())
  c.play("bounce")
  alphas = []
  for k in range(60):
    c.step(_reading())
    alphas.append(c.status.alpha)
    if k < 49:
      assert c.status.mode == "transition"
      # The observation's latents are blend(enc(previous window), enc(current window), alpha).
      a = b.pae.encode(c._previous.window)
      bb = b.pae.encode(c._current.window)
      for x, y in zip(c.latents, runtime.blend_latents(a, bb, alphas[-1])):
        np.testing.assert_allclose(x, y, atol=1e-6)
  np.testing.assert_allclose(alphas[:50], np.arange(1, 51) / 50, atol=1e-6)
  assert alphas[50:] == [1.0] * 10 and c.status.mode == "dancing"


def test_tempo_change_advances_reference_at_new_rate(tiny):
  b, _, _ = tiny
  c = runtime.DanceController(b)
  c.play("head_bob", speed=1.0)
  for _ in range(10):
    c.step(_reading())
  assert c.status.tau == pytest.approx(0.10)
  c.set_speed(1.5)
  for _ in range(10):
    c.step(_reading())
  assert c.status.tau == pytest.approx(0.10 + 0.15)
  c.set_speed(0.5)
  for _ in range(10):
    c.step(_reading())
  assert c.status.tau == pytest.approx(0.25 + 0.05)
  # The window holds what was played: newest frame at tau, 10 steps back 0.05 s earlier (speed 0.5), etc.
  from dfm_jax.motion import library
  q_true, _ = library.get("head_bob").evaluate(np.array([0.30, 0.25, 0.10, 0.0]))
  np.testing.assert_allclose(c._current.window[[-1, -11, -21, -31]], q_true, atol=2e-3)


def test_bad_inputs_are_handled_and_reported(tiny, caplog):
  b, _, _ = tiny
  c = runtime.DanceController(b)
  assert not c.play("no_such_dance").accepted
  c.step(_reading())
  assert "unknown_dance" in c.status.faults and c.status.mode == "idle"
  assert c.play("head_bob", speed=3.0).accepted
  assert c.command.speed == 1.5
  good = c.step(_reading())
  assert "speed_clamped" in c.status.faults
  assert "no_such_dance" in caplog.text
  # NaN joint readings: hold the last targets.
  bad = robot.HOME_QPOS.copy()
  bad[3] = np.nan
  held = c.step(_reading(q=bad))
  assert c.status.mode == "safe_hold" and "joint_state_invalid" in c.status.faults
  np.testing.assert_array_equal(held, good)
  # Stale IMU: reported after 3 periods, safe hold after imu_timeout_s.
  modes = []
  for _ in range(30):
    c.step(_reading(stamp=1.0))
    modes.append(c.status.mode)
  assert "imu_stale" in c.status.faults and modes[5] == "dancing" and modes[-1] == "safe_hold"
  c.step(_reading(stamp=2.0))
  assert c.status.mode == "dancing"
  c.set_gaze(5.0, float("nan"))
  assert c.command.gaze_pitch == pytest.approx(robot.JOINT_UPPER[12]) and c.command.gaze_yaw == 0.0
  assert not c.set_yaw_rate(-9.0).accepted and c.command.yaw_rate == -1.0
  c.step(runtime.SensorReading(np.ones(3), np.zeros(14), np.ones(4), np.zeros(3), np.zeros(3)))  # wrong shape
  assert c.status.mode == "safe_hold"


def test_export_load_round_trip_gives_identical_actions(tiny, tmp_path):
  b, _, params = tiny
  path = bundle_lib.save_bundle(b, tmp_path / "c.npz")
  loaded = bundle_lib.load_bundle(path)
  _, policy = untrained.random_policy(b.policy.observation_size)
  obs = np.random.RandomState(2).randn(5, b.policy.observation_size).astype(np.float32)
  ref = np.asarray(policy(jnp.asarray(obs), jax.random.PRNGKey(0))[0])
  np.testing.assert_allclose(loaded.policy(obs), ref, atol=1e-6)
  np.testing.assert_array_equal(loaded.policy(obs), b.policy(obs))
  c1, c2 = runtime.DanceController(b), runtime.DanceController(loaded)
  for c in (c1, c2):
    c.play("bounce")
  for _ in range(5):
    np.testing.assert_array_equal(c1.step(_reading()), c2.step(_reading()))
  assert loaded.header["format_version"] == bundle_lib.FORMAT_VERSION
  del params


def test_load_bundle_errors_name_file_and_field(tmp_path):
  with pytest.raises(FileNotFoundError, match="missing.npz"):
    bundle_lib.load_bundle(tmp_path / "missing.npz")
  np.savez(tmp_path / "bad.npz", header=np.asarray('{"format_version": 99}'))
  with pytest.raises(ValueError, match="bad.npz: field 'format_version': found 99"):
    bundle_lib.load_bundle(tmp_path / "bad.npz")


def test_bundle_refuses_a_wider_head_scale():
  """The runtime plays dance policies, trained with head_action_gain 1; a wider head scale belongs to the gaze
  curriculum's command-taking policies, which make_bundle refuses."""
  from dfm_jax.learning.config import DanceEnvConfig  # pylint: disable=import-outside-toplevel
  with pytest.raises(ValueError, match="head_action_gain 2.4"):
    untrained.tiny_bundle(env_config=DanceEnvConfig(head_action_gain=2.4))
