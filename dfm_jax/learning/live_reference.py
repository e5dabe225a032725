"""The live reference: the 100 Hz runtime's reference (`inference.runtime.DanceController`) built in JAX every env
step, so that PPO sees dance switches and tempo changes as the robot will (DanceEnvConfig.switch_rate_hz,
tempo_change_rate_hz; off for the paper's Table IV runs, which use the precomputed `reference.ReferenceTable`).

Per env: the current dance and its timeline tau (s of dance time), the speed, and the window of the last H played
poses, sampled from the dance's speed-1 track as `motion.processing.sample` does (cubic Hermite, looping tracks
wrap, others clamp); at a switch the new dance starts at its beginning, the previous one keeps playing and the
observed latents are latent_blend.blend(enc(previous window), enc(current window), alpha) with alpha 0 -> 1 over
TRANSITION_S; q* is the last frame decoded from the (blended) latents. One `advance` is one runtime step: the
timelines move by speed * ctrl_dt, both windows are encoded (the PAE's jax model), blended, and q* decoded.

Events (Poisson, per env, drawn before each advance): a switch to another dance, uniformly; a tempo change to a
speed U(tempo_min, tempo_max), a step (share tempo_step_share) or a linear ramp over U(tempo_ramp_min_s,
tempo_ramp_max_s). Speeds are drawn continuously, so most were never in the library's augmentation set.

The robot (joint count J, limits and the tracks' frame rate) is the one `from_tracks` is given (default aibo, J = 14).
"""

from typing import Any, Sequence

import flax.struct
import jax
import jax.numpy as jnp
import numpy as np

from dfm_jax import robots
from dfm_jax.representation import latent_blend
from dfm_jax.representation import pae
from dfm_jax.representation.types import Latents, PAEModel

TRANSITION_S = latent_blend.TRANSITION_S  # = inference.runtime.TRANSITION_S (the paper's 0.5 s).
# Each env step encodes two windows and decodes one, inside programs traced at "highest" for the physics. At full
# float32 that is about 33 us per env step on an H100 at 8192 envs, against 4.4 us at TF32 and 2 us for the rest of a
# PPO step; TF32 moves the reconstruction by 1.3e-5 rad (experiments/RESULTS.md, "PAE training and the encoder").
# CPUs ignore it.
PAE_PRECISION = "tensorfloat32"


@flax.struct.dataclass
class LiveState:
  """One env's live reference after its latest advance (scalars [] per env)."""
  dance: jax.Array  # int32 index into the tracks.
  prev_dance: jax.Array  # int32 the dance blended from (meaningful while `blending`).
  tau: jax.Array  # s of dance time of the current dance.
  prev_tau: jax.Array
  window: jax.Array  # [H, J] the last H played poses of the current dance.
  prev_window: jax.Array  # [H, J]
  since_switch: jax.Array  # int32 advances since the latest switch.
  blending: jax.Array  # bool: a switch's blend is running (the runtime's `_previous is not None`).
  speed: jax.Array  # The speed the latest advance played at.
  speed_target: jax.Array  # Where a ramp goes.
  speed_rate: jax.Array  # Speed change per advance while ramping.
  latents: Latents  # [c] each: the observed (blended) latents.
  q_star: jax.Array  # [J] decoded from `latents`: the next PD target's base and the reward's reference.


@flax.struct.dataclass
class LiveReference:
  """The dances' speed-1 tracks, padded to one length, and the PAE (a pytree: the env's jitted step embeds it)."""
  qpos: jax.Array  # [D, T + 1, J]; a looping track's row T repeats row 0 (the frame after the last).
  qvel: jax.Array  # [D, T + 1, J] d qpos / d dance time.
  num_frames: jax.Array  # [D] int32
  loop: jax.Array  # [D] bool
  joint_lower: jax.Array  # [J] the robot's joint limits, which sampled poses are clipped to.
  joint_upper: jax.Array  # [J]
  model: PAEModel
  fps: float = flax.struct.field(pytree_node=False)  # The tracks' frame rate (the robot's motion_fps).
  names: tuple[str, ...] = flax.struct.field(pytree_node=False, default=())

  @property
  def num_dances(self) -> int:
    return int(self.qpos.shape[0])


def from_tracks(model: PAEModel, tracks: Sequence[Any], robot: str = robots.DEFAULT_ROBOT) -> LiveReference:
  """From the runtime's dance tracks (`inference.bundle.DanceTrack`: name, qpos [T, J], qvel, loop) of `robot` and
  the PAE."""
  if not tracks:
    raise ValueError("live_reference.from_tracks: found 0 dance tracks; expected at least one")
  spec = robots.load_robot(robot)
  j = spec.num_joints
  for t in tracks:
    if t.qpos.ndim != 2 or t.qpos.shape[1] != j or t.qvel.shape != t.qpos.shape or len(t.qpos) < 2:
      raise ValueError(f"live_reference.from_tracks: track {t.name!r} has qpos {t.qpos.shape}, qvel "
                       f"{t.qvel.shape}; expected [T >= 2, {j}] each (robot '{robot}'; pass the robot the tracks "
                       "are of)")
  length = max(len(t.qpos) for t in tracks) + 1
  def pad(x, loop):
    x = np.asarray(x, np.float32)
    x = np.concatenate([x, x[:1]]) if loop else x
    return np.concatenate([x, np.repeat(x[-1:], length - len(x), axis=0)])
  return LiveReference(qpos=jnp.asarray(np.stack([pad(t.qpos, t.loop) for t in tracks])),
                       qvel=jnp.asarray(np.stack([pad(t.qvel, t.loop) for t in tracks])),
                       num_frames=jnp.asarray([len(t.qpos) for t in tracks], jnp.int32),
                       loop=jnp.asarray([bool(t.loop) for t in tracks]),
                       joint_lower=jnp.asarray(spec.joint_lower, jnp.float32),
                       joint_upper=jnp.asarray(spec.joint_upper, jnp.float32), model=model.network_only(),
                       fps=float(spec.motion_fps), names=tuple(t.name for t in tracks))


def from_library(model: PAEModel, names: Sequence[str] | None = None,
                 robot: str = robots.DEFAULT_ROBOT) -> LiveReference:
  """The robot's library dances (all, or `names`) as the runtime plays them (`inference.bundle.dance_tracks`)."""
  from dfm_jax.inference import bundle  # pylint: disable=import-outside-toplevel
  return from_tracks(model, bundle.dance_tracks(names, robot), robot)


def sample_pose(ref: LiveReference, dance: jax.Array, tau: jax.Array) -> tuple[jax.Array, jax.Array]:
  """(qpos, qvel) [..., J] of `dance` at dance times tau [...] s: motion.processing.sample in jnp."""
  dt = 1.0 / ref.fps
  n = ref.num_frames[dance]
  loop = ref.loop[dance]
  t = jnp.where(loop, jnp.mod(tau, n * dt), jnp.clip(tau, 0.0, (n - 1) * dt))
  pos = t / dt
  i = jnp.clip(jnp.floor(pos).astype(jnp.int32), 0, jnp.where(loop, n - 1, n - 2))
  u = (pos - i)[..., None]
  q, v = ref.qpos[dance], ref.qvel[dance]  # [T + 1, J]
  qi, qj, vi, vj = q[i], q[i + 1], v[i] * dt, v[i + 1] * dt
  h00, h10, h01, h11 = 2 * u**3 - 3 * u**2 + 1, u**3 - 2 * u**2 + u, -2 * u**3 + 3 * u**2, u**3 - u**2
  d00, d10, d01, d11 = 6 * u**2 - 6 * u, 3 * u**2 - 4 * u + 1, -6 * u**2 + 6 * u, 3 * u**2 - 2 * u
  qpos = h00 * qi + h10 * vi + h01 * qj + h11 * vj
  qvel = (d00 * qi + d10 * vi + d01 * qj + d11 * vj) / dt
  return jnp.clip(qpos, ref.joint_lower, ref.joint_upper), qvel


def _window(ref: LiveReference, dance: jax.Array, tau: jax.Array, speed: jax.Array, dt: float) -> jax.Array:
  """[H, J] the window a dance starting at tau holds (runtime._Playback): poses at tau - speed dt (H-1 .. 0)."""
  h = ref.model.config.window
  return sample_pose(ref, dance, tau - speed * dt * jnp.arange(h - 1, -1, -1, dtype=jnp.float32))[0]


def start(ref: LiveReference, dance: jax.Array, tau: jax.Array, speed: jax.Array, dt: float) -> LiveState:
  """A dance started at tau (runtime `play`), advanced once (the runtime's first step): its reference is the first
  observation's and q* the first target's."""
  dance = jnp.asarray(dance, jnp.int32)
  tau, speed = jnp.asarray(tau, jnp.float32), jnp.asarray(speed, jnp.float32)
  window = _window(ref, dance, tau, speed, dt)
  c = ref.model.config.channels
  zeros = Latents(*(jnp.zeros(c, jnp.float32) for _ in range(4)))
  state = LiveState(dance=dance, prev_dance=dance, tau=tau, prev_tau=tau, window=window, prev_window=window,
                    since_switch=jnp.int32(0), blending=jnp.bool_(False), speed=speed, speed_target=speed,
                    speed_rate=jnp.float32(0.0), latents=zeros, q_star=jnp.zeros(ref.qpos.shape[-1], jnp.float32))
  return advance(ref, state, dt)


def switch(ref: LiveReference, state: LiveState, dance: jax.Array, dt: float) -> LiveState:
  """Runtime `play(dance)` during a dance: the new dance from its beginning at the current speed; the current one
  becomes the one blended from (a blend still running drops its own previous dance, as the runtime does)."""
  dance = jnp.asarray(dance, jnp.int32)
  return state.replace(dance=dance, prev_dance=state.dance, tau=jnp.float32(0.0), prev_tau=state.tau,
                       window=_window(ref, dance, jnp.float32(0.0), state.speed, dt), prev_window=state.window,
                       since_switch=jnp.int32(0), blending=jnp.bool_(True))


def advance(ref: LiveReference, state: LiveState, dt: float) -> LiveState:
  """One runtime step at `state.speed`: both timelines move, both windows are encoded, blended while a switch
  runs (alpha as DanceController._alpha), and q* is decoded from the result."""
  speed = state.speed
  tau, prev_tau = state.tau + speed * dt, state.prev_tau + speed * dt
  window = jnp.concatenate([state.window[1:], sample_pose(ref, state.dance, tau)[0][None]])
  prev_window = jnp.concatenate([state.prev_window[1:], sample_pose(ref, state.prev_dance, prev_tau)[0][None]])
  since = state.since_switch + 1
  alpha = jnp.clip(since * dt / TRANSITION_S + 1e-9, 0.0, 1.0)
  with jax.default_matmul_precision(PAE_PRECISION):
    both = pae.encode(ref.model, jnp.stack([prev_window, window]))
    blended = latent_blend.blend(both[0], both[1], alpha)
    latents = jax.tree.map(lambda x, y: jnp.where(state.blending, x, y), blended, both[1])
    q_star = pae.decode(ref.model, latents)[-1]
  return state.replace(tau=tau, prev_tau=prev_tau, window=window, prev_window=prev_window, since_switch=since,
                       blending=state.blending & (alpha < 1.0), latents=latents, q_star=q_star)


def draw_start(ref: LiveReference, config: Any, key: jax.Array) -> LiveState:
  """An episode's start: a random dance, a random time on its track, a random speed where tempo changes are on
  (else 1)."""
  k_dance, k_tau, k_speed = jax.random.split(key, 3)
  dance = jax.random.randint(k_dance, (), 0, ref.num_dances)
  tau = jax.random.uniform(k_tau) * ref.num_frames[dance] / ref.fps
  speed = (jax.random.uniform(k_speed, minval=config.tempo_min, maxval=config.tempo_max)
           if config.tempo_change_rate_hz > 0 else jnp.float32(1.0))
  return start(ref, dance, tau, speed, config.ctrl_dt)


def step(ref: LiveReference, config: Any, state: LiveState, key: jax.Array) -> LiveState:
  """The events of one control step (tempo, then a switch, as a runtime caller's set_speed then play), then
  `advance`."""
  dt = config.ctrl_dt
  k_tempo, k_kind, k_speed, k_ramp, k_switch, k_dance = jax.random.split(key, 6)
  change = jax.random.uniform(k_tempo) < config.tempo_change_rate_hz * dt
  is_step = jax.random.uniform(k_kind) < config.tempo_step_share
  new_speed = jax.random.uniform(k_speed, minval=config.tempo_min, maxval=config.tempo_max)
  ramp_steps = jax.random.uniform(k_ramp, minval=config.tempo_ramp_min_s, maxval=config.tempo_ramp_max_s) / dt
  target = jnp.where(change, new_speed, state.speed_target)
  rate = jnp.where(change, jnp.where(is_step, jnp.inf, jnp.abs(new_speed - state.speed) / ramp_steps),
                   state.speed_rate)
  speed = state.speed + jnp.clip(target - state.speed, -rate, rate)
  state = state.replace(speed=speed.astype(jnp.float32), speed_target=target, speed_rate=rate)
  if config.switch_rate_hz > 0 and ref.num_dances > 1:
    go = jax.random.uniform(k_switch) < config.switch_rate_hz * dt
    other = jnp.mod(state.dance + jax.random.randint(k_dance, (), 1, ref.num_dances), ref.num_dances)
    state = jax.tree.map(lambda x, y: jnp.where(go, x, y), switch(ref, state, other, dt), state)
  return advance(ref, state, dt)
