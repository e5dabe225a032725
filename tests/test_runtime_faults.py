"""Implausible sensor readings each raise their named fault, once, with the runtime's safe hold; nothing raises or
logs a traceback in the loop; `play()` keeps its promise never to raise."""

import logging

import numpy as np
import pytest

from dfm_jax import robot
from dfm_jax.inference import bundle as bundle_lib
from dfm_jax.experiments import untrained
from dfm_jax.inference import runtime


@pytest.fixture(scope="module")
def tiny():
  return untrained.tiny_bundle(dances=("head_bob", "side_sway"))[0]


class Sensors:
  """Plausible, changing readings (a moving robot) with a fresh IMU stamp every step."""

  def __init__(self):
    self.k = 0

  def __call__(self, **changes) -> runtime.SensorReading:
    self.k += 1
    q = robot.HOME_QPOS + 0.01 * np.sin(0.1 * self.k + np.arange(14))
    values = dict(q=q, qd=0.1 * np.cos(0.1 * self.k + np.arange(14)), foot_contact=np.ones(4),
                  accel=np.array([0.0, 0.0, 9.81]), gyro=np.zeros(3), imu_stamp=0.01 * self.k)
    values.update(changes)
    return runtime.SensorReading(**values)


def _dancing(bundle) -> tuple[runtime.DanceController, Sensors, np.ndarray]:
  c, read = runtime.DanceController(bundle), Sensors()
  assert c.play("head_bob").accepted
  for _ in range(5):
    good = c.step(read())
  assert c.status.mode == "dancing" and c.status.faults == ()
  return c, read, good


def _joints(index, value):
  q = robot.HOME_QPOS.copy()
  q[index] = value
  return q


@pytest.mark.parametrize("changes, fault", [
    (dict(q=_joints(3, 100.0)), "joint_position_out_of_range"),
    (dict(q=_joints(0, robot.JOINT_LOWER[0] - 0.5)), "joint_position_out_of_range"),
    (dict(qd=np.full(14, 1e6)), "joint_velocity_out_of_range"),
    (dict(qd=np.r_[np.zeros(12), 3.5 * robot.JOINT_SPEED_LIMIT[12], 0.0]), "joint_velocity_out_of_range"),
])
def test_implausible_joint_readings_hold_the_last_targets(tiny, changes, fault, caplog):
  c, read, _ = _dancing(tiny)
  last = c.step(read())
  with caplog.at_level(logging.WARNING):
    for _ in range(3):
      held = c.step(read(**changes))
      assert c.status.mode == "safe_hold" and fault in c.status.faults
      np.testing.assert_array_equal(held, last)
  assert caplog.text.count(f"controller fault: {fault}") == 1  # Named once, not at 100 Hz.
  c.step(read())
  assert c.status.mode == "dancing" and c.status.faults == ()


def test_foot_contact_outside_0_1_counts_as_no_contact(tiny):
  c, read, _ = _dancing(tiny)
  c.step(read(foot_contact=np.array([7.0, 1.0, 0.0, 1.0])))
  assert c.status.faults == ("foot_contact_out_of_range",) and c.status.mode == "dancing"


@pytest.mark.parametrize("changes, fault", [
    (dict(gyro=np.array([1e9, 0.0, 0.0])), "gyro_out_of_range"),
    (dict(accel=np.array([0.0, 0.0, 1e5])), "accel_out_of_range"),
    (dict(imu_stamp=float("nan")), "imu_stamp_invalid"),
    (dict(imu_stamp="abc"), "imu_stamp_invalid"),
])
def test_imu_faults_keep_the_gravity_estimate_and_hold_after_the_timeout(tiny, changes, fault, caplog):
  c, read, _ = _dancing(tiny)
  gravity = c.gravity.gravity.copy()
  modes = []
  with caplog.at_level(logging.WARNING):
    for _ in range(30):
      c.step(read(**changes))
      assert fault in c.status.faults
      modes.append(c.status.mode)
  np.testing.assert_allclose(c.gravity.gravity, gravity, atol=1e-9)  # A gyro of 1e9 rad/s is never integrated.
  assert modes[0] == "dancing" and modes[-1] == "safe_hold"  # As a NaN IMU: hold after imu_timeout_s.
  assert caplog.text.count(f"controller fault: {fault}") == 1 and "Traceback" not in caplog.text
  c.step(read())
  assert c.status.mode == "dancing"


def test_imu_stamp_going_backwards_is_a_fault(tiny):
  c, read, _ = _dancing(tiny)
  c.step(read(imu_stamp=-5.0))
  assert "imu_stamp_backwards" in c.status.faults
  c.step(read(imu_stamp=-4.99))  # The restarted clock is the reference from there on.
  assert c.status.faults == ()


def test_frozen_joint_readings_are_detected_while_dancing(tiny):
  c, read, _ = _dancing(tiny)
  frozen = read()
  faults = []
  for _ in range(c.config.frozen_steps + 5):
    c.step(runtime.SensorReading(frozen.q.copy(), frozen.qd, frozen.foot_contact, frozen.accel, frozen.gyro,
                                 imu_stamp=read().imu_stamp))
    faults.append(c.status.faults)
  assert all(f == () for f in faults[:c.config.frozen_steps])
  assert all("joint_state_frozen" in f for f in faults[c.config.frozen_steps:]) and c.status.mode == "safe_hold"
  c.step(read())
  assert c.status.mode == "dancing"
  # Idle (no dance), the same reading for long is a robot standing still.
  c.stop()
  for _ in range(c.config.frozen_steps + 5):
    c.step(runtime.SensorReading(frozen.q.copy(), frozen.qd, frozen.foot_contact, frozen.accel, frozen.gyro))
  assert c.status.mode == "idle" and c.status.faults == ()


def test_a_reading_without_gyro_gives_a_fault_not_a_traceback(tiny, caplog):
  c, read, _ = _dancing(tiny)

  class NoGyro:  # pylint: disable=too-few-public-methods
    def __init__(self, r):
      self.q, self.qd, self.foot_contact, self.accel = r.q, r.qd, r.foot_contact, r.accel

  with caplog.at_level(logging.WARNING):
    for _ in range(25):
      c.step(NoGyro(read()))
  assert "imu_invalid" in c.status.faults and c.status.mode == "safe_hold"
  assert "Traceback" not in caplog.text and "internal_error" not in caplog.text


def test_play_never_raises(tiny, tmp_path):
  nan_dance = bundle_lib.DanceTrack("nan_dance", np.full((50, 14), np.nan, np.float32), np.zeros((50, 14), np.float32),
                                    True)
  bad = bundle_lib.make_bundle(tiny.pae, tiny.policy, tiny.header["env_config"], tiny.dances + (nan_dance,))
  c = runtime.DanceController(bad)
  result = c.play("nan_dance")
  assert not result.accepted and "nan_dance" in result.message
  assert not c.play(["not", "a", "name"]).accepted and not c.play(None).accepted
  assert c.play("head_bob").accepted
  c.step(Sensors()())
  assert {"dance_invalid", "unknown_dance"} <= set(c.status.faults) and c.status.mode == "dancing"
  # A start time that is not a finite number is refused; the dance that plays keeps playing.
  for start in (float("nan"), float("inf"), "soon", None):
    assert not c.play("side_sway", start_s=start).accepted
  c.step(Sensors()())
  assert "start_s_invalid" in c.status.faults and c.status.mode == "dancing" and c.status.dance == "head_bob"
  assert c.play("side_sway", start_s=1.25).accepted
  c.step(Sensors()())
  assert c.status.dance == "side_sway" and c.status.tau == pytest.approx(1.25 + c.dt)
  # Saved, the same bundle is refused at load, naming the dance.
  path = bundle_lib.save_bundle(bad, tmp_path / "nan.npz")
  with pytest.raises(ValueError, match="dance/2/qpos"):
    bundle_lib.load_bundle(path)
