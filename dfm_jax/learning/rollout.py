"""The closed-loop rollout of a policy in a DanceEnv that every scripted evaluation runs (evaluate, task_eval,
sim2sim, transitions, viz): deterministic, batched over rollouts, recording what the caller asks for at the reset
state and after every control step.

Rollout b plays clip clips[b] of the table (the env's, or `table`) from frame starts[b] (FLD: the table's first
start), reset with key b of jax.random.split(PRNGKey(seed), B); with `start_pose` = (q0, qd0) [B, J] its joints
start there instead of on the reference, or with (qpos [B, nq], qvel [B, nv]) the whole MuJoCo state does
(DanceEnv.reset_to's pose; `state_and_done` records such states), and with `commands` [B, T, 3] (yaw rate, head
pitch, head yaw) command k is set (DanceEnv.with_command) before the policy acts at step k. The policy's key at
step k is the k-th of jax.random.split(fold_in(reset key, 1), T). Rollouts run `batch` at a time through one
compiled program (the last batch padded with the last rollout): on the 2-core CPU machine one rollout of all 170
clips at once never returned (XLA's CPU runtime sat idle waiting on it, 2026-12-13).
"""

import functools
from typing import Any, Callable, Optional, Sequence

import jax
import jax.numpy as jnp
import numpy as np
from brax.envs import base as brax_base

from dfm_jax.learning import policy as policy_lib
from dfm_jax.learning.env import DanceEnv
from dfm_jax.learning.reference import ReferenceTable

Policy = Callable[[jax.Array, jax.Array], tuple[jax.Array, Any]]  # (obs, key) -> (action, extras)
Record = Callable[[DanceEnv, brax_base.State], Any]  # (env, state) -> a pytree of arrays


def qpos_and_done(env: DanceEnv, state: brax_base.State) -> dict[str, jax.Array]:
  """The full MuJoCo qpos [7 + J] and done [] (1.0 where the step ended in a fall)."""
  del env
  return {"qpos": state.pipeline_state.qpos, "done": state.done}


def state_and_done(env: DanceEnv, state: brax_base.State) -> dict[str, jax.Array]:
  """The whole MuJoCo state, qpos [nq] and qvel [nv] (a later rollout's start_pose), and done []."""
  del env
  return {"qpos": state.pipeline_state.qpos, "qvel": state.pipeline_state.qvel, "done": state.done}


def joints_and_done(env: DanceEnv, state: brax_base.State) -> dict[str, jax.Array]:
  """Joint positions q and velocities qd [J] each, in the robot's joint order, and done []."""
  q, qd = env.joint_state(state.pipeline_state)
  return {"q": q, "qd": qd, "done": state.done}


def rollout(env: DanceEnv, policy: Policy, clips: Sequence[int], num_steps: int, starts: Optional[Sequence[int]] = None,
            commands: Optional[np.ndarray] = None, start_pose: Optional[tuple[np.ndarray, np.ndarray]] = None,
            record: Record = qpos_and_done, batch: Optional[int] = None, seed: int = 0,
            table: Optional[ReferenceTable] = None,
            progress: Optional[Callable[[int, int], None]] = None) -> tuple[Any, Any]:
  """(first, steps): `record` of each rollout's reset state (leaves [B, ...]) and after each of its `num_steps`
  control steps (leaves [B, num_steps, ...]), as NumPy arrays; see the module docstring for the inputs.

  `record` must be one function object across calls (a module-level one) for the compiled program to be reused.
  `table` (default env.table) is an argument of the compiled program, so tables of one shape share it, and so are a
  loaded policy's weights (`policy_lib.Policy`), so policies of one network share it too. `batch`
  None runs all B rollouts at once; `progress(done, B)` is called after each batch."""
  clips = np.asarray(clips, np.int32).reshape(-1)
  n = len(clips)
  if n < 1 or num_steps < 0:
    raise ValueError(f"rollout: {n} rollouts of {num_steps} steps; expected >= 1 rollout and >= 0 steps")
  starts = np.zeros(n, np.int32) if starts is None else np.asarray(starts, np.int32).reshape(-1)
  if len(starts) != n:
    raise ValueError(f"rollout: {len(starts)} start frames for {n} rollouts")
  if commands is not None:
    commands = np.asarray(commands, np.float32)
    if commands.shape != (n, num_steps, 3):
      raise ValueError(f"rollout: commands {commands.shape}; expected ({n}, {num_steps}, 3) (yaw rate, head pitch, "
                       "head yaw per rollout and step)")
  if start_pose is not None:
    start_pose = tuple(np.asarray(x, np.float32) for x in start_pose)
    shapes = tuple(x.shape for x in start_pose)
    if shapes not in (((n, env.action_size),) * 2, ((n, env.mj_model.nq), (n, env.mj_model.nv))):
      raise ValueError(f"rollout: start_pose {list(shapes)}; expected (q0, qd0) of ({n}, {env.action_size}) each, "
                       f"or (qpos, qvel) of ({n}, {env.mj_model.nq}) and ({n}, {env.mj_model.nv})")
  batch = n if batch is None else max(1, min(batch, n))
  keys = jax.random.split(jax.random.PRNGKey(seed), n)
  table = env.table if table is None else table
  # A loaded policy's weights go in as an argument: one program for all policies of one network (policy_lib.Policy).
  apply, params = (policy.apply, policy.params) if isinstance(policy, policy_lib.Policy) else (policy, None)
  chunks = []
  for lo in range(0, n, batch):
    ids = np.minimum(np.arange(lo, lo + batch), n - 1)
    keep = min(batch, n - lo)
    inputs = [_take(x, ids) for x in (keys, clips, starts, commands, start_pose)]
    out = _chunk(env, apply, record, num_steps, params, table, *inputs)
    chunks.append(_take(jax.tree.map(np.asarray, out), slice(keep)))
    if progress is not None:
      progress(lo + keep, n)
  return jax.tree.map(lambda *xs: np.concatenate(xs), *chunks)


def _take(tree: Any, rows: Any) -> Any:
  """The `rows` of every leaf of `tree` (None stays None)."""
  return None if tree is None else jax.tree.map(lambda x: x[rows], tree)


@functools.partial(jax.jit, static_argnames=("env", "policy", "record", "num_steps"))
def _chunk(env: DanceEnv, policy: Callable[..., Any], record: Record, num_steps: int, params: Any,
           table: ReferenceTable, keys: jax.Array, clips: jax.Array, starts: jax.Array, commands: Optional[jax.Array],
           start_pose: Optional[tuple[jax.Array, jax.Array]]) -> tuple[Any, Any]:
  """One batch of `rollout` (leaves [batch, ...] and [batch, num_steps, ...]); `policy` is policy(obs, key), or with
  `params` policy(params, obs, key)."""
  env = env.with_table(table)

  def one(key, clip, start, cmds, pose):
    first = env.reset_to(key, clip, start, jnp.int32(0), pose)

    def body(state, inputs):
      key_step, cmd = inputs
      if cmd is not None:
        state = env.with_command(state, cmd[0], cmd[1:])
      action, _ = policy(state.obs, key_step) if params is None else policy(params, state.obs, key_step)
      state = env.step(state, action)
      return state, record(env, state)

    _, steps = jax.lax.scan(body, first, (jax.random.split(jax.random.fold_in(key, 1), num_steps), cmds))
    return record(env, first), steps

  return jax.vmap(one)(keys, clips, starts, commands, start_pose)
