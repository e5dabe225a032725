"""dfm_jax/xla_flags.py: what the entry points put in XLA_FLAGS, and that the MJX rollout which never finished on a
2-core CPU with XLA's concurrency-optimized scheduler (128 envs) finishes with the entry points' flags."""

import os
import pathlib

import pytest

from dfm_jax import xla_flags

ROOT = pathlib.Path(__file__).resolve().parents[1]


def test_defaults_add_the_gpu_flag_only_without_user_flags_and_always_turn_the_cpu_scheduler_off():
  environ = {}
  assert xla_flags.set_defaults(environ) == f"{xla_flags.GPU_DEFAULT} {xla_flags.CPU_SCHEDULER_OFF}"
  assert environ["XLA_FLAGS"] == f"{xla_flags.GPU_DEFAULT} {xla_flags.CPU_SCHEDULER_OFF}"
  assert xla_flags.set_defaults(environ) == environ["XLA_FLAGS"]  # Twice: nothing added.
  mine = {"XLA_FLAGS": "--xla_dump_to=/tmp/dump"}
  assert xla_flags.set_defaults(mine) == f"--xla_dump_to=/tmp/dump {xla_flags.CPU_SCHEDULER_OFF}"
  on = {"XLA_FLAGS": f"{xla_flags.CPU_SCHEDULER_OPTION}=true"}  # The user's own choice stays.
  assert xla_flags.set_defaults(on) == f"{xla_flags.CPU_SCHEDULER_OPTION}=true"
  assert xla_flags.set_defaults({"XLA_FLAGS": ""}) == xla_flags.CPU_SCHEDULER_OFF


_ROLLOUT_128_ENVS = """
from dfm_jax.experiments import bench_env  # sets the entry points' flags before jax starts
import jax
from dfm_jax.learning import env as env_lib, tiny
env = tiny.tiny_env("deepmimic")
state = jax.jit(env_lib.wrap_for_training(env, env.config.episode_length).reset)(
    jax.random.split(jax.random.key(0), 128))
qpos = bench_env.physics_rollout(env, 1)(state.pipeline_state, jax.random.key(1))
assert bool(jax.numpy.isfinite(qpos).all())
print("finished", qpos.shape)
"""


@pytest.mark.slow
def test_mjx_rollout_at_128_envs_finishes_with_the_entry_points_flags(run_in_fresh_process):
  """With the scheduler on (`--xla_cpu_enable_concurrency_optimized_scheduler=true` appended), this program waited
  forever on the 2-core CI-sized machine, every thread idle (jax 0.10.2)."""
  assert xla_flags.CPU_SCHEDULER_OFF in os.environ["XLA_FLAGS"]  # conftest set the entry points' flags.
  result = run_in_fresh_process(["-c", _ROLLOUT_128_ENVS], cwd=ROOT, timeout_s=300)
  assert "finished (128, 21)" in result.stdout
