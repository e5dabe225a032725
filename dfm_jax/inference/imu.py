"""Gravity direction in the body (IMU) frame from gyro and accelerometer: a complementary filter.

DFM (Hardware Inference): "The gravity orientation is calculated by fusing acceleration and gyroscope data from the
IMU." The gyro propagates the estimate exactly (gravity is fixed in the world, so in the body frame it rotates by
-omega dt); the accelerometer's direction pulls it back with gain dt / (tau + dt), which removes gyro drift over
~tau seconds while the gyro rejects the accelerometer's short dynamic accelerations. Readings whose norm is far
from 1 g (impacts, free fall) are not used for the correction.

The estimate starts either from the first accepted reading ('first_reading') or upright ('upright', (0, 0, -1), as
every robot boots), which the accelerometer then corrects with the normal gain. Each robot's robot.json may set the
three values (`imu_filter`, `GravityFilterConfig.for_robot`); without it the defaults below apply.

Convention (the env's observation, `DanceEnv._gravity`): the unit vector R^T (0, 0, -1); an upright robot reads
(0, 0, -1). An accelerometer (MuJoCo's included) measures specific force, +g up at rest, so its direction is -a/|a|.
"""

import dataclasses

import numpy as np

from dfm_jax import robots

STANDARD_GRAVITY = 9.81
UPRIGHT = (0.0, 0.0, -1.0)


@dataclasses.dataclass(frozen=True)
class GravityFilterConfig:
  time_constant_s: float = 0.5  # dfm_jax choice: drift corrected within ~0.5 s, dance accelerations averaged out.
  accel_tolerance: float = 0.3  # Use the accelerometer only while | |a| / g - 1 | < 0.3.
  start: str = "first_reading"  # Or 'upright' (module docstring); aibo's committed figures were measured with this.

  def __post_init__(self):
    if self.start not in robots.IMU_FILTER_STARTS:
      raise ValueError(f"GravityFilterConfig.start: found {self.start!r}; expected one of "
                       f"{', '.join(robots.IMU_FILTER_STARTS)}")
    if not self.time_constant_s >= 0.0 or not self.accel_tolerance > 0.0:
      raise ValueError(f"GravityFilterConfig: found time_constant_s={self.time_constant_s}, accel_tolerance="
                       f"{self.accel_tolerance}; expected time_constant_s >= 0 and accel_tolerance > 0")

  @classmethod
  def for_robot(cls, spec: robots.RobotSpec) -> "GravityFilterConfig":
    """The defaults, with the robot's own where its robot.json's `imu_filter` gives them."""
    return dataclasses.replace(cls(), **dict(spec.imu_filter))


def rotate(vector: np.ndarray, rotation_vector: np.ndarray) -> np.ndarray:
  """Rodrigues: `vector` rotated by the axis-angle `rotation_vector` (rad)."""
  angle = float(np.linalg.norm(rotation_vector))
  if angle < 1e-12:
    return vector + np.cross(rotation_vector, vector)
  axis = rotation_vector / angle
  c, s = np.cos(angle), np.sin(angle)
  return vector * c + np.cross(axis, vector) * s + axis * np.dot(axis, vector) * (1.0 - c)


class GravityFilter:
  """Stateful estimate `gravity` [3] (unit, body frame). `update` returns it; NaN readings are skipped."""

  def __init__(self, dt: float, config: GravityFilterConfig = GravityFilterConfig()):
    self.dt = float(dt)
    self.config = config
    self.gain = self.dt / (config.time_constant_s + self.dt)
    self.reset()

  def reset(self) -> None:
    self.gravity = np.array(UPRIGHT)
    # An upright start counts as a first estimate, so no single reading (mid-stride, mid-impact) can replace it.
    self.initialised = self.config.start == "upright"

  def update(self, accel: np.ndarray, gyro: np.ndarray) -> np.ndarray:
    """One step: propagate with gyro (rad/s, body frame), correct towards -accel/|accel| (m/s^2)."""
    accel = np.asarray(accel, np.float64)
    gyro = np.asarray(gyro, np.float64)
    g = self.gravity
    if np.all(np.isfinite(gyro)):
      g = rotate(g, -gyro * self.dt)
    if np.all(np.isfinite(accel)):
      norm = float(np.linalg.norm(accel))
      if abs(norm / STANDARD_GRAVITY - 1.0) < self.config.accel_tolerance:
        measured = -accel / norm
        g = measured if not self.initialised else (1.0 - self.gain) * g + self.gain * measured
        self.initialised = True
    self.gravity = g / np.linalg.norm(g)
    return self.gravity.copy()
