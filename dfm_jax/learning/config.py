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
PHYSICS_IMPLS = ("jax", "warp")  # mjx.put_model's impl: MJX in JAX, or MuJoCo Warp through MJX (optional extra).
RESET_POOL_REFILLS = ("step", "iteration")  # When the reset pool is drawn afresh (DanceEnvConfig.reset_pool_refill).
WARP_GRAPH_MODES = ("NONE", "JAX", "WARP", "WARP_STAGED", "WARP_STAGED_EX")  # warp.JaxCallableGraphMode names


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
  def locomotion(cls) -> "RewardScales":
    """Table III, locomotion curriculum column."""
    return cls(yaw_rate_tracking=1.0, foot_slip=-0.15, feet_air_time=2.0)

  @classmethod
  def gaze(cls) -> "RewardScales":
    """Table III, gaze curriculum column."""
    return cls(head_orientation_tracking=0.7)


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
  reward_scales: RewardScales = RewardScales()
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
  # Training's auto-reset (env.wrap_for_training). 0: every step computes a fresh reset for every env and keeps it
  # where an episode ended (exact, but a reset costs about one physics substep per env per step). P > 0: only P
  # fresh resets per step, shared among the envs that ended, and the first episodes' time limits staggered so that
  # ends spread over the steps; not part of the paper, and the committed policies trained with 0.
  reset_pool_size: int = 0
  # "step": the P fresh resets are drawn on every step. "iteration" (lean trainer only): P fresh resets are drawn
  # once per PPO iteration, before its unroll, and the envs that end during it take them in turn (after P ends they
  # take them again, each with a random stream of its own). One batched reset per iteration instead of a small one
  # per step: on a GPU, 256 resets cost 62 % of what 8192 do (RESULTS.md, Speed; 256 per step are 14 % of a Warp
  # iteration). Size P for the ends of one iteration: num_envs * unroll_length * unrolls per iteration /
  # episode length, and more early in training, when falls end episodes sooner.
  reset_pool_refill: str = "step"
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
  # MJX's backend: "jax" (every committed policy), or "warp", MuJoCo Warp's kernels through MJX (MuJoCo Playground's
  # default; `pip install warp-lang==1.18.0`, the version mujoco-mjx 3.17.0's [warp] extra pins). Warp keeps one
  # contact buffer for all envs of a batch, sized warp_max_envs x 20 (a step here makes at most 19 contacts), so a
  # batch may hold at most warp_max_envs envs; and it runs on one device only.
  physics_impl: str = "jax"
  warp_max_envs: int = 8192
  warp_graph_mode: str = ""  # "": MJX's default (WARP on a GPU: Warp captures CUDA graphs); or one of WARP_GRAPH_MODES.

  def __post_init__(self):
    spec = robots.load_robot(self.robot)  # A RobotSpecError names the robots known.
    for name, value in (("ctrl_dt", spec.ctrl_dt), ("sim_dt", spec.sim_dt), ("scene_xml", str(spec.scene))):
      if not getattr(self, name):
        object.__setattr__(self, name, value)
    folder = pathlib.Path(self.scene_xml).parent
    if folder.parent == robots.ROBOTS_DIR and folder.name != self.robot:  # e.g. dataclasses.replace(robot=...)
      raise ValueError(f"DanceEnvConfig.scene_xml: found robot {folder.name!r}'s scene {self.scene_xml} for robot "
                       f"{self.robot!r}; expected its own: build DanceEnvConfig(robot={self.robot!r}), or set "
                       "ctrl_dt, sim_dt and scene_xml with it")
    if self.conditioning not in CONDITIONINGS:
      raise ValueError(f"DanceEnvConfig.conditioning: found {self.conditioning!r}; expected one of {CONDITIONINGS}")
    if self.task not in TASKS:
      raise ValueError(f"DanceEnvConfig.task: found {self.task!r}; expected one of {TASKS}")
    if self.action_mode not in ACTION_MODES:
      raise ValueError(f"DanceEnvConfig.action_mode: found {self.action_mode!r}; expected one of {ACTION_MODES}")
    ratio = self.ctrl_dt / self.sim_dt
    if abs(ratio - round(ratio)) > 1e-6 or round(ratio) < 1:
      raise ValueError(f"DanceEnvConfig.ctrl_dt / sim_dt: found {ratio}; expected a positive integer")
    for name in ("episode_length", "fld_start_stride"):
      if getattr(self, name) < 1:
        raise ValueError(f"DanceEnvConfig.{name}: found {getattr(self, name)}; expected >= 1")
    if self.solver_iterations < 0:
      raise ValueError(f"DanceEnvConfig.solver_iterations: found {self.solver_iterations}; expected >= 1, or 0 for "
                       "the scene XML's")
    if self.integrator and self.integrator not in INTEGRATORS:
      raise ValueError(f"DanceEnvConfig.integrator: found {self.integrator!r}; expected one of {INTEGRATORS}, or "
                       "'' for the scene XML's")
    if self.physics_impl not in PHYSICS_IMPLS:
      raise ValueError(f"DanceEnvConfig.physics_impl: found {self.physics_impl!r}; expected one of {PHYSICS_IMPLS}")
    if self.warp_graph_mode and self.warp_graph_mode not in WARP_GRAPH_MODES:
      raise ValueError(f"DanceEnvConfig.warp_graph_mode: found {self.warp_graph_mode!r}; expected one of "
                       f"{WARP_GRAPH_MODES}, or '' for MJX's default")
    if self.warp_max_envs < 1:
      raise ValueError(f"DanceEnvConfig.warp_max_envs: found {self.warp_max_envs}; expected >= 1")
    if self.reset_pool_size < 0:
      raise ValueError(f"DanceEnvConfig.reset_pool_size: found {self.reset_pool_size}; expected >= 0 (0: full reset)")
    if self.reset_pool_refill not in RESET_POOL_REFILLS:
      raise ValueError(f"DanceEnvConfig.reset_pool_refill: found {self.reset_pool_refill!r}; expected one of "
                       f"{RESET_POOL_REFILLS}")
    if self.reset_pool_refill == "iteration" and self.reset_pool_size == 0:
      raise ValueError("DanceEnvConfig.reset_pool_refill = 'iteration' draws reset_pool_size fresh resets per "
                       "iteration; found reset_pool_size 0: set env.reset_pool_size, e.g. 1024")
    for name in ("action_scale", "head_action_gain"):
      if not getattr(self, name) > 0:
        raise ValueError(f"DanceEnvConfig.{name}: found {getattr(self, name)}; expected > 0")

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
    """The config with `changes`; a new robot brings its own timing and scene unless `changes` set them."""
    if changes.get("robot", self.robot) != self.robot:
      changes = {"ctrl_dt": 0.0, "sim_dt": 0.0, "scene_xml": "", **changes}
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
    return cls(**data)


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
  """The curriculum stage's env: the imitation env with `task`'s command and Table III curriculum scales; gaze also
  widens the head's action scale (GAZE_HEAD_ACTION_GAIN)."""
  scales = {"locomotion": RewardScales.locomotion, "gaze": RewardScales.gaze}
  if task not in scales:
    raise ValueError(f"curriculum_env_config: task {task!r}; expected one of {sorted(scales)}")
  config = imitation.replace(task=task, reward_scales=scales[task]())
  return config.replace(head_action_gain=GAZE_HEAD_ACTION_GAIN) if task == "gaze" else config


TRAINERS = ("brax", "lean")
NETWORK_PRECISIONS = ("highest", "tensorfloat32")  # jax.default_matmul_precision names
NOT_BRAX_FIELDS = ("trainer", "network_precision")  # PPOConfig fields that choose our trainer's behaviour


@dataclasses.dataclass(frozen=True)
class PPOConfig:
  """brax `ppo.train` keyword arguments (same names, so a typo fails at the call).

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
  bootstrap_on_timeout: bool = False
  num_evals: int = 21  # Checkpoints and progress lines: num_evals - 1 epochs.
  num_resets_per_eval: int = 0  # Our wrapper resets each env fully on done (see env.wrap_for_training).
  action_repeat: int = 1
  seed: int = 0
  run_evals: bool = False  # brax's evaluator before training and after each epoch (tests of learning turn it on).
  num_eval_envs: int = 16  # brax compiles the evaluator's reset even when run_evals is off: keep it small.
  deterministic_eval: bool = True  # Evaluate the policy mean, so before/after numbers are not sampling noise.
  # Not a brax argument (brax_kwargs leaves it out): "brax" is brax's ppo.train (every device, processes too); "lean"
  # is lean_ppo.train, the same algorithm in a loop of ours that keeps the epoch on the devices (the local ones).
  trainer: str = "brax"
  # Not a brax argument either: the matmul precision of the actor and critic in the lean trainer. The MJX physics
  # keeps the process's `highest` (MuJoCo Playground). On an H100, TF32 cut SGD from 71 to 43 ms per iteration
  # (bench_ppo, experiments/RESULTS.md, "The two trainers"); training learned the same.
  network_precision: str = "highest"

  def __post_init__(self):
    if self.trainer not in TRAINERS:
      raise ValueError(f"PPOConfig.trainer: found {self.trainer!r}; expected one of {list(TRAINERS)}")
    if self.network_precision not in NETWORK_PRECISIONS:
      raise ValueError(f"PPOConfig.network_precision: found {self.network_precision!r}; expected one of "
                       f"{list(NETWORK_PRECISIONS)}")
    if self.network_precision != "highest" and self.trainer != "lean":
      raise ValueError(f"PPOConfig.network_precision = {self.network_precision!r} needs the lean trainer; set "
                       "--set ppo.trainer=lean, or ppo.network_precision=highest for brax's")
    if (self.batch_size * self.num_minibatches) % self.num_envs:
      raise ValueError(f"PPOConfig: batch_size * num_minibatches = {self.batch_size * self.num_minibatches} must be "
                       f"a multiple of num_envs = {self.num_envs} (brax ppo.train)")
    if self.num_evals < 2:
      raise ValueError(f"PPOConfig.num_evals: found {self.num_evals}; expected >= 2 (one checkpoint per epoch)")

  def replace(self, **changes) -> "PPOConfig":
    return dataclasses.replace(self, **changes)

  def to_json(self) -> dict[str, Any]:
    return dataclasses.asdict(self)

  def brax_kwargs(self) -> dict[str, Any]:
    """brax ppo.train's keyword arguments: every field but ours (NOT_BRAX_FIELDS)."""
    return {k: v for k, v in self.to_json().items() if k not in NOT_BRAX_FIELDS}

  @classmethod
  def from_json(cls, data: dict[str, Any], source: str = "<dict>") -> "PPOConfig":
    _check_fields(cls, data, source)
    return cls(**data)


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
  """The same arithmetic as brax ppo.train (num_training_steps_per_epoch = ceil(...)); lean_ppo follows it."""
  per_update = ppo.batch_size * ppo.unroll_length * ppo.num_minibatches * ppo.action_repeat
  epochs = ppo.num_evals - 1
  updates = math.ceil(ppo.num_timesteps / (epochs * per_update))
  return EpochPlan(per_update, updates * per_update, epochs)


def check_split_over_devices(ppo: PPOConfig, num_devices: int, devices: str) -> None:
  """Both trainers give each device num_envs / n envs and batch_size / n of every minibatch; `devices` names them
  in the message ("devices brax splits it over")."""
  for name in ("num_envs", "batch_size"):
    if getattr(ppo, name) % num_devices:
      raise ValueError(f"PPOConfig.{name} = {getattr(ppo, name)} is not divisible by the {num_devices} {devices}; "
                       f"set --set ppo.{name}=<a multiple of {num_devices}> or expose fewer devices "
                       "(CUDA_VISIBLE_DEVICES)")


@dataclasses.dataclass(frozen=True)
class NetworkConfig:
  """Actor and critic MLPs: DFM Motion Learning 3 x 256 ELU; the initial action std is rsl_rl's (FLD) 1.0."""
  hidden: tuple[int, ...] = (256, 256, 256)
  init_noise_std: float = 1.0

  def __post_init__(self):
    if not self.hidden or min(self.hidden) < 1:
      raise ValueError(f"NetworkConfig.hidden: found {self.hidden}; expected positive layer widths")
    if self.init_noise_std <= 0:
      raise ValueError(f"NetworkConfig.init_noise_std: found {self.init_noise_std}; expected > 0")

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
    return cls(**data)


def _check_fields(cls, data: Any, source: str) -> None:
  if not isinstance(data, dict):
    raise ValueError(f"{source}: found {type(data).__name__}; expected a JSON object for {cls.__name__}")
  known = {f.name for f in dataclasses.fields(cls)}
  unknown = sorted(set(data) - known)
  if unknown:
    raise ValueError(f"{source}: unknown {cls.__name__} fields {unknown}; expected a subset of {sorted(known)}")


def dumps(obj: Any) -> str:
  return json.dumps(obj.to_json() if hasattr(obj, "to_json") else obj, indent=2, sort_keys=True)
