"""Configs of the motion-learning stage: the dance-imitation env (DFM Tables II and III) and brax PPO (FLD's)."""

import dataclasses
import json
import math
import pathlib
from typing import Any

import numpy as np

from dfm_jax import policy_io, robot, robots
from dfm_jax.policy_io import ACTION_MODES, COMMAND_SIZE, CONDITIONINGS  # The policy's contract owns them.

TASKS = ("imitation", "locomotion", "gaze")  # What the command asks besides dancing: nothing, yaw rate, head angles.
INTEGRATORS = ("euler", "implicitfast")  # Offered for the speed study (MJX also has RK4, about 4x the cost).
# mjx.put_model's impl: MJX in JAX, or MuJoCo Warp through MJX (optional extra); "auto" resolves to one of them.
PHYSICS_IMPLS = ("auto", "jax", "warp")
RESET_POOL_REFILLS = ("step", "iteration")  # When the reset pool is drawn afresh (DanceEnvConfig.reset_pool_refill).
WARP_GRAPH_MODES = ("NONE", "JAX", "WARP", "WARP_STAGED", "WARP_STAGED_EX")  # warp.JaxCallableGraphMode names


class ConfigError(ValueError):
  """A config value out of its range, or two that do not fit together; the message names the field and the fix."""


@dataclasses.dataclass(frozen=True)
class RewardScales:
  """Reward scales, DFM Table III "Dance imitation" column. Costs are returned positive; the sign is here.

  The task terms (yaw rate, head orientation, foot slip, air time) are 0 in dance imitation; the locomotion and
  gaze curricula only change these numbers (`locomotion()` and `gaze()`, Table III columns 2 and 3).
  """
  joint_pos_imitation: float = 1.0  # exp(-||q* - q||^2)
  yaw_rate_tracking: float = 0.0  # exp(-|w*_z - w_z|^2 / 0.06)
  head_orientation_tracking: float = 0.0  # exp(-4 ||q*_h - q_h||^2)
  torque: float = -0.001  # ||tau||^2
  joint_acceleration: float = -2e-7  # ||qdd||^2
  action_rate: float = -0.01  # ||a*_{t-1} - a*_t||^2 ("joint target difference")
  self_collision: float = -10.0  # n_c
  foot_slip: float = 0.0  # sum_feet ||v_f,xy||^2 while in contact
  feet_air_time: float = 0.0  # sum_feet (t_air - 0.2) at touch-down

  @classmethod
  def locomotion(cls, base: "RewardScales | None" = None) -> "RewardScales":
    """Table III, locomotion curriculum column: its task terms over `base`'s (default Table III's) other scales."""
    return dataclasses.replace(base or cls(), yaw_rate_tracking=1.0, foot_slip=-0.15, feet_air_time=2.0)

  @classmethod
  def gaze(cls, base: "RewardScales | None" = None) -> "RewardScales":
    """Table III, gaze curriculum column: its task term over `base`'s (default Table III's) other scales."""
    return dataclasses.replace(base or cls(), head_orientation_tracking=0.7)

  @classmethod
  def for_robot(cls, spec: robots.RobotSpec) -> "RewardScales":
    """Dance imitation's scales for `spec`: Table III's, with the robot's own where its robot.json gives them."""
    known = {f.name for f in dataclasses.fields(cls)}
    for name, _ in spec.reward_scales:
      if name not in known:
        raise ConfigError(f"{spec.mjcf.parent / robots.ROBOT_FILE}: field 'reward_scales.{name}': found an unknown "
                          f"reward term; expected one of {', '.join(sorted(known))}")
    return dataclasses.replace(cls(), **dict(spec.reward_scales))


@dataclasses.dataclass(frozen=True)
class NoiseScales:
  """Uniform observation noise half-widths, DFM Table II "Noise Level"; drawn as U(-s, s) like FLD/legged_gym."""
  joint_pos: float = 0.01
  joint_vel: float = 1.5
  gravity: float = 0.05


@dataclasses.dataclass(frozen=True)
class DanceEnvConfig:
  """The dance-imitation env. Timing: DFM Motion Learning (400 Hz physics, 100 Hz control); rest: module docs of
  `dfm_jax.learning.env` say why each choice was made."""
  conditioning: str = "dfm"  # "dfm" | "fld" | "deepmimic": same env and rewards, different reference and obs.
  robot: str = robots.DEFAULT_ROBOT  # robots/<robot>/robot.json: joints, feet, timing and the scene.
  # 0 and "" follow the robot's spec (aibo: 100 Hz control and 400 Hz physics, the paper's; n_substeps = 4).
  ctrl_dt: float = 0.0
  sim_dt: float = 0.0
  scene_xml: str = ""
  episode_length: int = 500  # Control steps (5 s); clips are 6 s long.
  action_mode: str = "residual"  # "residual": target = q*_t + scale*a; "home": target = HOME_QPOS + scale*a.
  action_scale: float = 0.25  # rad per unit action (legged_gym ANYmal 0.25; FLD 0.5 on a non-residual target).
  # The head joints' scale is action_scale * head_action_gain. brax squashes actions into [-1, 1], so with gain 1 the
  # head can leave the dance's reference by at most 0.25 rad: too little for a 0.5 rad gaze command, so the gaze
  # curriculum sets GAZE_HEAD_ACTION_GAIN.
  head_action_gain: float = 1.0
  # None: Table III's, with the robot's own where its robot.json gives them (RewardScales.for_robot); so every
  # path that builds a config for a robot trains it with that robot's costs.
  reward_scales: RewardScales | None = None
  reward_dt_scaling: bool = True  # Multiply scaled terms by ctrl_dt as legged_gym / FLD do.
  only_positive_rewards: bool = True  # Clip the step total at 0 as FLD (legged_gym) does.
  noise: NoiseScales = NoiseScales()
  noise_level: float = 1.0  # Global multiplier on `noise` (0 for deterministic evaluation).
  tilt_limit_rad: float = 1.2  # Fall when the trunk tilts more than this (69 deg) from upright.
  air_time_threshold_s: float = 0.2  # Table III foot air time: sum (t_air - 0.2).
  yaw_rate_sigma_sq: float = 0.06  # Table III: exp(-|w*_z - w_z|^2 / 0.06).
  head_orientation_gain: float = 4.0  # Table III: exp(-4 ||q*_h - q_h||^2).
  fld_start_stride: int = 20  # FLD: episodes start on this frame grid so held-theta references are precomputed.
  # Curricula (issue #5; the paper gives no ranges, see dfm_jax.learning.env for the choices). The command is
  # sampled at reset and resampled at Poisson times, and appended to the observation (imitation: no command).
  task: str = "imitation"
  yaw_rate_cmd_max: float = 0.6  # rad/s: w*_z ~ U(-max, max), an on-the-spot turn (paper Fig. 8).
  head_pitch_cmd_min: float = -0.5  # rad: the paper's gaze figures command pitch 0.0, 0.3 and -0.5.
  head_pitch_cmd_max: float = 0.4
  head_yaw_cmd_max: float = 0.5  # rad: head yaw ~ U(-max, max).
  zero_command_prob: float = 0.2  # Share of commands that are exactly zero (plain dancing stays in the data).
  command_resample_mean_s: float = 3.0  # Mean time between command changes within an episode.
  # Training's auto-reset (env.wrap_for_training): P fresh resets drawn once per PPO iteration, before its unroll,
  # which the envs that end during it take in turn, and the first episodes' time limits staggered so that ends spread
  # over the steps. One batched reset per iteration instead of one per env per step: on an H100 it made training 11 %
  # faster and learned as well (experiments/RESULTS.md, "PPO training"). Not part of the paper. 0: the trainer sizes it
  # (`reset_pool_for`); an env wrapped outside the trainer with 0 resets every ended env afresh on each step.
  # "step" draws the P resets on every step instead, as the committed policies trained (with P = 0: full resets).
  reset_pool_size: int = 0
  reset_pool_refill: str = "iteration"
  # False for evaluation envs only: brax's evaluator counts each env's first episode, so an env that ended holds its
  # final state (env.HoldWhenDoneWrapper) instead of paying for a reset on every step; reset_pool_size is then unused.
  auto_reset: bool = True
  # Physics options over the scene XML's (implicitfast, Newton with 2 iterations, 18 contact pairs), for the speed
  # study of issue #4 (`bench_physics`); the defaults keep the XML, which every committed policy trained with.
  solver_iterations: int = 0  # 0: the XML's (2). MJX docs: Newton often converges in one.
  integrator: str = ""  # "": the XML's (implicitfast); or one of INTEGRATORS.
  # False drops the 12 selfcol_* contact pairs from the physics: legs may then pass through each other, and the
  # Table III self-collision penalty (which counts those pairs' contacts) is always 0.
  self_collision_contacts: bool = True
  # MJX's backend: "auto" is MuJoCo Warp's kernels through MJX (MuJoCo Playground's default; the `warp` extra,
  # warp-lang 1.19.0 as mujoco-mjx 4.1.0 pins) where warp-lang imports and one GPU is the only device, else MJX in
  # JAX ("jax", every committed policy); `resolve_physics_impl` says which. On an H100, PPO trained on Warp more than
  # twice as fast and its policy tracks as well (experiments/RESULTS.md, "PPO training"). Warp keeps one contact buffer
  # for all envs of a batch, sized warp_max_envs x 20 (a step makes at most 19 contacts): a batch holds at most
  # warp_max_envs.
  physics_impl: str = "auto"
  warp_max_envs: int = 8192
  # "": MJX's default (WARP on a GPU: Warp captures CUDA graphs); or one of WARP_GRAPH_MODES.
  warp_graph_mode: str = ""
  # Live reference (learning.live_reference; off for the paper's Table IV runs, which train on whole clips): the
  # reference built every step as the 100 Hz runtime builds it, with dance switches (0.5 s latent blend) and tempo
  # changes at Poisson times. Rates per env in events per second; 0 turns each off.
  switch_rate_hz: float = 0.0
  tempo_change_rate_hz: float = 0.0
  tempo_min: float = 0.5  # Speeds U(tempo_min, tempo_max): the runtime's speed range (RuntimeConfig.speed_range).
  tempo_max: float = 1.5
  tempo_step_share: float = 0.3  # Share of tempo changes that are steps; the others are linear ramps.
  tempo_ramp_min_s: float = 0.5  # Ramp durations U(min, max) in s.
  tempo_ramp_max_s: float = 2.0

  def __post_init__(self):
    spec = robots.load_robot(self.robot)  # A RobotSpecError names the robots known.
    if self.reward_scales is None:
      object.__setattr__(self, "reward_scales", RewardScales.for_robot(spec))
    for name, value in (("ctrl_dt", spec.ctrl_dt), ("sim_dt", spec.sim_dt), ("scene_xml", str(spec.scene))):
      if not getattr(self, name):
        object.__setattr__(self, name, value)
    folder = pathlib.Path(self.scene_xml).parent
    if folder.parent == robots.ROBOTS_DIR and folder.name != self.robot:  # e.g. dataclasses.replace(robot=...)
      raise ConfigError(f"DanceEnvConfig.scene_xml: found robot {folder.name!r}'s scene {self.scene_xml} for robot "
                       f"{self.robot!r}; expected its own: build DanceEnvConfig(robot={self.robot!r}) or use its "
                       "replace(robot=...), which bring the robot's timing, scene and reward scales, or set ctrl_dt, "
                       "sim_dt, scene_xml and reward_scales with it")
    if self.conditioning not in CONDITIONINGS:
      raise ConfigError(f"DanceEnvConfig.conditioning: found {self.conditioning!r}; expected one of {CONDITIONINGS}")
    if self.task not in TASKS:
      raise ConfigError(f"DanceEnvConfig.task: found {self.task!r}; expected one of {TASKS}")
    if self.action_mode not in ACTION_MODES:
      raise ConfigError(f"DanceEnvConfig.action_mode: found {self.action_mode!r}; expected one of {ACTION_MODES}")
    check_fields(self, counts=("episode_length", "fld_start_stride", "warp_max_envs"),
                 positive=("ctrl_dt", "sim_dt", "action_scale", "head_action_gain", "tilt_limit_rad",
                           "yaw_rate_sigma_sq"),
                 nonnegative=("noise_level", "air_time_threshold_s", "head_orientation_gain", "yaw_rate_cmd_max",
                              "head_yaw_cmd_max"),
                 finite=("head_pitch_cmd_min", "head_pitch_cmd_max"), unit=(("zero_command_prob", True),))
    if not self.command_resample_mean_s > 0:  # inf: the command is never redrawn (task_eval's fixed commands).
      raise ConfigError(f"DanceEnvConfig.command_resample_mean_s: found {self.command_resample_mean_s}; expected > 0 "
                        "(inf: never redrawn)")
    check_fields(self.noise, nonnegative=tuple(f.name for f in dataclasses.fields(self.noise)))
    check_fields(self.reward_scales, finite=tuple(f.name for f in dataclasses.fields(self.reward_scales)))
    ratio = self.ctrl_dt / self.sim_dt
    if abs(ratio - round(ratio)) > 1e-6 or round(ratio) < 1:
      raise ConfigError(f"DanceEnvConfig.ctrl_dt / sim_dt: found {ratio}; expected a positive integer")
    if self.head_pitch_cmd_min > self.head_pitch_cmd_max:
      raise ConfigError(f"DanceEnvConfig.head_pitch_cmd_min = {self.head_pitch_cmd_min} is above head_pitch_cmd_max "
                        f"= {self.head_pitch_cmd_max}; expected min <= max")
    if self.solver_iterations < 0:
      raise ConfigError(f"DanceEnvConfig.solver_iterations: found {self.solver_iterations}; expected >= 1, or 0 for "
                        "the scene XML's")
    if self.integrator and self.integrator not in INTEGRATORS:
      raise ConfigError(f"DanceEnvConfig.integrator: found {self.integrator!r}; expected one of {INTEGRATORS}, or "
                        "'' for the scene XML's")
    if self.physics_impl not in PHYSICS_IMPLS:
      raise ConfigError(f"DanceEnvConfig.physics_impl: found {self.physics_impl!r}; expected one of {PHYSICS_IMPLS}")
    if self.warp_graph_mode and self.warp_graph_mode not in WARP_GRAPH_MODES:
      raise ConfigError(f"DanceEnvConfig.warp_graph_mode: found {self.warp_graph_mode!r}; expected one of "
                        f"{WARP_GRAPH_MODES}, or '' for MJX's default")
    if self.reset_pool_size < 0:
      raise ConfigError(f"DanceEnvConfig.reset_pool_size: found {self.reset_pool_size}; expected >= 0 (0: the "
                        "trainer sizes it)")
    if self.reset_pool_refill not in RESET_POOL_REFILLS:
      raise ConfigError(f"DanceEnvConfig.reset_pool_refill: found {self.reset_pool_refill!r}; expected one of "
                        f"{RESET_POOL_REFILLS}")
    check_fields(self, nonnegative=("switch_rate_hz", "tempo_change_rate_hz"), positive=("tempo_min", "tempo_max",
                 "tempo_ramp_min_s", "tempo_ramp_max_s"), unit=(("tempo_step_share", True),))
    if self.tempo_min > self.tempo_max:
      raise ConfigError(f"DanceEnvConfig.tempo_min, tempo_max: found {self.tempo_min}, {self.tempo_max}; expected "
                        "0 < tempo_min <= tempo_max")
    if self.tempo_ramp_min_s > self.tempo_ramp_max_s:
      raise ConfigError(f"DanceEnvConfig.tempo_ramp_min_s, tempo_ramp_max_s: found {self.tempo_ramp_min_s}, "
                        f"{self.tempo_ramp_max_s}; expected 0 < min <= max")
    if self.live_reference and self.conditioning != "dfm":
      raise ConfigError(f"DanceEnvConfig.switch_rate_hz / tempo_change_rate_hz > 0 build the runtime's fresh "
                        f"encoding ('dfm'); found conditioning {self.conditioning!r}: set both to 0")

  @property
  def live_reference(self) -> bool:
    """True where episodes switch dance or change tempo (learning.live_reference builds their reference)."""
    return self.switch_rate_hz > 0 or self.tempo_change_rate_hz > 0

  @property
  def n_substeps(self) -> int:
    return int(round(self.ctrl_dt / self.sim_dt))

  @property
  def spec(self) -> robots.RobotSpec:
    return robots.load_robot(self.robot)

  @property
  def joint_action_scale(self) -> np.ndarray:
    """[J] rad per unit action in the robot's joint order: action_scale, times head_action_gain on the head."""
    return policy_io.joint_action_scale(self.action_scale, self.head_action_gain, self.spec)

  @property
  def command_size(self) -> int:
    return COMMAND_SIZE[self.task]

  def replace(self, **changes) -> "DanceEnvConfig":
    """The config with `changes`; a new robot brings its own timing, scene and reward scales unless `changes` set
    them."""
    if changes.get("robot", self.robot) != self.robot:
      changes = {"ctrl_dt": 0.0, "sim_dt": 0.0, "scene_xml": "", "reward_scales": None, **changes}
    return dataclasses.replace(self, **changes)

  def to_json(self) -> dict[str, Any]:
    return dataclasses.asdict(self)

  @classmethod
  def from_json(cls, data: dict[str, Any], source: str = "<dict>") -> "DanceEnvConfig":
    """Rebuilds a config saved by `to_json`; `source` names the file in errors."""
    data = dict(data)
    _check_fields(cls, data, source)
    if "reward_scales" in data:
      _check_fields(RewardScales, data["reward_scales"], f"{source}: reward_scales")
      data["reward_scales"] = RewardScales(**data["reward_scales"])
    if "noise" in data:
      _check_fields(NoiseScales, data["noise"], f"{source}: noise")
      data["noise"] = NoiseScales(**data["noise"])
    if "scene_xml" in data:
      data["scene_xml"] = _local_robot_path(data["scene_xml"])
    for name, value in LEGACY_ENV_DEFAULTS.items():  # What a config saved before the field existed trained with.
      data.setdefault(name, value)
    return _build(cls, data, source)


def resolve_physics_impl(config: DanceEnvConfig) -> tuple[DanceEnvConfig, str]:
  """(config with physics_impl "jax" or "warp", a line that says which and why). "auto" is Warp where warp-lang
  imports and the only device is a GPU (Warp runs on one device), MJX-JAX otherwise."""
  import jax  # pylint: disable=import-outside-toplevel
  if config.physics_impl != "auto":
    return config, f"physics: MJX-{'JAX' if config.physics_impl == 'jax' else 'Warp'} (env.physics_impl)"
  if jax.default_backend() != "gpu":
    return config.replace(physics_impl="jax"), f"physics: MJX-JAX (no GPU: {jax.default_backend()})"
  if jax.device_count() > 1:
    return config.replace(physics_impl="jax"), (f"physics: MJX-JAX ({jax.device_count()} devices; Warp runs on one: "
                                                 "CUDA_VISIBLE_DEVICES=0 for it)")
  try:
    import warp  # pylint: disable=import-outside-toplevel
  except ImportError:
    return config.replace(physics_impl="jax"), ("physics: MJX-JAX (warp-lang not installed; pip install -e '.[warp]' "
                                                "for MJX-Warp)")
  return config.replace(physics_impl="warp"), f"physics: MJX-Warp (warp-lang {warp.__version__} found)"


def reset_pool_for(config: DanceEnvConfig, num_envs: int, num_devices: int = 1) -> DanceEnvConfig:
  """config with its training reset pool sized: reset_pool_size 0 becomes num_envs / 4 (2048 at 8192 envs, the size
  measured fastest, experiments/RESULTS.md, "PPO training"), rounded up to a multiple of `num_devices`, which share
  it."""
  if config.reset_pool_size:
    return config
  size = max(num_envs // 4, 1)
  return config.replace(reset_pool_size=-(-size // num_devices) * num_devices)


# DanceEnvConfig fields whose default changed: a saved config without them trained with these values.
LEGACY_ENV_DEFAULTS = {"physics_impl": "jax", "reset_pool_refill": "step"}


def _local_robot_path(path: str) -> str:
  """A saved config names the scene by absolute path, in the checkout that trained it; where that path is missing
  here, the same file under this checkout's robots/ folder (committed policies load in any clone)."""
  parts = pathlib.PurePath(path).parts
  if pathlib.Path(path).exists() or "robots" not in parts:
    return path
  local = robot.ROBOTS_DIR.joinpath(*parts[len(parts) - parts[::-1].index("robots"):])
  return str(local) if local.exists() else path


# Gaze curriculum's head action scale: 2.4 x 0.25 = 0.6 rad, so the head can leave the dance by the 0.5 rad a gaze
# command asks (experiments/HISTORY.md, Fig. 8-10: with 0.25 rad the head reached 50-70 % of its command,
# with 0.6 rad 79-85 %). The paper gives no action scale.
GAZE_HEAD_ACTION_GAIN = 2.4


def curriculum_env_config(imitation: DanceEnvConfig, task: str) -> DanceEnvConfig:
  """The curriculum stage's env: the imitation env with `task`'s command and the Table III curriculum column's task
  terms over the robot's own costs (`RewardScales.for_robot`); gaze also widens the head's action scale
  (GAZE_HEAD_ACTION_GAIN)."""
  scales = {"locomotion": RewardScales.locomotion, "gaze": RewardScales.gaze}
  if task not in scales:
    raise ConfigError(f"curriculum_env_config: task {task!r}; expected one of {sorted(scales)}")
  config = imitation.replace(task=task, reward_scales=scales[task](RewardScales.for_robot(imitation.spec)))
  return config.replace(head_action_gain=GAZE_HEAD_ACTION_GAIN) if task == "gaze" else config


NETWORK_PRECISIONS = ("highest", "tensorfloat32")  # jax.default_matmul_precision names
LEARNING_RATE_SCHEDULES = ("ADAPTIVE_KL", "NONE")  # brax's ppo LearningRateSchedule names that lean_ppo implements
# Fields of run folders and policies saved by earlier versions, which a saved config may still hold. Each had one value
# that meant what the trainer does now (the other: a trainer or an option that is gone); from_json drops them then.
RETIRED_PPO_FIELDS = {"trainer": ("brax", "lean"), "bootstrap_on_timeout": (False,), "num_resets_per_eval": (0,)}


@dataclasses.dataclass(frozen=True)
class PPOConfig:
  """The PPO of `lean_ppo` (brax's algorithm and argument names).

  Defaults follow FLD's rsl_rl PPO (its MIT Humanoid config), which DFM adheres to: 4096 envs, 24 steps per
  env, 5 epochs, 4 minibatches, lr 1e-3 with adaptive KL (desired 0.01), clip 0.2, entropy 0.01, gamma 0.99,
  lambda 0.95, max grad norm 1.0, value coefficient 1.0 (rsl_rl's (R-V)^2 equals brax's 0.5 (R-V)^2 x 2, so 2.0),
  observation normalisation. `num_timesteps` is sized for one 10-minute H100 call.
  """
  num_timesteps: int = 60_000_000
  num_envs: int = 4096
  episode_length: int = 500  # Must equal DanceEnvConfig.episode_length (train.py checks).
  unroll_length: int = 24
  batch_size: int = 1024  # Trajectories per minibatch: num_envs / num_minibatches, so one unroll per update.
  num_minibatches: int = 4
  num_updates_per_batch: int = 5
  learning_rate: float = 1e-3
  learning_rate_schedule: str = "ADAPTIVE_KL"
  desired_kl: float = 0.01
  entropy_cost: float = 0.01
  discounting: float = 0.99
  gae_lambda: float = 0.95
  clipping_epsilon: float = 0.2
  max_grad_norm: float = 1.0
  vf_loss_coefficient: float = 2.0
  reward_scaling: float = 1.0
  normalize_observations: bool = True
  num_evals: int = 21  # Checkpoints and progress lines: num_evals - 1 epochs.
  action_repeat: int = 1
  seed: int = 0
  run_evals: bool = False  # brax's evaluator before training and after each epoch (tests of learning turn it on).
  num_eval_envs: int = 16
  deterministic_eval: bool = True  # Evaluate the policy mean, so before/after numbers are not sampling noise.
  # The matmul precision of the actor and critic; the MJX physics keeps the process's `highest` (as MuJoCo
  # Playground does). On an H100, TF32 cut SGD from 71 to 43 ms per iteration and training learned the same
  # (experiments/HISTORY.md, "The two trainers"); on a CPU it changes nothing.
  network_precision: str = "tensorfloat32"

  def __post_init__(self):
    check_fields(self, counts=("num_timesteps", "num_envs", "episode_length", "unroll_length", "batch_size",
                               "num_minibatches", "num_updates_per_batch", "action_repeat", "num_eval_envs"),
                 positive=("learning_rate", "desired_kl", "clipping_epsilon", "max_grad_norm", "reward_scaling"),
                 nonnegative=("vf_loss_coefficient",), finite=("entropy_cost",),
                 unit=(("discounting", False), ("gae_lambda", True)))
    if self.network_precision not in NETWORK_PRECISIONS:
      raise ConfigError(f"PPOConfig.network_precision: found {self.network_precision!r}; expected one of "
                         f"{list(NETWORK_PRECISIONS)}")
    if self.learning_rate_schedule not in LEARNING_RATE_SCHEDULES:
      raise ConfigError(f"PPOConfig.learning_rate_schedule: found {self.learning_rate_schedule!r}; expected one of "
                         f"{list(LEARNING_RATE_SCHEDULES)}")
    if (self.batch_size * self.num_minibatches) % self.num_envs:
      raise ConfigError(f"PPOConfig: batch_size * num_minibatches = {self.batch_size * self.num_minibatches} must be "
                         f"a multiple of num_envs = {self.num_envs} (each iteration unrolls every env); set "
                         "ppo.batch_size or ppo.num_minibatches")
    if self.num_evals < 2:
      raise ConfigError(f"PPOConfig.num_evals: found {self.num_evals}; expected >= 2 (one checkpoint per epoch)")

  def replace(self, **changes) -> "PPOConfig":
    return dataclasses.replace(self, **changes)

  def to_json(self) -> dict[str, Any]:
    return dataclasses.asdict(self)

  @classmethod
  def from_json(cls, data: dict[str, Any], source: str = "<dict>") -> "PPOConfig":
    """Rebuilds a config saved by `to_json`; `source` names the file in errors. A field that is retired
    (RETIRED_PPO_FIELDS) is dropped where it holds what the trainer does, refused otherwise; a field that the save
    predates gets the value it meant then (network_precision: `highest`)."""
    if not isinstance(data, dict):
      _check_fields(cls, data, source)
    data = dict(data)
    for name, meaning_now in RETIRED_PPO_FIELDS.items():
      if name in data:
        value = data.pop(name)
        if value not in meaning_now:
          raise ConfigError(f"{source}: PPOConfig.{name} = {value!r} is no longer supported; expected one of "
                             f"{list(meaning_now)} or the field removed")
    data.setdefault("network_precision", "highest")
    _check_fields(cls, data, source)
    return _build(cls, data, source)


@dataclasses.dataclass(frozen=True)
class EpochPlan:
  """PPO runs num_evals - 1 epochs of `epoch_steps` env steps; a resume trains the remaining ones."""
  steps_per_update: int  # batch_size * unroll_length * num_minibatches
  epoch_steps: int
  num_epochs: int

  @property
  def total_steps(self) -> int:
    return self.epoch_steps * self.num_epochs


def plan_epochs(ppo: PPOConfig) -> EpochPlan:
  """brax ppo.train's arithmetic (num_training_steps_per_epoch = ceil(...)), which lean_ppo follows."""
  per_update = ppo.batch_size * ppo.unroll_length * ppo.num_minibatches * ppo.action_repeat
  epochs = ppo.num_evals - 1
  updates = math.ceil(ppo.num_timesteps / (epochs * per_update))
  return EpochPlan(per_update, updates * per_update, epochs)


def check_split_over_devices(ppo: PPOConfig, num_devices: int, devices: str) -> None:
  """Each device takes num_envs / n envs and batch_size / n of every minibatch; `devices` names them in the message
  ("local devices the trainer splits it over")."""
  for name in ("num_envs", "batch_size"):
    if getattr(ppo, name) % num_devices:
      raise ConfigError(f"PPOConfig.{name} = {getattr(ppo, name)} is not divisible by the {num_devices} {devices}; "
                        f"set --set ppo.{name}=<a multiple of {num_devices}> or expose fewer devices "
                        "(CUDA_VISIBLE_DEVICES)")


@dataclasses.dataclass(frozen=True)
class NetworkConfig:
  """Actor and critic MLPs: DFM Motion Learning 3 x 256 ELU; the initial action std is rsl_rl's (FLD) 1.0."""
  hidden: tuple[int, ...] = (256, 256, 256)
  init_noise_std: float = 1.0

  def __post_init__(self):
    if not self.hidden or min(self.hidden) < 1:
      raise ConfigError(f"NetworkConfig.hidden: found {self.hidden}; expected positive layer widths")
    if self.init_noise_std <= 0:
      raise ConfigError(f"NetworkConfig.init_noise_std: found {self.init_noise_std}; expected > 0")

  def replace(self, **changes) -> "NetworkConfig":
    return dataclasses.replace(self, **changes)

  def to_json(self) -> dict[str, Any]:
    return {"hidden": list(self.hidden), "init_noise_std": self.init_noise_std}

  @classmethod
  def from_json(cls, data: dict[str, Any], source: str = "<dict>") -> "NetworkConfig":
    _check_fields(cls, data, source)
    data = dict(data)
    if "hidden" in data:
      data["hidden"] = tuple(int(h) for h in data["hidden"])
    return _build(cls, data, source)


def _check_fields(cls, data: Any, source: str) -> None:
  if not isinstance(data, dict):
    raise ConfigError(f"{source}: found {type(data).__name__}; expected a JSON object for {cls.__name__}")
  known = {f.name for f in dataclasses.fields(cls)}
  unknown = sorted(set(data) - known)
  if unknown:
    raise ConfigError(f"{source}: unknown {cls.__name__} fields {unknown}; expected a subset of {sorted(known)}")


def _build(cls, data: dict[str, Any], source: str):
  """cls(**data), with a value of the wrong type (a string for a count) reported as a ConfigError naming `source`."""
  try:
    return cls(**data)
  except ConfigError as e:
    raise ConfigError(f"{source}: {e}") from None
  except TypeError as e:
    raise ConfigError(f"{source}: {cls.__name__}: {e}") from None


def check_fields(config: Any, counts=(), positive=(), nonnegative=(), finite=(), unit=()) -> None:
  """Range checks of a config's fields, each failing with the field, its value and the expected range: `counts`
  integers >= 1, `positive` finite > 0, `nonnegative` finite >= 0, `finite` any finite number, `unit` (name,
  zero_allowed) in (0, 1] or [0, 1]."""
  name_of = lambda field: f"{type(config).__name__}.{field}"
  def number(field):
    value = getattr(config, field)
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
      raise ConfigError(f"{name_of(field)}: found {value!r}; expected a number")
    if not math.isfinite(value):
      raise ConfigError(f"{name_of(field)}: found {value}; expected a finite number")
    return value
  for field in counts:
    value = getattr(config, field)
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
      raise ConfigError(f"{name_of(field)}: found {value!r}; expected an integer >= 1")
  for field in positive:
    if not number(field) > 0:
      raise ConfigError(f"{name_of(field)}: found {getattr(config, field)}; expected > 0")
  for field in nonnegative:
    if not number(field) >= 0:
      raise ConfigError(f"{name_of(field)}: found {getattr(config, field)}; expected >= 0")
  for field in finite:
    number(field)
  for field, zero_allowed in unit:
    value = number(field)
    if not (0 <= value <= 1 if zero_allowed else 0 < value <= 1):
      raise ConfigError(f"{name_of(field)}: found {value}; expected {'0 <=' if zero_allowed else '0 <'} value <= 1")


def dumps(obj: Any) -> str:
  return json.dumps(obj.to_json() if hasattr(obj, "to_json") else obj, indent=2, sort_keys=True)
