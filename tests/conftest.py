"""Shared test setup: JAX on CPU with a persistent compilation cache, so repeated runs compile once."""

import os
import pathlib

os.environ.setdefault("JAX_PLATFORMS", "cpu")
os.environ.setdefault("MPLBACKEND", "Agg")

import jax  # noqa: E402

_CACHE = pathlib.Path(os.environ.get("DFM_JAX_CACHE", pathlib.Path(__file__).resolve().parents[1] / ".cache" / "jax"))
jax.config.update("jax_compilation_cache_dir", str(_CACHE))
jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)
