"""The policy's contract (dfm_jax.policy_io): one layout for the env and the runtime, the same numbers from NumPy and
jax, and the same observation and joint targets from the MJX env and the NumPy runtime for one simulated state."""

import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from dfm_jax import policy_io, robot
from dfm_jax.experiments import untrained
from dfm_jax.inference import bundle as bundle_lib
from dfm_jax.inference import imu, runtime
from dfm_jax.inference.numpy_pae import NumpyPAE
from dfm_jax.learning import env as env_lib
from dfm_jax.learning import tiny


def test_layout_sizes_per_conditioning_and_task():
  assert policy_io.observation_size("dfm") == policy_io.observation_size("fld") == 89
  assert policy_io.observation_size("dfm", 4) == 49 + 20
  assert policy_io.observation_size("deepmimic") == 49 + 16
  assert policy_io.observation_size("dfm", 8, "locomotion") == 90
  assert policy_io.observation_size("deepmimic", 8, "gaze") == 67
  names = [n for n, _ in policy_io.observation_layout("dfm", 8, "gaze")]
  assert names[:5] == ["q", "qd", "last_action", "foot_contact", "gravity"] and names[-2:] == ["head_pitch_cmd",
                                                                                             "head_yaw_cmd"]
  with pytest.raises(ValueError, match="conditioning 'vae'"):
    policy_io.observation_size("vae")


def test_numpy_and_jax_give_the_same_features_and_targets():
  rng = np.random.RandomState(0)
  lat = [rng.uniform(-0.5, 0.5, (3, 8)).astype(np.float32) for _ in range(4)]
  np.testing.assert_allclose(policy_io.latent_features(*lat), policy_io.latent_features(*map(jnp.asarray, lat), xp=jnp),
                             atol=1e-6)
  q_ref, frame = rng.randn(3, 14).astype(np.float32), np.array([0, 7, 119])
  dm = policy_io.deepmimic_features(q_ref, frame, 120)
  np.testing.assert_allclose(dm, policy_io.deepmimic_features(jnp.asarray(q_ref), jnp.asarray(frame), 120, jnp),
                             atol=1e-6)
  np.testing.assert_allclose(dm[1, 14:], [np.sin(2 * np.pi * 7 / 120), np.cos(2 * np.pi * 7 / 120)], atol=1e-6)
  scale = policy_io.joint_action_scale(0.25, 2.4)
  assert scale[robot.JOINT_NAMES.index("head_pitch")] == pytest.approx(0.6) and scale[0] == 0.25
  q_star, action = robot.HOME_QPOS.astype(np.float32), rng.uniform(-1, 1, (3, 14)).astype(np.float32)
  for mode in policy_io.ACTION_MODES:
    got = policy_io.joint_targets(q_star + 0.1, action, scale, mode)
    np.testing.assert_allclose(got, policy_io.joint_targets(jnp.asarray(q_star + 0.1), jnp.asarray(action), scale,
                                                            mode, jnp), atol=1e-6)
    assert np.all(got >= robot.JOINT_LOWER - 1e-6) and np.all(got <= robot.JOINT_UPPER + 1e-6)
  obs = policy_io.observation(*(rng.randn(n).astype(np.float32) for n in (14, 14, 14, 4, 3, 40)))
  pieces = policy_io.split_observation(obs, "dfm")
  np.testing.assert_array_equal(np.concatenate(list(pieces.values())), obs)


def _sensor_reading(model, data) -> runtime.SensorReading:
  """What the robot's sensors would report in the simulated state `data` (mjx.Data of one env): joints, paw
  switches and an accelerometer at rest along gravity (specific force, +g up), no rotation."""
  contact = [float(np.asarray(data.sensordata)[model.sensor(f"{f}_contact").adr[0]] > 0.5) for f in robot.FEET]
  gravity = -np.asarray(data.site_xmat)[model.site("imu").id][2, :]
  return runtime.SensorReading(np.asarray(data.qpos)[7:], np.asarray(data.qvel)[6:], np.asarray(contact),
                               -imu.STANDARD_GRAVITY * gravity, np.zeros(3))


def test_env_and_runtime_agree_on_observation_and_targets(tiny_dfm_env):
  """A few steps of the tiny env (noise off) driven by the runtime's actions: at every step the runtime, reading the
  simulated sensors and playing the same clip, builds the env's observation and sets the env's joint targets (to the
  NumPy PAE's float32 agreement with the jax one)."""
  env = env_lib.DanceEnv(tiny_dfm_env.config.replace(noise_level=0.0), tiny_dfm_env.table)
  clip = tiny.tiny_clips()[0]
  params, _ = untrained.random_policy(env.observation_size)
  b = bundle_lib.make_bundle(NumpyPAE.from_model(tiny.tiny_pae_model()), bundle_lib.NumpyPolicy.from_brax_params(
      params), env.config, [bundle_lib.DanceTrack(clip.name, clip.qpos.astype(np.float32),
                                                  clip.qvel.astype(np.float32), clip.loop)])
  # An accelerometer-only gravity estimate (time constant 0): the simulated state carries no IMU history. The
  # untrained policy jerks the joints faster than the runtime's plausibility bound (3x the servo speed), which this
  # test of the observation contract does not study: the bound is widened.
  config = runtime.RuntimeConfig(gravity_filter=imu.GravityFilterConfig(time_constant_s=0.0), joint_speed_factor=1e3)
  controller = runtime.DanceController(b, config)
  assert controller.play(clip.name).accepted
  state = jax.jit(env.reset_to)(jax.random.key(0), 0, 0, 0)
  step = jax.jit(env.step)
  for _ in range(6):
    targets = controller.step(_sensor_reading(env.mj_model, state.pipeline_state))
    assert controller.status.mode == "dancing", controller.status.faults
    np.testing.assert_allclose(controller.observation, np.asarray(state.obs), atol=3e-4)
    action = b.policy(controller.observation)  # The controller's own action (a deterministic MLP).
    state = step(state, jnp.asarray(action))
    assert not bool(state.done)
    np.testing.assert_allclose(targets, np.asarray(state.pipeline_state.ctrl)[env._act], atol=3e-4)  # pylint: disable=protected-access
  assert np.abs(policy_io.split_observation(controller.observation, "dfm")["last_action"]).max() > 0.0


def test_importing_the_runtime_loads_no_training_stack():
  code = ("import sys\nimport dfm_jax.inference, dfm_jax.inference.bundle, dfm_jax.inference.runtime, "
          "dfm_jax.inference.imu, dfm_jax.inference.numpy_pae, dfm_jax.policy_io\n"
          "print(sorted({m.split('.')[0] for m in sys.modules} & {'jax', 'jaxlib', 'brax', 'flax', 'mujoco'}))")
  out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
  assert out.stdout.strip() == "[]", out.stdout + out.stderr
