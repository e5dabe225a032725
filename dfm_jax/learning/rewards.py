"""Reward terms of DFM Table III, one small function each. Rewards return values in (0, 1]; costs return positive
values and get their negative sign from `RewardScales`. All take per-env arrays (no batch axis; the env is vmapped).
"""

import jax
import jax.numpy as jnp


def joint_pos_imitation(q_star: jax.Array, q: jax.Array) -> jax.Array:
  """exp(-||q* - q||^2) over the 14 joints, q* the reconstructed reference (Table III; minus sign restored)."""
  return jnp.exp(-jnp.sum(jnp.square(q_star - q)))


def yaw_rate_tracking(yaw_rate_cmd: jax.Array, yaw_rate: jax.Array, sigma_sq: float = 0.06) -> jax.Array:
  """exp(-|w*_{b,z} - w_{b,z}|^2 / 0.06), base yaw rate in the body frame (Table III, locomotion)."""
  return jnp.exp(-jnp.square(yaw_rate_cmd - yaw_rate) / sigma_sq)


def head_orientation_tracking(q_head_cmd: jax.Array, q_head: jax.Array, gain: float = 4.0) -> jax.Array:
  """exp(-4 ||q*_h - q_h||^2) over head pitch and yaw (Table III, gaze; minus sign restored)."""
  return jnp.exp(-gain * jnp.sum(jnp.square(q_head_cmd - q_head)))


def torque(tau: jax.Array) -> jax.Array:
  """||tau||^2, actuator torques in N m."""
  return jnp.sum(jnp.square(tau))


def joint_acceleration(qvel: jax.Array, last_qvel: jax.Array, dt: float) -> jax.Array:
  """||qdd||^2 with qdd = (qd_t - qd_{t-1}) / dt over one control step, as legged_gym computes it."""
  return jnp.sum(jnp.square((qvel - last_qvel) / dt))


def action_rate(action: jax.Array, last_action: jax.Array) -> jax.Array:
  """||a*_{t-1} - a*_t||^2 ("joint target difference"), on the policy's raw actions."""
  return jnp.sum(jnp.square(last_action - action))


def self_collision(pair_in_contact: jax.Array) -> jax.Array:
  """n_c: the number of self-collision pairs in contact this step (a pair counts once however many points)."""
  return jnp.sum(pair_in_contact.astype(jnp.float32))


def foot_slip(foot_vel_xy: jax.Array, contact: jax.Array) -> jax.Array:
  """sum over feet in contact of ||v_{f,xy}||^2; foot_vel_xy [4, 2] in m/s, contact [4] bool."""
  return jnp.sum(jnp.sum(jnp.square(foot_vel_xy), axis=-1) * contact)


def feet_air_time(air_time: jax.Array, first_contact: jax.Array, threshold: float = 0.2) -> jax.Array:
  """sum over feet touching down this step of (t_air - 0.2); air_time [4] s before touch-down (legged_gym form)."""
  return jnp.sum((air_time - threshold) * first_contact)


def total(terms: dict[str, jax.Array], scales: dict[str, float], dt: float, only_positive: bool) -> jax.Array:
  """sum_k scale_k * term_k (* dt), clipped at 0 if `only_positive` (legged_gym `only_positive_rewards`)."""
  reward = sum(scales[name] * value for name, value in terms.items() if scales[name] != 0.0) * dt
  reward = jnp.asarray(reward, jnp.float32)
  return jnp.maximum(reward, 0.0) if only_positive else reward
