"""Shared test setup: JAX on CPU with a persistent compilation cache, so repeated runs compile once; and the tiny
DFM env that several test files share (each compiled env program costs ~15 s cold on 2 cores, so every file uses it
and `dfm_jax.learning.tiny`'s sizes rather than building its own). The tiny training run lives in
test_train_dance.py, next to every test that uses it."""

import os
import pathlib
import subprocess
import sys

from dfm_jax import xla_flags  # imports no jax: it sets XLA_FLAGS, which XLA reads once, at start

os.environ.setdefault("JAX_PLATFORMS", "cpu")
os.environ.setdefault("MPLBACKEND", "Agg")
# As `dfm_jax.experiments.train_dance` sets it for its own process (and so for the notebook kernels that the tests
# start, which inherit this environment): one precision everywhere, so identical programs share the compilation cache.
os.environ.setdefault("JAX_DEFAULT_MATMUL_PRECISION", "highest")
# The suite is bound by XLA's CPU compilation, not by running: LLVM without its optimisation passes compiles the tiny
# env's reset and step in about 60 % of the time and runs them about 1.7 times slower, and XLA's older loop emitters
# instead of its fusion emitters halve that again (experiments/RESULTS.md, "Test suite"). Appended, so subprocesses
# that add flags of their own keep them; DFM_JAX_TEST_XLA_OPT=1 turns them off.
TEST_XLA_FLAGS = "--xla_backend_optimization_level=0 --xla_cpu_use_fusion_emitters=false"
if os.environ.get("DFM_JAX_TEST_XLA_OPT") != "1" and TEST_XLA_FLAGS not in os.environ.get("XLA_FLAGS", ""):
  os.environ["XLA_FLAGS"] = f"{os.environ.get('XLA_FLAGS', '')} {TEST_XLA_FLAGS}".strip()
# The entry points' own flags (dfm_jax/xla_flags.py), here too: the programs of the tests and of the entry points
# they start as subprocesses are then compiled with the same flags and share the persistent cache.
xla_flags.set_defaults()

import jax  # noqa: E402
import pytest  # noqa: E402

_CACHE = pathlib.Path(os.environ.get("DFM_JAX_CACHE", pathlib.Path(__file__).resolve().parents[1] / ".cache" / "jax"))
jax.config.update("jax_compilation_cache_dir", str(_CACHE))
os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", str(_CACHE))  # entry points that tests start as subprocesses
jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)


# The files that compile most (CI's --durations, about 100-400 s each on 2 cores), started first, so that no worker is
# left with one of them while the other has finished (Makefile: --no-loadscope-reorder keeps this order; other files
# follow in collection order). train_dance and then the notebooks come after the curriculum chains, whose imitation,
# gaze and evaluation programs they load from the persistent cache: the other worker reaches them after three files
# (xdist hands each worker a second file at once and a new one as it finishes one), once the chains have written them.
HEAVY_FILES = ("test_curriculum.py", "test_multidevice.py", "test_env.py", "test_transitions_experiment.py",
               "test_train_dance.py", "test_notebooks.py", "test_live_reference.py", "test_demo.py",
               "test_bench_ppo.py", "test_humanoid_env.py", "test_bench_physics.py", "test_own_motions_chain.py")


def pytest_collection_modifyitems(items):
  rank = {name: i for i, name in enumerate(HEAVY_FILES)}
  items.sort(key=lambda item: rank.get(item.path.name, len(HEAVY_FILES)))  # stable: a file keeps its tests' order


@pytest.fixture(scope="session")
def tiny_dfm_env():
  """The tiny DFM env (`tiny.tiny_env("dfm")`)."""
  from dfm_jax.learning import tiny  # pylint: disable=import-outside-toplevel
  return tiny.tiny_env("dfm")


def _run_in_fresh_process(args: list[str], cwd, env: dict[str, str] | None = None,
                          timeout_s: float = 900) -> subprocess.CompletedProcess:
  """`python *args` in a fresh process with this environment (the suite's JAX settings and cache), updated by
  `env`; its output's tails go into the failure message."""
  result = subprocess.run([sys.executable] + args, cwd=cwd, env=dict(os.environ, **(env or {})), capture_output=True,
                          text=True, timeout=timeout_s, check=False)
  assert result.returncode == 0, f"{' '.join(args)}:\n{result.stdout[-2000:]}\n{result.stderr[-4000:]}"
  return result


@pytest.fixture(scope="session")
def run_in_fresh_process():
  """`run_in_fresh_process(args, cwd, env=None)`: `python *args` in a fresh process, asserting that it succeeds."""
  return _run_in_fresh_process
