"""The benchmarks' shared timer: one compiling call kept apart, then the median of `repeats` synchronised calls."""

import time

import jax.numpy as jnp

from dfm_jax.experiments import timing


def test_time_calls_runs_once_plus_repeats_and_returns_the_median():
  calls, sleeps = [], iter([0.0, 0.03, 0.0, 0.01])  # Wait in the 2nd and 4th calls only: timed runs 0.03, 0.0, 0.01.

  def fn(x):
    calls.append(x)
    time.sleep(next(sleeps))
    return jnp.asarray(x) + 1

  first, median = timing.time_calls(fn, 2.0, repeats=3)
  assert calls == [2.0] * 4
  assert first >= 0.0
  assert 0.01 <= median < 0.03  # The middle of (0.03, ~0, 0.01).
