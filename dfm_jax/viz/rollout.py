"""Rolling a dance policy out in the MJX env for viewing (one env, deterministic), and the fallbacks a newcomer
needs when no trained policy is committed: an untrained network of the same shape.

A rollout starts with `DanceEnv.reset_to(clip, start)` and records, at each of the T + 1 states (start included),
the simulated qpos [21], the designer's reference q_ref [14] and the PAE reconstruction q* [14] that the reward
compares against, all at the 100 Hz control rate.
"""

import dataclasses
import pathlib

import jax
import jax.numpy as jnp
import numpy as np

from dfm_jax import robot, robots
from dfm_jax.learning import policy as policy_lib
from dfm_jax.learning import rollout as rollout_lib
from dfm_jax.learning.env import DanceEnv
from dfm_jax.learning.reference import ReferenceTable, frame_index

TRAIN_COMMAND = "make train-dance  (python -m dfm_jax.experiments.train_dance --out runs/train-dance)"


@dataclasses.dataclass(frozen=True)
class Rollout:
  qpos: np.ndarray  # [T + 1, 21] simulated MuJoCo qpos.
  q_ref: np.ndarray  # [T + 1, 14] designed reference at the same frames.
  q_star: np.ndarray  # [T + 1, 14] PAE reconstruction (the imitation target).
  reward: np.ndarray  # [T]
  done: np.ndarray  # [T] 1.0 where the env reported a fall (later steps keep simulating the fallen robot).
  fps: float = robot.MOTION_FPS

  @property
  def joint_qpos(self) -> np.ndarray:
    return self.qpos[:, 7:]

  def tracking_error(self, target: str = "q_ref") -> np.ndarray:
    """[T + 1, 14] |q - target| in rad, target 'q_ref' (the designer's motion) or 'q_star'."""
    return np.abs(self.joint_qpos - getattr(self, target))


def committed_policy_dir(name: str = "dfm", robot: str = robots.DEFAULT_ROBOT) -> pathlib.Path:
  """Where a robot's committed policy folder is expected (`policy.committed_dir`): aibo's
  dfm_jax/learning/policies/<name>/, another robot's policies/<robot>/<name>/."""
  return policy_lib.committed_dir(robot) / name


def load_committed_policy(name: str = "dfm", robot: str = robots.DEFAULT_ROBOT):
  """(policy, env config, meta) of the committed policy, or raises FileNotFoundError saying how to make one."""
  folder = committed_policy_dir(name, robot)
  if not (folder / policy_lib.META_FILE).exists():
    raise FileNotFoundError(f"No committed '{name}' dance policy at {folder}. Train one with {TRAIN_COMMAND} and "
                            f"copy its policy/ folder to {folder}")
  return policy_lib.load_policy(folder)


def untrained_policy(observation_size: int, seed: int = 0,
                     hidden: tuple[int, ...] = (32, 32)) -> rollout_lib.Policy:
  """A freshly initialised brax PPO policy (deterministic mean action): what the pipeline looks like untrained."""
  from brax.training.agents.ppo import networks as ppo_networks  # pylint: disable=import-outside-toplevel
  networks = policy_lib.network_factory(hidden)(observation_size, robot.NUM_JOINTS)
  params = networks.policy_network.init(jax.random.PRNGKey(seed))
  return ppo_networks.make_inference_fn(networks)((None, params), deterministic=True)


def _record(env: DanceEnv, state) -> dict[str, jax.Array]:
  """What a viewing rollout keeps of each state: qpos, reward and done."""
  del env
  return {"qpos": state.pipeline_state.qpos, "reward": state.reward, "done": state.done}


def rollout(env: DanceEnv, policy: rollout_lib.Policy, clip: int = 0, num_steps: int = 300, start: int = 0,
            seed: int = 0) -> Rollout:
  """Runs `num_steps` control steps of `policy` on clip `clip` of the env's table from frame `start`."""
  table: ReferenceTable = env.table
  if not 0 <= clip < table.num_clips:
    raise ValueError(f"rollout: clip {clip} not in the table's {table.num_clips} clips")
  if num_steps < 1:
    raise ValueError(f"rollout: num_steps {num_steps}; expected >= 1")
  first, steps = rollout_lib.rollout(env, policy, [clip], num_steps, starts=[start], record=_record, seed=seed)
  frames = frame_index(table, jnp.int32(clip), start + jnp.arange(num_steps + 1))
  return Rollout(qpos=np.concatenate([first["qpos"], steps["qpos"][0]]),
                 q_ref=np.asarray(table.q_ref[clip, frames]), q_star=np.asarray(table.q_star[clip, frames]),
                 reward=steps["reward"][0], done=steps["done"][0], fps=1.0 / env.config.ctrl_dt)


def transition_table(model, clip_a, clip_b, switch_s: float, rep=None, duration_s: float | None = None
                     ) -> ReferenceTable:
  """A one-clip ReferenceTable that dances A, then moves to B by latent interpolation (DFM, Hardware Inference).

  Latents are each clip's fresh encodings; from `switch_s` on they are blended A -> B over
  `representation.latent_blend.TRANSITION_S` and q* is their reconstruction. q_ref switches hard from A to B (what the
  designer's two clips say); its velocities are those of A, then B.
  """
  from dfm_jax import representation  # pylint: disable=import-outside-toplevel
  from dfm_jax.representation import latent_blend  # pylint: disable=import-outside-toplevel
  rep = rep or representation
  n = min(clip_a.num_frames, clip_b.num_frames) if duration_s is None else int(round(duration_s * robot.MOTION_FPS))
  if n > min(clip_a.num_frames, clip_b.num_frames):
    raise ValueError(f"transition_table: {n} frames asked; clips have {clip_a.num_frames} and {clip_b.num_frames}")
  lat_a = rep.encode_clip(model, clip_a.qpos, clip_a.loop)[:n]
  lat_b = rep.encode_clip(model, clip_b.qpos, clip_b.loop)[:n]
  alpha = latent_blend.ramp(jnp.arange(n) / robot.MOTION_FPS - switch_s)
  lat = latent_blend.blend(lat_a, lat_b, alpha)
  q_star = jnp.asarray(rep.reconstruct(model, lat), jnp.float32)
  after = (np.arange(n) / robot.MOTION_FPS >= switch_s)[:, None]
  q_ref = np.where(after, clip_b.qpos[:n], clip_a.qpos[:n]).astype(np.float32)
  qvel_ref = np.where(after, clip_b.qvel[:n], clip_a.qvel[:n]).astype(np.float32)
  c = lat.phase.shape[-1]
  f32 = lambda x: jnp.asarray(x, jnp.float32)[None]
  return ReferenceTable(q_ref=f32(q_ref), qvel_ref=f32(qvel_ref), q_star=q_star[None], phase=f32(lat.phase),
                        frequency=f32(lat.frequency), amplitude=f32(lat.amplitude), offset=f32(lat.offset),
                        loop=jnp.zeros((1,), bool), fld_starts=jnp.zeros((0,), jnp.int32),
                        fld_q_star=jnp.zeros((1, 0, 1, 14)), fld_latents0=jnp.zeros((1, 0, 4, c)))


__all__ = ["Rollout", "TRAIN_COMMAND", "committed_policy_dir", "load_committed_policy", "rollout",
           "transition_table", "untrained_policy"]
