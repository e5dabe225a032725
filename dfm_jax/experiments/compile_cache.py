"""JAX's persistent compilation cache for the entry points that train and evaluate: a resumed or repeated run loads
the programs that the last one compiled instead of compiling them again.

On the 2-core CPU, `train_dance --cpu --max-epochs 1` run twice compiled in 61 s, then 21 s, with the lean trainer,
and in 74 s, then 57 s, with brax's, whose host-callback programs JAX does not cache (experiments/RESULTS.md,
"Compilation and JAX's persistent cache"). The benchmarks do not use it, so their first-call figures stay cold.
"""

import os
import pathlib

import jax


def default_dir() -> pathlib.Path:
  """$XDG_CACHE_HOME/dfm_jax/jax, or ~/.cache/dfm_jax/jax."""
  return pathlib.Path(os.environ.get("XDG_CACHE_HOME") or pathlib.Path.home() / ".cache") / "dfm_jax" / "jax"


def enable() -> None:
  """Caches in default_dir() unless a cache folder is already chosen: JAX_COMPILATION_CACHE_DIR (empty turns the
  cache off) or jax.config's jax_compilation_cache_dir (as the tests set it). Call before the first compilation."""
  if "JAX_COMPILATION_CACHE_DIR" in os.environ or jax.config.jax_compilation_cache_dir is not None:
    return
  jax.config.update("jax_compilation_cache_dir", str(default_dir()))
