"""Each Table III term against values worked by hand (no env, no compile beyond tiny jnp ops)."""

import jax.numpy as jnp
import numpy as np
import pytest

from dfm_jax.learning import rewards


def test_joint_pos_imitation():
  # ||q* - q||^2 = 0.1^2 + 0.2^2 = 0.05 -> exp(-0.05) = 0.951229...
  q_star = jnp.zeros(14).at[0].set(0.1).at[13].set(-0.2)
  assert float(rewards.joint_pos_imitation(q_star, jnp.zeros(14))) == pytest.approx(np.exp(-0.05), rel=1e-6)
  assert float(rewards.joint_pos_imitation(q_star, q_star)) == pytest.approx(1.0)


def test_yaw_rate_tracking():
  # (0.5 - 0.2)^2 / 0.06 = 1.5 -> exp(-1.5) = 0.22313
  assert float(rewards.yaw_rate_tracking(jnp.float32(0.5), jnp.float32(0.2))) == pytest.approx(np.exp(-1.5), rel=1e-5)


def test_head_orientation_tracking():
  # 4 * (0.1^2 + 0.2^2) = 0.2 -> exp(-0.2)
  got = rewards.head_orientation_tracking(jnp.array([0.1, -0.2]), jnp.zeros(2))
  assert float(got) == pytest.approx(np.exp(-0.2), rel=1e-6)


def test_torque():
  # 1^2 + 2^2 + (-2)^2 = 9
  assert float(rewards.torque(jnp.array([1.0, 2.0, -2.0]))) == pytest.approx(9.0)


def test_joint_acceleration():
  # (0.02 - 0.01) / 0.01 = 1 rad/s^2 on one joint, (-0.03 - 0) / 0.01 = -3 on another: 1 + 9 = 10
  qd = jnp.zeros(14).at[0].set(0.02).at[5].set(-0.03)
  last = jnp.zeros(14).at[0].set(0.01)
  assert float(rewards.joint_acceleration(qd, last, 0.01)) == pytest.approx(10.0, rel=1e-5)


def test_action_rate():
  # (0.5 - 0)^2 + (-1 - 1)^2 = 0.25 + 4
  a = jnp.zeros(14).at[0].set(0.5).at[1].set(-1.0)
  last = jnp.zeros(14).at[1].set(1.0)
  assert float(rewards.action_rate(a, last)) == pytest.approx(4.25)


def test_self_collision_counts_pairs():
  assert float(rewards.self_collision(jnp.array([True, False, True, True]))) == 3.0


def test_foot_slip_only_feet_in_contact():
  # feet 0 and 2 in contact: (0.1^2 + 0.2^2) + (0.3^2) = 0.05 + 0.09; foot 1 moves but is airborne.
  vel = jnp.array([[0.1, 0.2], [5.0, 5.0], [0.3, 0.0], [0.0, 0.0]])
  contact = jnp.array([True, False, True, False])
  assert float(rewards.foot_slip(vel, contact)) == pytest.approx(0.14, rel=1e-5)


def test_feet_air_time_at_touch_down():
  # Touch-down of feet 0 (0.5 s in the air) and 3 (0.1 s): (0.5 - 0.2) + (0.1 - 0.2) = 0.2
  air = jnp.array([0.5, 0.7, 0.0, 0.1])
  first = jnp.array([True, False, False, True])
  assert float(rewards.feet_air_time(air, first)) == pytest.approx(0.2, rel=1e-5)


def test_total_scales_dt_and_clip():
  terms = {"a": jnp.float32(1.0), "b": jnp.float32(2.0)}
  # 1 * 1 - 0.25 * 2 = 0.5, times dt 0.01 = 0.005
  assert float(rewards.total(terms, {"a": 1.0, "b": -0.25}, 0.01, False)) == pytest.approx(0.005)
  # 1 - 1 * 2 = -1 clipped to 0 when only positive rewards.
  assert float(rewards.total(terms, {"a": 1.0, "b": -1.0}, 1.0, True)) == 0.0
  assert float(rewards.total(terms, {"a": 1.0, "b": -1.0}, 1.0, False)) == pytest.approx(-1.0)
