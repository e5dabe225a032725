"""Shared test setup: JAX on CPU with a persistent compilation cache, so repeated runs compile once; and the tiny
dance envs and training run that several test files share (each compiled env program costs ~15 s cold on 2 cores,
so every file uses these and `dfm_jax.learning.testing`'s sizes rather than building its own)."""

import os
import pathlib

os.environ.setdefault("JAX_PLATFORMS", "cpu")
os.environ.setdefault("MPLBACKEND", "Agg")
# As `dfm_jax.experiments.train_dance` sets it for its own process (and so for the notebook kernels that the tests
# start, which inherit this environment): one precision everywhere, so identical programs share the compilation cache.
os.environ.setdefault("JAX_DEFAULT_MATMUL_PRECISION", "highest")

import jax  # noqa: E402
import pytest  # noqa: E402

_CACHE = pathlib.Path(os.environ.get("DFM_JAX_CACHE", pathlib.Path(__file__).resolve().parents[1] / ".cache" / "jax"))
jax.config.update("jax_compilation_cache_dir", str(_CACHE))
os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", str(_CACHE))  # entry points that tests start as subprocesses
jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)


@pytest.fixture(scope="session")
def tiny_dfm_env():
  """The tiny DFM env (`testing.tiny_env("dfm")`)."""
  from dfm_jax.learning import testing  # pylint: disable=import-outside-toplevel
  return testing.tiny_env("dfm")


@pytest.fixture(scope="session")
def tiny_train_run(tmp_path_factory):
  """`train_dance --tiny --conditioning deepmimic` killed after one epoch, then resumed to the planned total.

  Returns (run folder, summary.json of the first session, summary.json of the resumed one). The tiny task is
  learnable (see `train_dance.configs`), so tests of learning and of resume share one compiled training program."""
  import json  # pylint: disable=import-outside-toplevel
  from dfm_jax.experiments import train_dance  # pylint: disable=import-outside-toplevel
  out = tmp_path_factory.mktemp("tiny_run")
  args = ["--out", str(out), "--tiny", "--conditioning", "deepmimic"]
  assert train_dance.main(args + ["--max-epochs", "1"]) == 0
  first = json.loads((out / "summary.json").read_text())
  assert train_dance.main(args) == 0
  return out, first, json.loads((out / "summary.json").read_text())
