"""The live reference (learning.live_reference): sampling as motion.processing.sample, the env unchanged with it off,
the env's observation and q* equal to the 100 Hz runtime's through switches and tempo changes, and a tiny training
run with it on."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from dfm_jax import policy_io
from dfm_jax.experiments import train_dance, untrained
from dfm_jax.inference import runtime
from dfm_jax.learning import env as env_lib
from dfm_jax.learning import live_reference, reference, tiny
from dfm_jax.learning import train as train_lib
from dfm_jax.motion.clip import MotionClip
from dfm_jax.motion.processing import sample
from dfm_jax import robot

DANCES = ("head_bob", "side_sway", "bounce")  # untrained.tiny_bundle's.
LIVE = dict(switch_rate_hz=4.0, tempo_change_rate_hz=6.0, tempo_step_share=0.5, tempo_ramp_min_s=0.2,
            tempo_ramp_max_s=0.5, noise_level=0.0)


@pytest.fixture(scope="module")
def tiny_live():
  """(bundle, its PAE model, live reference of its dances, env config with switches and tempo changes, env)."""
  bundle, model, _ = untrained.tiny_bundle(DANCES)
  live = live_reference.from_tracks(model, bundle.dances)
  config = tiny.tiny_env_config("dfm", **LIVE)
  table = reference.build_reference_table(tiny.tiny_clips(), config, model=model)
  return bundle, model, live, config, env_lib.DanceEnv(config, table, live)


def test_sample_pose_matches_motion_sample(tiny_live):
  bundle, _, live, _, _ = tiny_live
  rng = np.random.default_rng(0)
  for d, track in enumerate(bundle.dances):
    clip = MotionClip(name=track.name, joint_names=robot.JOINT_NAMES, fps=robot.MOTION_FPS, qpos=track.qpos,
                      qvel=track.qvel, loop=track.loop, speed=1.0)
    taus = np.concatenate([rng.uniform(-2.0, 2.0 * clip.duration_s, 50), [0.0, 0.01, clip.duration_s]])
    q, v = live_reference.sample_pose(live, jnp.int32(d), jnp.asarray(taus, jnp.float32))
    q_np, v_np = sample(clip, taus)
    np.testing.assert_allclose(np.asarray(q), q_np, atol=1e-4)
    np.testing.assert_allclose(np.asarray(v), v_np, rtol=1e-3, atol=1e-3)


def _rollout(env, state, actions):
  step = jax.jit(env.step)
  out = [state]
  for a in actions:
    out.append(step(out[-1], a))
  return out


def test_env_without_live_reference_is_unchanged(tiny_dfm_env):
  """The live fields at other values but both rates 0: the same states, bit for bit, and no live state."""
  other = tiny.tiny_env("dfm", tempo_min=0.7, tempo_step_share=1.0, tempo_ramp_max_s=3.0)
  assert other.live is None and not other.config.live_reference
  actions = [0.3 * jnp.sin(jnp.arange(14.0) + i) for i in range(3)]
  runs = [_rollout(e, jax.jit(e.reset)(jax.random.PRNGKey(3)), actions) for e in (tiny_dfm_env, other)]
  for a, b in zip(*runs):
    assert a.info["dance"].live is None
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)):
      np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def test_env_refuses_live_rates_without_tracks():
  config = tiny.tiny_env_config("dfm", switch_rate_hz=1.0)
  with pytest.raises(ValueError, match="live_reference.from_library"):
    env_lib.DanceEnv(config, None)
  with pytest.raises(ValueError, match="conditioning 'deepmimic'"):
    tiny.tiny_env_config("deepmimic", tempo_change_rate_hz=1.0)


def test_env_observation_and_q_star_equal_the_runtime(tiny_live):
  """The env's episode (random switches, tempo steps and ramps) replayed on the runtime: same played timeline
  (its speed and switches), the runtime's actions fed to the env; the reference features, q* and the
  proprioception (but gravity, which the runtime filters) agree at every step."""
  bundle, _, _, config, env = tiny_live
  steps = 120
  state = jax.jit(env.reset_to)(jax.random.PRNGKey(5), 0, 0, 0)
  controller = runtime.DanceController(bundle)
  controller.play(DANCES[0], speed=1.0)
  step = jax.jit(env.step)
  layout = policy_io.split_observation
  switches, speeds = 0, []
  for n in range(steps):
    live = state.info["dance"].live
    if n > 0:
      controller.set_speed(float(live.speed))
      if int(live.since_switch) == 1:
        controller.play(DANCES[int(live.dance)])
        switches += 1
    data = state.pipeline_state
    contact = np.asarray(env._foot_contacts(data), np.float32)  # pylint: disable=protected-access
    gravity = np.asarray(env._gravity(data))  # pylint: disable=protected-access
    q, qd = np.asarray(data.qpos)[env._qadr], np.asarray(data.qvel)[env._dadr]  # pylint: disable=protected-access
    controller.step(runtime.SensorReading(q, qd, contact, -9.81 * gravity, np.zeros(3)))
    assert controller.status.mode in ("dancing", "transition")
    mine, theirs = layout(np.asarray(state.obs), "dfm", 8), layout(controller.observation, "dfm", 8)
    for name in ("q", "qd", "last_action", "foot_contact"):
      np.testing.assert_allclose(mine[name], theirs[name], atol=1e-5, err_msg=f"{name} at step {n}")
    for name in ("sin_phase", "cos_phase", "frequency", "amplitude", "offset"):
      np.testing.assert_allclose(mine[name], theirs[name], rtol=1e-4, atol=2e-4, err_msg=f"{name} at step {n}")
    np.testing.assert_allclose(np.asarray(live.q_star), controller.q_star, atol=2e-4, err_msg=f"q* at step {n}")
    assert controller.status.dance == DANCES[int(live.dance)]
    speeds.append(float(live.speed))
    state = step(state, jnp.asarray(controller._last_action))  # pylint: disable=protected-access
  changes = np.abs(np.diff(speeds))
  ramps = (changes > 1e-6) & (changes < 0.02)
  assert switches >= 2 and np.sum(ramps) >= 3 and np.any(changes > 0.05), (switches, speeds)
  assert min(speeds) >= config.tempo_min - 1e-6 and max(speeds) <= config.tempo_max + 1e-6


@pytest.mark.slow
def test_tiny_training_with_switches_and_tempo(tiny_live, tmp_path):
  _, model, live, _, _ = tiny_live
  env_cfg, ppo = train_dance.configs("dfm", "tiny", 3_200)
  env_cfg = env_cfg.replace(**LIVE)
  ppo = ppo.replace(num_evals=2, run_evals=False)  # training's own episode metrics: no evaluator to compile
  table = reference.build_reference_table(tiny.tiny_clips(), env_cfg, model=model)
  summary = train_lib.train(tmp_path / "run", env_cfg, ppo, table, ["a", "b"], "tiny-untrained",
                            network=train_dance.network_config("tiny"), live=live, print_fn=lambda _: None)
  assert summary["complete"] and summary["env_steps"] >= 3_200, summary
  assert "eval_after" not in summary  # no evaluator: the figures are the training episodes' own
  metrics = {"imitation_reward": summary["imitation_reward"], "episode_length": summary["episode_length"]}
  assert all(np.isfinite(v) for v in metrics.values()) and 0 < summary["imitation_reward"], metrics
