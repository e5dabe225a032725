"""Wall-clock timing of jitted calls for the benchmarks, shared so that every figure is measured the same way."""

import statistics
import time

import jax


def time_calls(fn, *args, repeats: int = 1) -> tuple[float, float]:
  """(first call s, compilation included; median of `repeats` further calls s), each waited on to the device's end."""
  start = time.perf_counter()
  jax.block_until_ready(fn(*args))
  first = time.perf_counter() - start
  times = []
  for _ in range(repeats):
    start = time.perf_counter()
    jax.block_until_ready(fn(*args))
    times.append(time.perf_counter() - start)
  return first, statistics.median(times)
