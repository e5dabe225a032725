"""MJX dance-imitation env for aibo (DFM, Motion Learning): 400 Hz physics, 100 Hz PD joint-position targets.

A brax `Env` with pure `reset(rng)` / `step(state, action)`; its own bookkeeping is a typed `DanceInfo` in
`state.info["dance"]`. Use `wrap_for_training` as ppo.train's `wrap_env_fn`: brax's AutoResetWrapper restores the
*first* state of each env, which would replay one clip and start frame per env for the whole run; ours resets an
ended env to a fresh random clip and time.

Choices (the issue left them open):
- Action: target = q*_t + 0.25 a (action_mode "residual"), clipped to the joint limits. A zero action already
  tracks the reconstructed reference, so PPO only learns the corrections that balance and PD lag need; that learns
  within one 10-minute H100 run where home + scale*a (legged_gym's form, "home" mode) needs far longer. The cost:
  deployment must also decode q* (one decoder pass per control step).
- Episodes start on the designer's reference pose and joint velocity at a random clip and frame (FLD: a frame on
  the start grid), trunk upright and lowered so the lowest paw touches the floor. Episodes last 500 steps (5 s of
  the 6 s clips); looping clips wrap, others hold their last frame.
- Termination: a fall pair (trunk or head on the floor) in contact, trunk tilt above 1.2 rad, or non-finite
  physics. Time limits are truncations (brax's EpisodeWrapper), so the critic bootstraps them.
- Rewards are multiplied by ctrl_dt and clipped at 0 as in legged_gym/FLD, which DFM builds on; `reward/<term>`
  metrics hold the raw, unscaled terms, so `reward/joint_pos_imitation` is the exp term the 0.9 gate refers to.
- Time: at control step k after the start frame s, the physics moves to frame s + k, the reward compares q with
  q*_{s+k}, and the observation carries the reference of the next target frame s + k + 1.
- Curricula (config.task, issue #5; the paper gives no ranges): the command is drawn at reset and redrawn at
  Poisson times (mean 3 s), a share of 0.2 exactly zero, and appended to the observation. Locomotion: yaw rate
  U(-0.6, 0.6) rad/s about the trunk's z axis (an on-the-spot turn as in the paper's Fig. 8; the tracking width
  sqrt(0.06) = 0.24 rad/s). Gaze: head pitch U(-0.5, 0.4) and yaw U(-0.5, 0.5) rad (Fig. 9 commands 0.0, 0.3 and
  -0.5 pitch). The gaze reward compares the command with the head's orientation in the robot's heading frame
  (gravity-levelled, turned with the trunk's yaw), not with the head joints, so legs that tilt the trunk help
  the head, as the paper's Fig. 10 shows; with a level trunk and no head roll that orientation equals the
  head joint angles (same signs: pitch up, yaw left positive). The gaze curriculum gives the head joints a 0.6 rad
  action scale (config.GAZE_HEAD_ACTION_GAIN): with the legs' 0.25 rad the head could not reach a 0.5 rad command.
"""

import copy
from typing import Any, Optional

import flax.struct
import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from brax.envs import base as brax_base
from brax.envs.wrappers import training as brax_training
from mujoco import mjx

from dfm_jax import policy_io, robots
from dfm_jax.learning import live_reference, rewards
from dfm_jax.learning.config import DanceEnvConfig, resolve_physics_impl
from dfm_jax.learning.reference import ReferenceTable, clip_length, fld_latents_at, frame_index

REWARD_TERMS = ("joint_pos_imitation", "yaw_rate_tracking", "head_orientation_tracking", "torque",
                "joint_acceleration", "action_rate", "self_collision", "foot_slip", "feet_air_time")
PROPRIO_SIZE = policy_io.PROPRIO_SIZE  # q, qd, last action, foot contacts, gravity.
observation_size = policy_io.observation_size  # Table II, defined with the runtime's in policy_io.
# MJX-Warp buffers (robots/aibo/README.md, "MJX speed"): a step makes at most 19 contacts (one per pair, two for the
# trunk capsule on the floor) and 54 constraint rows (7 floor contacts x 4, 12 self-collision rows, 14 joint limits).
WARP_CONTACTS_PER_ENV = 20
WARP_CONSTRAINTS_PER_ENV = 64


@flax.struct.dataclass
class DanceInfo:
  """Per-env bookkeeping (scalars are [] per env; the Vmap wrapper adds the batch axis)."""
  rng: jax.Array
  clip: jax.Array  # int32 clip index into the ReferenceTable.
  start: jax.Array  # int32 start frame.
  fld_start: jax.Array  # int32 index into table.fld_starts (0 unless conditioning == "fld").
  step: jax.Array  # int32 control steps since the start.
  last_action: jax.Array  # [J]
  last_qvel: jax.Array  # [J]
  air_time: jax.Array  # [F] s since each foot left the floor.
  last_contact: jax.Array  # [F] bool
  yaw_rate_cmd: jax.Array  # [] rad/s (locomotion curriculum; 0 in dance imitation).
  head_cmd: jax.Array  # [2] head pitch, yaw in rad in the heading frame (gaze curriculum; 0 otherwise).
  live: Optional[live_reference.LiveState] = None  # The runtime-built reference (config.live_reference only).


def load_model(config: DanceEnvConfig) -> mujoco.MjModel:
  """The scene of `config.scene_xml` with the config's physics: sim_dt, and where set, the solver iterations, the
  integrator and no self-collision pairs (the speed study's options; all default to the XML's)."""
  if config.self_collision_contacts:
    model = mujoco.MjModel.from_xml_path(config.scene_xml)
  else:
    spec = mujoco.MjSpec.from_file(config.scene_xml)
    for pair in [p for p in spec.pairs if p.name.startswith("selfcol_")]:
      spec.delete(pair)
    model = spec.compile()
  model.opt.timestep = config.sim_dt
  if config.solver_iterations:
    model.opt.iterations = config.solver_iterations
  if config.integrator:
    model.opt.integrator = getattr(mujoco.mjtIntegrator, f"mjINT_{config.integrator.upper()}")  # config.INTEGRATORS
  return model


def put_model(model: mujoco.MjModel, impl: str = "jax", warp_graph_mode: str = "") -> mjx.Model:
  """mjx.put_model on MJX's `impl` backend. Warp: in `warp_graph_mode` ('' for MJX's default), and without its
  solver-iteration warnings, which its kernels print for every env whose Newton solve ends at the iteration limit,
  as 2 iterations here do by design (robots/aibo/README.md); the warnings for overflowing contact and constraint
  buffers stay on."""
  if impl != "warp":
    return mjx.put_model(model, impl=impl)
  try:
    import warp  # pylint: disable=import-outside-toplevel
  except ImportError as e:
    raise ValueError("DanceEnvConfig.physics_impl = 'warp' needs NVIDIA Warp: pip install warp-lang==1.19.0 (the "
                     "version mujoco-mjx 4.1.0 pins), or set env.physics_impl=jax") from e
  from mujoco.mjx.third_party.mujoco_warp._src.types import OverflowType  # pylint: disable=import-outside-toplevel
  graph_mode = getattr(warp.JaxCallableGraphMode, warp_graph_mode) if warp_graph_mode else None
  mjx_model = mjx.put_model(model, impl=impl, graph_mode=graph_mode)
  opt = mjx_model.opt._impl  # pylint: disable=protected-access
  quiet = int(opt.warn_overflow) & ~int(OverflowType.ITERATIONS | OverflowType.LS_ITERATIONS)
  return mjx_model.replace(opt=mjx_model.opt.replace(_impl=opt.replace(warn_overflow=quiet)))


class DanceEnv(brax_base.Env):
  """A robot (config.robot, aibo by default) imitating a reference motion; see the module docstring."""

  def __init__(self, config: DanceEnvConfig, table: ReferenceTable,
               live: Optional[live_reference.LiveReference] = None):
    """`live` (dance tracks and PAE, live_reference.from_library) is needed where config.live_reference: episodes
    then start on its dances and the table serves only the observation's size."""
    if config.live_reference and live is None:
      raise ValueError("DanceEnv: switch_rate_hz / tempo_change_rate_hz > 0 need live=live_reference.from_library("
                       "pae_model); or set env.switch_rate_hz=0 env.tempo_change_rate_hz=0")
    _check_table(config, table)
    config = resolve_physics_impl(config)[0]  # "auto": Warp or JAX, as train.py says at start.
    self.config = config
    self.robot = config.spec
    if config.task == "gaze" and not self.robot.head_joints:
      raise ValueError(f"DanceEnv: task 'gaze' needs head joints; robot '{self.robot.name}' has none "
                       f"(robots/{self.robot.name}/robot.json: head_joints)")
    if live is not None and live.qpos.shape[-1] != self.robot.num_joints:
      raise ValueError(f"DanceEnv: the live reference has {live.qpos.shape[-1]} joints; robot '{self.robot.name}' "
                       f"has {self.robot.num_joints} (build it from the robot's dances: "
                       f"live_reference.from_library(model, robot={self.robot.name!r}))")
    self.table = table
    self.live = live if config.live_reference else None
    self.mj_model = load_model(config)
    self.mjx_model = put_model(self.mj_model, config.physics_impl, config.warp_graph_mode)
    self._resolve_ids(self.mj_model)
    self._scales = {name: float(getattr(config.reward_scales, name)) for name in REWARD_TERMS}

  # --- Model ids, resolved once so the traced code only indexes.
  def _resolve_ids(self, m: mujoco.MjModel) -> None:
    src, spec = self.config.scene_xml, self.robot
    need = lambda kind, name: robots.model_id(m, kind, name, src, spec.name)
    joints = [need(mujoco.mjtObj.mjOBJ_JOINT, n) for n in spec.joint_names]
    self._qadr = np.array([m.jnt_qposadr[j] for j in joints])
    self._dadr = np.array([m.jnt_dofadr[j] for j in joints])
    self._act = np.array([need(mujoco.mjtObj.mjOBJ_ACTUATOR, n) for n in spec.joint_names])
    self._imu = need(mujoco.mjtObj.mjOBJ_SITE, spec.imu_site)
    self._trunk = need(mujoco.mjtObj.mjOBJ_BODY, spec.trunk_body)
    # The gaze terms look along the head body; a robot without head joints has no gaze task (checked in __init__).
    self._head = need(mujoco.mjtObj.mjOBJ_BODY, "head") if spec.head_joints else None
    self._feet = np.array([need(mujoco.mjtObj.mjOBJ_GEOM, f) for f in spec.feet])
    self._foot_radius = float(np.max(m.geom_size[self._feet, 0]))
    self._contact_sensor = np.array([m.sensor_adr[need(mujoco.mjtObj.mjOBJ_SENSOR, f"{f}_contact")]
                                     for f in spec.feet])
    vel = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SENSOR, f"{f}_vel") for f in spec.feet]
    self._foot_vel_sensor = np.array([m.sensor_adr[i] for i in vel]) if min(vel) >= 0 else None
    # Contacts are read through contact sensors only (data="found": the number of contacts of a geom pair), the
    # public way that works on both MJX backends; MJX-Warp keeps one contact buffer for the whole batch.
    contact_sensors = [i for i in range(m.nsensor) if m.sensor_type[i] == mujoco.mjtSensor.mjSENS_CONTACT]
    def sensors(prefix):
      return np.array([m.sensor_adr[i] for i in contact_sensors if m.sensor(i).name.startswith(prefix)], int)
    self._selfcol_sensor = sensors("selfcol_")
    self._fall_sensor = sensors("fall_")
    if len(self._fall_sensor) == 0:
      raise ValueError(f"{src}: no contact sensor named 'fall_*'; expected a sensor per fall geom of "
                       f"robots/{spec.name}/robot.json (fall_geoms)")
    self._home_qpos = np.array(m.key_qpos[need(mujoco.mjtObj.mjOBJ_KEY, "home")], dtype=np.float32)

  # --- brax Env interface.
  @property
  def observation_size(self) -> int:
    return observation_size(self.config.conditioning, self.table.channels, self.config.task, self.robot)

  @property
  def action_size(self) -> int:
    return self.robot.num_joints

  @property
  def backend(self) -> str:
    return "mjx"

  @property
  def dt(self) -> float:
    return self.config.ctrl_dt

  def reset(self, rng: jax.Array) -> brax_base.State:
    """Random clip and start frame (FLD: a start on the grid), robot on the reference pose and velocity."""
    rng, key_clip, key_start = jax.random.split(rng, 3)
    clip = jax.random.randint(key_clip, (), 0, self.table.num_clips)
    if self.live is not None:  # A dance of the live tracks and a time on it (live_reference.draw_start).
      return self._reset_to(rng, clip, jnp.int32(0), jnp.int32(0), live_reference.draw_start(self.live, self.config,
                                                                                             key_start))
    if self.config.conditioning == "fld":
      fld_start = jax.random.randint(key_start, (), 0, self.table.fld_starts.shape[0])
      start = self.table.fld_starts[fld_start]
    else:
      fld_start = jnp.int32(0)
      start = jax.random.randint(key_start, (), 0, clip_length(self.table, clip))  # a clip's own frames, no padding.
    return self.reset_to(rng, clip, start, fld_start)

  def reset_to(self, rng: jax.Array, clip: jax.Array, start: jax.Array, fld_start: jax.Array,
               pose: Optional[tuple[jax.Array, jax.Array]] = None) -> brax_base.State:
    """Deterministic reset to a given clip and start frame (evaluation uses it with start 0). Live reference:
    `clip` is the live dance, started at frame `start` of its track at speed 1. `pose` = (q0, qd0) [J] each: the
    joints start there instead of on the reference (a scripted start mid-motion); or a whole MuJoCo state (qpos
    [nq], qvel [nv]), root included, as a rollout recorded it (a start from a state the policy reached itself)."""
    live = None
    if self.live is not None:
      live = live_reference.start(self.live, clip, jnp.asarray(start, jnp.float32) / self.robot.motion_fps, 1.0,
                                  self.config.ctrl_dt)
    return self._reset_to(rng, clip, start, fld_start, live, pose)

  def _reset_to(self, rng: jax.Array, clip: jax.Array, start: jax.Array, fld_start: jax.Array,
                live: Optional[live_reference.LiveState],
                pose: Optional[tuple[jax.Array, jax.Array]] = None) -> brax_base.State:
    clip, start, fld_start = (jnp.asarray(x, jnp.int32) for x in (clip, start, fld_start))
    q0 = self.table.q_ref[clip, start]
    qd0 = self.table.qvel_ref[clip, start]
    if live is not None:  # On the live dance's pose, one advance before the first target (as the table's s, s + 1).
      q0, qd0 = live_reference.sample_pose(self.live, live.dance, live.tau - live.speed * self.config.ctrl_dt)
      qd0 = qd0 * live.speed
    if pose is not None:
      q0, qd0 = pose
    data = self._initial_data(q0, qd0)
    rng, key_cmd = jax.random.split(rng)
    yaw_rate_cmd, head_cmd = self._sample_command(key_cmd)
    info = DanceInfo(rng=rng, clip=clip, start=start, fld_start=fld_start, step=jnp.int32(0),
                     last_action=jnp.zeros(self.robot.num_joints), last_qvel=data.qvel[self._dadr],
                     air_time=jnp.zeros(len(self.robot.feet)), last_contact=jnp.ones(len(self.robot.feet), bool),
                     yaw_rate_cmd=yaw_rate_cmd, head_cmd=head_cmd, live=live)
    rng, key_noise = jax.random.split(rng)
    info = info.replace(rng=rng)
    metrics = {f"reward/{name}": jnp.float32(0.0) for name in REWARD_TERMS}
    obs = self._observation(data, info, key_noise)
    return brax_base.State(pipeline_state=data, obs=obs, reward=jnp.float32(0.0), done=jnp.float32(0.0),
                           metrics=metrics, info={"dance": info})

  def _make_data(self) -> mjx.Data:
    """A fresh mjx.Data of the config's backend. Warp: its contact buffer serves the whole batch (warp_max_envs x
    WARP_CONTACTS_PER_ENV) and its constraint rows are per env (WARP_CONSTRAINTS_PER_ENV)."""
    if self.config.physics_impl == "warp":
      return mjx.make_data(self.mj_model, impl="warp", naconmax=self.config.warp_max_envs * WARP_CONTACTS_PER_ENV,
                           njmax=WARP_CONSTRAINTS_PER_ENV)
    return mjx.make_data(self.mjx_model)

  def _initial_data(self, q0: jax.Array, qd0: jax.Array) -> mjx.Data:
    """Home root pose with the reference joints, lowered so the lowest paw rests on the floor; a whole MuJoCo state
    (q0 [nq], qd0 [nv]) is taken as it is."""
    if q0.shape[-1] == self.mj_model.nq:
      ctrl = jnp.zeros(self.mj_model.nu).at[self._act].set(q0[self._qadr])
      return mjx.forward(self.mjx_model, self._make_data().replace(qpos=q0, qvel=qd0, ctrl=ctrl))
    qpos = jnp.asarray(self._home_qpos).at[self._qadr].set(q0)
    qvel = jnp.zeros(self.mj_model.nv).at[self._dadr].set(qd0)
    data = self._make_data().replace(qpos=qpos, qvel=qvel, ctrl=jnp.zeros(self.mj_model.nu).at[self._act].set(q0))
    data = mjx.kinematics(self.mjx_model, data)
    lowest = jnp.min(data.geom_xpos[self._feet, 2]) - self._foot_radius
    data = data.replace(qpos=qpos.at[2].add(-lowest))
    return mjx.forward(self.mjx_model, data)

  def _sample_command(self, key: jax.Array) -> tuple[jax.Array, jax.Array]:
    """(yaw rate [], head pitch/yaw [2]) for config.task; zeros for the other task's command and in imitation."""
    c = self.config
    k_zero, k_yaw, k_pitch, k_head_yaw = jax.random.split(key, 4)
    keep = jax.random.uniform(k_zero) >= c.zero_command_prob
    yaw_rate = jax.random.uniform(k_yaw, minval=-c.yaw_rate_cmd_max, maxval=c.yaw_rate_cmd_max)
    head = jnp.stack([jax.random.uniform(k_pitch, minval=c.head_pitch_cmd_min, maxval=c.head_pitch_cmd_max),
                      jax.random.uniform(k_head_yaw, minval=-c.head_yaw_cmd_max, maxval=c.head_yaw_cmd_max)])
    yaw_rate = jnp.where(keep & (c.task == "locomotion"), yaw_rate, 0.0).astype(jnp.float32)
    head = jnp.where(keep & (c.task == "gaze"), head, 0.0).astype(jnp.float32)
    return yaw_rate, head

  def _resample_command(self, info: DanceInfo, key: jax.Array) -> DanceInfo:
    """Redraws the command with probability ctrl_dt / command_resample_mean_s (Poisson change times)."""
    if self.config.task == "imitation":
      return info
    k_when, k_cmd = jax.random.split(key)
    change = jax.random.uniform(k_when) < self.config.ctrl_dt / self.config.command_resample_mean_s
    yaw_rate, head = self._sample_command(k_cmd)
    return info.replace(yaw_rate_cmd=jnp.where(change, yaw_rate, info.yaw_rate_cmd),
                        head_cmd=jnp.where(change, head, info.head_cmd))

  def command(self, info: DanceInfo) -> jax.Array:
    """The command part of the observation: [] (imitation), [w*_z] (locomotion), [pitch*, yaw*] (gaze)."""
    if self.config.task == "locomotion":
      return info.yaw_rate_cmd[None]
    if self.config.task == "gaze":
      return info.head_cmd
    return jnp.zeros((0,), jnp.float32)

  def with_command(self, state: brax_base.State, yaw_rate: Any = 0.0, head: Any = (0.0, 0.0)) -> brax_base.State:
    """The state with its command set (evaluation sweeps; a per-env state, vmap it for batches). The next step
    may still redraw it unless command_resample_mean_s is inf."""
    info: DanceInfo = state.info["dance"]
    info = info.replace(yaw_rate_cmd=jnp.asarray(yaw_rate, jnp.float32) * (self.config.task == "locomotion"),
                        head_cmd=jnp.asarray(head, jnp.float32) * (self.config.task == "gaze"))
    n = self.config.command_size
    obs = state.obs.at[state.obs.shape[-1] - n:].set(self.command(info)) if n else state.obs
    return state.replace(obs=obs, info={**state.info, "dance": info})

  def step(self, state: brax_base.State, action: jax.Array) -> brax_base.State:
    """One 100 Hz control step: PD targets, 4 physics substeps, Table III rewards, termination, Table II obs."""
    info: DanceInfo = state.info["dance"]
    rng, key_noise, key_cmd = jax.random.split(info.rng, 3)
    k = info.step + 1
    frame = frame_index(self.table, info.clip, info.start + k)
    q_star = self._q_star(info, frame, k) if info.live is None else info.live.q_star
    target = self.joint_targets(q_star, action)
    data = state.pipeline_state.replace(ctrl=state.pipeline_state.ctrl.at[self._act].set(target))
    data = jax.lax.fori_loop(0, self.config.n_substeps, lambda _, d: mjx.step(self.mjx_model, d), data)

    contact = self._foot_contacts(data)
    terms, air_time = self._reward_terms(data, info, action, q_star, contact)
    reward = rewards.total(terms, self._scales, self.config.ctrl_dt if self.config.reward_dt_scaling else 1.0,
                           self.config.only_positive_rewards)
    gravity = self._gravity(data)
    tilt = jnp.arccos(jnp.clip(-gravity[2], -1.0, 1.0))
    finite = jnp.all(jnp.isfinite(data.qpos)) & jnp.all(jnp.isfinite(data.qvel))
    done = self.fall_contact(data) | (tilt > self.config.tilt_limit_rad) | ~finite

    info = info.replace(rng=rng, step=k, last_action=action, last_qvel=data.qvel[self._dadr], air_time=air_time,
                        last_contact=contact)
    if self.live is not None:  # Its events draw from a stream of their own, so the other draws stay as without.
      info = info.replace(live=live_reference.step(self.live, self.config, info.live, jax.random.fold_in(key_cmd, 7)))
    info = self._resample_command(info, key_cmd)
    obs = jnp.where(finite, self._observation(data, info, key_noise), 0.0)
    # Keep wrappers' extra metrics (brax's EvalWrapper adds "reward" at reset and expects it back).
    metrics = {**state.metrics, **{f"reward/{name}": jnp.where(finite, value, 0.0) for name, value in terms.items()}}
    return state.replace(pipeline_state=data, obs=obs, reward=jnp.where(finite, reward, 0.0),
                         done=done.astype(jnp.float32), metrics=metrics, info={**state.info, "dance": info})

  def with_table(self, table: ReferenceTable) -> "DanceEnv":
    """This env playing `table` instead of its own, with the same observation size; the table may be traced, so
    that one compiled program serves every table of its shape (learning.rollout)."""
    _check_table(self.config, table)
    env = copy.copy(self)
    env.table = table
    if env.observation_size != self.observation_size:
      raise ValueError(f"DanceEnv.with_table: the table (c = {table.channels} latent channels) gives observations "
                       f"of {env.observation_size}; the env's are {self.observation_size}")
    return env

  def joint_targets(self, q_star: jax.Array, action: jax.Array) -> jax.Array:
    """PD targets (policy_io.joint_targets): q* (residual mode) or the home pose, plus the per-joint action scale
    times the action, clipped to the joint limits."""
    return policy_io.joint_targets(q_star, action, self.config.joint_action_scale, self.config.action_mode, jnp,
                                   self.robot)

  # --- Reference lookup.
  def _q_star(self, info: DanceInfo, frame: jax.Array, k: jax.Array) -> jax.Array:
    if self.config.conditioning == "fld":
      k = jnp.minimum(k, self.table.fld_q_star.shape[2] - 1)
      return self.table.fld_q_star[info.clip, info.fld_start, k]
    return self.table.q_star[info.clip, frame]

  def _reference_obs(self, info: DanceInfo) -> jax.Array:
    """Reference part of the observation for the next target frame (start + step + 1), as a scripted table gives
    it (reference.scripted_table), or the live reference's."""
    if info.live is not None:
      return policy_io.latent_features(info.live.latents.phase, info.live.latents.frequency,
                                       info.live.latents.amplitude, info.live.latents.offset, jnp)
    k = info.step + 1
    frame = frame_index(self.table, info.clip, info.start + k)
    if self.table.features is not None:
      return self.table.features[info.clip, frame]
    if self.config.conditioning == "deepmimic":
      return policy_io.deepmimic_features(self.table.q_ref[info.clip, frame], frame, self.table.num_frames, jnp)
    if self.config.conditioning == "fld":
      phase, freq, amp, off = fld_latents_at(self.table.fld_latents0[info.clip, info.fld_start], k,
                                             self.config.ctrl_dt)
    else:
      phase, freq, amp, off = (x[info.clip, frame] for x in (self.table.phase, self.table.frequency,
                                                            self.table.amplitude, self.table.offset))
    return policy_io.latent_features(phase, freq, amp, off, jnp)

  # --- Sensors.
  def _foot_contacts(self, data: mjx.Data) -> jax.Array:
    return data.sensordata[self._contact_sensor] > 0.5

  def head_orientation(self, data: mjx.Data) -> jax.Array:
    """[pitch, yaw] of the head's forward axis in the heading frame (levelled, turned by the trunk's yaw): the
    gaze task's q_h. Pitch > 0 nose up, yaw > 0 to the left, as the head joints. Zeros without a head."""
    if self._head is None:
      return jnp.zeros(2)
    trunk = data.xmat[self._trunk]
    heading = jnp.arctan2(trunk[1, 0], trunk[0, 0])
    fwd = data.xmat[self._head][:, 0]
    c, s = jnp.cos(heading), jnp.sin(heading)
    x, y = c * fwd[0] + s * fwd[1], -s * fwd[0] + c * fwd[1]
    # Angles in the head's own chain order (pitch, then yaw on the pitched head): f = (cy cp, sy, cy sp).
    return jnp.stack([jnp.arctan2(fwd[2], x), jnp.arctan2(y, jnp.hypot(x, fwd[2]))])

  def placed_state(self, q0: jax.Array, qd0: jax.Array) -> tuple[jax.Array, jax.Array]:
    """The whole MuJoCo state (qpos [nq], qvel [nv]) in which a reset on joints (q0, qd0) [J] starts (reset_to's
    pose): the home root pose lowered onto the floor."""
    data = self._initial_data(q0, qd0)
    return data.qpos, data.qvel

  def joint_state(self, data: mjx.Data) -> tuple[jax.Array, jax.Array]:
    """Joint positions and velocities [J] each, in the robot's joint order."""
    return data.qpos[self._qadr], data.qvel[self._dadr]

  def yaw_rate(self, data: mjx.Data) -> jax.Array:
    """Trunk angular velocity about the body z axis (free-joint qvel[3:6] is already in the body frame)."""
    return data.qvel[5]

  def _gravity(self, data: mjx.Data) -> jax.Array:
    """Unit gravity direction in the IMU (body) frame: R^T (0, 0, -1)."""
    return -data.site_xmat[self._imu][2, :]

  def fall_contact(self, data: mjx.Data) -> jax.Array:
    """[] bool: the trunk or the head touches the floor (the fall_* contact sensors)."""
    return jnp.any(data.sensordata[self._fall_sensor] > 0.5)

  def self_collisions(self, data: mjx.Data) -> jax.Array:
    """[12] bool: which self-collision pairs touch (the selfcol_* contact sensors; all False when
    config.self_collision_contacts drops the pairs, since the sensors then find no contact)."""
    return data.sensordata[self._selfcol_sensor] > 0.5

  def _observation(self, data: mjx.Data, info: DanceInfo, key: jax.Array) -> jax.Array:
    """Table II (policy_io.observation) with uniform noise U(-s, s) (FLD) on q, qd and gravity."""
    noise = self.config.noise
    level = self.config.noise_level
    k_q, k_qd, k_g = jax.random.split(key, 3)
    uniform = lambda k, shape, s: level * s * jax.random.uniform(k, shape, minval=-1.0, maxval=1.0)
    q = data.qpos[self._qadr] + uniform(k_q, self._qadr.shape, noise.joint_pos)
    qd = data.qvel[self._dadr] + uniform(k_qd, self._dadr.shape, noise.joint_vel)
    gravity = self._gravity(data) + uniform(k_g, (3,), noise.gravity)
    contact = self._foot_contacts(data).astype(jnp.float32)
    return policy_io.observation(q, qd, info.last_action, contact, gravity, self._reference_obs(info),
                                 self.command(info), jnp)

  def _reward_terms(self, data: mjx.Data, info: DanceInfo, action: jax.Array, q_star: jax.Array,
                    contact: jax.Array) -> tuple[dict[str, jax.Array], jax.Array]:
    """Raw Table III terms, and the paws' updated air time (legged_gym's filtered first-contact rule)."""
    dt = self.config.ctrl_dt
    q, qd = data.qpos[self._qadr], data.qvel[self._dadr]
    contact_filt = contact | info.last_contact
    first_contact = (info.air_time > 0.0) & contact_filt
    air_time = info.air_time + dt
    yaw_rate = self.yaw_rate(data)
    if self._foot_vel_sensor is not None:
      foot_vel = jnp.stack([data.sensordata[a:a + 2] for a in self._foot_vel_sensor])
    else:
      foot_vel = jnp.zeros((len(self._feet), 2))
    terms = {
        "joint_pos_imitation": rewards.joint_pos_imitation(q_star, q),
        "yaw_rate_tracking": rewards.yaw_rate_tracking(info.yaw_rate_cmd, yaw_rate, self.config.yaw_rate_sigma_sq),
        "head_orientation_tracking": rewards.head_orientation_tracking(info.head_cmd, self.head_orientation(data),
                                                                       self.config.head_orientation_gain),
        "torque": rewards.torque(data.actuator_force[self._act]),
        "joint_acceleration": rewards.joint_acceleration(qd, info.last_qvel, dt),
        "action_rate": rewards.action_rate(action, info.last_action),
        "self_collision": rewards.self_collision(self.self_collisions(data)),
        "foot_slip": rewards.foot_slip(foot_vel, contact),
        "feet_air_time": rewards.feet_air_time(air_time, first_contact, self.config.air_time_threshold_s),
    }
    return terms, air_time * ~contact_filt


def _check_table(config: DanceEnvConfig, table: ReferenceTable) -> None:
  """Raises ValueError where `table` cannot serve an env of `config` (its conditioning, episode and robot)."""
  if config.conditioning == "fld" and table.fld_starts.shape[0] == 0:
    raise ValueError("DanceEnv: conditioning 'fld' needs a table built with conditioning 'fld' (fld_starts empty)")
  if config.conditioning != "deepmimic" and table.channels == 0:
    raise ValueError(f"DanceEnv: conditioning '{config.conditioning}' needs latents; the table has c = 0")
  if config.conditioning == "fld" and table.fld_q_star.shape[2] < config.episode_length + 1:
    raise ValueError(f"DanceEnv: FLD table covers {table.fld_q_star.shape[2]} steps; expected >= "
                     f"episode_length + 1 = {config.episode_length + 1}")
  spec = config.spec
  if table.q_ref.shape[-1] != spec.num_joints:
    raise ValueError(f"DanceEnv: the reference table has {table.q_ref.shape[-1]} joints; robot "
                     f"'{spec.name}' has {spec.num_joints} (build the table from its clips)")
  if table.features is not None:
    width = sum(w for _, w in policy_io.reference_layout(config.conditioning, table.channels, spec))
    if table.features.shape[-1] != width:
      raise ValueError(f"DanceEnv: the scripted table's features are {table.features.shape[-1]} wide; conditioning "
                       f"'{config.conditioning}' (c = {table.channels}) observes {width} (policy_io.reference_layout)")


def _is_data(x: Any) -> bool:
  return isinstance(x, mjx.Data)


def _is_warp_data(x: Any) -> bool:
  return _is_data(x) and x._impl is not None and x.impl == mjx.Impl.WARP  # pylint: disable=protected-access


def _per_env(tree: Any) -> Any:
  """`tree` without the `_impl` of its MJX-Warp data: one contact buffer for the whole batch (no leading env axis),
  which every step recomputes, so a reset need not touch it."""
  return jax.tree.map(lambda x: x.replace(_impl=None) if _is_warp_data(x) else x, tree, is_leaf=_is_data)


def _with_batch_part(tree: Any, like: Any) -> Any:
  """`tree` (from _per_env) with the MJX-Warp `_impl` of `like` put back."""
  return jax.tree.map(lambda x, y: x.replace(_impl=y._impl) if _is_warp_data(y) else x, tree, like,  # pylint: disable=protected-access
                      is_leaf=_is_data)


def where_done(done: jax.Array, if_done: Any, if_not: Any) -> Any:
  """Per env (leading axis), the leaves of `if_done` where done, else those of `if_not` (pytrees alike); MJX-Warp
  data keeps if_not's batch-wide `_impl`."""
  chosen = jax.tree.map(lambda x, y: jnp.where(done.reshape(done.shape + (1,) * (x.ndim - done.ndim)), x, y),
                        _per_env(if_done), _per_env(if_not))
  return _with_batch_part(chosen, if_not)


POOL_INFO = ("reset_pool", "reset_pool_used")  # FullResetWrapper's per-iteration pool in State.info.


class FullResetWrapper(brax_training.Wrapper):
  """Auto-reset that starts an ended env on a fresh random clip and time (brax's replays the first state).

  Wraps a batched env (EpisodeWrapper inside VmapWrapper); keeps brax's episode bookkeeping in `info`.
  pool_size 0: every step computes a fresh reset for every env and keeps it where the episode ended.
  pool_size P > 0: every step computes P fresh resets; the k-th env that ended this step takes reset k mod P (with
  a random stream of its own), and `reset` starts brax's step counters at U{0, ..., episode_length - 1}, so that
  time limits, and with them resets, spread over the steps instead of all falling on one.
  refill_per_iteration (P > 0): the P fresh resets live in `info["reset_pool"]` and are drawn afresh only by
  `refill_reset_pool`, which the trainer calls before each unroll; the envs that end take them in turn, counted
  by `info["reset_pool_used"]` (one count per env, all equal, so that it keeps the env axis that shard_map splits;
  the pool's axis is its P resets, split the same way). `reset` draws a first pool, which the first refill replaces.
  A caller that never refills reuses the same P resets for the whole run."""

  def __init__(self, env: brax_base.Env, pool_size: int = 0, episode_length: int = 1,
               refill_per_iteration: bool = False):
    super().__init__(env)
    if refill_per_iteration and not pool_size:
      raise ValueError("FullResetWrapper: refill_per_iteration needs pool_size > 0")
    self.pool_size = pool_size
    self.episode_length = episode_length
    self.refill_per_iteration = refill_per_iteration

  def _fresh_resets(self, keys: jax.Array) -> tuple[Any, jax.Array, DanceInfo]:
    """A fresh reset per key: per-env data (without Warp's batch buffer), observation and DanceInfo."""
    pool = self.env.reset(keys)
    return _per_env(pool.pipeline_state), pool.obs, pool.info["dance"]

  def _iteration_pool(self, key: jax.Array, size: int) -> tuple[Any, jax.Array, DanceInfo]:
    """The per-iteration pool: `size` fresh resets from a stream of its own (fold_in 4) of `key`."""
    return self._fresh_resets(jax.random.split(jax.random.fold_in(key, 4), size))

  def reset(self, rng: jax.Array) -> brax_base.State:
    state = self.env.reset(rng)
    if self.pool_size and "steps" in state.info:
      keys = jax.vmap(lambda k: jax.random.fold_in(k, 2))(rng)
      steps = jax.vmap(lambda k: jax.random.randint(k, (), 0, self.episode_length))(keys)
      state.info.update(steps=steps.astype(state.info["steps"].dtype))
    if self.refill_per_iteration:
      state.info.update(reset_pool=self._iteration_pool(rng[0], self.pool_size),
                        reset_pool_used=jnp.zeros(rng.shape[0], jnp.int32))
    return state

  def refill_reset_pool(self, state: brax_base.State) -> brax_base.State:
    """A fresh pool of the size the state holds (under shard_map: this device's share), none of it used yet."""
    if not self.refill_per_iteration:
      return state
    pool = self._iteration_pool(state.info["dance"].rng[0], state.info["reset_pool"][1].shape[0])
    return state.replace(info={**state.info, "reset_pool": pool,
                               "reset_pool_used": jnp.zeros_like(state.info["reset_pool_used"])})

  def step(self, state: brax_base.State, action: jax.Array) -> brax_base.State:
    if "steps" in state.info:
      state.info.update(steps=jnp.where(state.done, jnp.zeros_like(state.info["steps"]), state.info["steps"]))
    if self.refill_per_iteration:  # The pool's axis is its P resets, not the envs: kept, with its count, out of the
      pool, used = (state.info[k] for k in POOL_INFO)  # vmapped step.
      state = state.replace(info={k: v for k, v in state.info.items() if k not in POOL_INFO})
    state = self.env.step(state, action)
    keys = jax.vmap(lambda k: jax.random.fold_in(k, 1))(state.info["dance"].rng)
    done = state.done > 0.5
    info = state.info

    def take(pool, slot):  # Each ended env's reset from the pool, with its own new stream (keys).
      pipeline_state, obs, dance = jax.tree.map(lambda x: x[slot], pool)
      return pipeline_state, obs, dance.replace(rng=keys)

    if self.refill_per_iteration:  # The k-th end since the refill takes the pool's reset k mod P.
      fresh = take(pool, (used[0] + jnp.cumsum(done) - 1) % pool[1].shape[0])
      info = {**info, "reset_pool": pool, "reset_pool_used": used + jnp.sum(done, dtype=used.dtype)}
    elif self.pool_size and self.pool_size < done.shape[0]:  # Pool keys of their own: an env's new stream is keys.
      pool = self._fresh_resets(jax.vmap(lambda k: jax.random.fold_in(k, 3))(info["dance"].rng[:self.pool_size]))
      fresh = take(pool, (jnp.cumsum(done) - 1) % self.pool_size)
    else:
      full = self.env.reset(keys)
      fresh = (full.pipeline_state, full.obs, full.info["dance"])
    pipeline_state, obs, dance = where_done(done, fresh, (state.pipeline_state, state.obs, info["dance"]))
    return state.replace(pipeline_state=pipeline_state, obs=obs, info={**info, "dance": dance})


class HoldWhenDoneWrapper(brax_training.Wrapper):
  """No auto-reset, for evaluation: an env whose episode ended keeps its final state (done stays 1).

  brax's EvalWrapper adds up each env's first episode only and ignores the steps after it ends, so its metrics are
  those of FullResetWrapper, without FullResetWrapper's reset of every env on every step."""

  def step(self, state: brax_base.State, action: jax.Array) -> brax_base.State:
    return where_done(state.done > 0.5, state, self.env.step(state, action))


def wrap_for_training(env: brax_base.Env, episode_length: int, action_repeat: int = 1,
                      randomization_fn: Optional[Any] = None) -> brax_base.Env:
  """ppo.train `wrap_env_fn` (for its eval env too): EpisodeWrapper -> VmapWrapper -> FullResetWrapper with the
  DanceEnv's `config.reset_pool_size` and `reset_pool_refill`, or HoldWhenDoneWrapper where `config.auto_reset` is
  False. No domain randomisation."""
  if randomization_fn is not None:
    raise NotImplementedError("DanceEnv has no domain randomisation; pass randomization_fn=None")
  config = env.config
  env = brax_training.EpisodeWrapper(env, episode_length, action_repeat)
  env = brax_training.VmapWrapper(env)
  if not config.auto_reset:
    return HoldWhenDoneWrapper(env)
  return FullResetWrapper(env, config.reset_pool_size, episode_length,  # Pool 0 (unsized): full resets.
                          refill_per_iteration=config.reset_pool_refill == "iteration" and config.reset_pool_size > 0)
