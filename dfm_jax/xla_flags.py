"""The XLA flags that dfm_jax's entry points set before JAX starts (XLA reads XLA_FLAGS once, when its backend
starts, so `set_defaults()` must run before the first `import jax` of the process).

- GPU: `--xla_gpu_triton_gemm_any=true`, the policy MLPs' matmuls through Triton
  (MJX's performance-tuning docs: it "can yield a 30% speedup on NVIDIA GPUs"). Added only where no XLA_FLAGS are set.
- CPU: `--xla_cpu_enable_concurrency_optimized_scheduler=false`, added unless the user's flags name that option.
  With the scheduler on, jax 0.10.2 on a 2-core CPU never finishes the MJX rollout of `bench_env` at 128 envs: the
  program waits on itself, every thread idle, and 64 envs run. With it off, 128 envs run
  (experiments/RESULTS.md, "Test suite"). The flag exists in jaxlib 0.10.2 and 0.11.2 (the GPU image's); XLA
  refuses to start on a flag it does not know.
"""

import os
from collections.abc import MutableMapping

GPU_DEFAULT = "--xla_gpu_triton_gemm_any=true"
CPU_SCHEDULER_OPTION = "--xla_cpu_enable_concurrency_optimized_scheduler"
CPU_SCHEDULER_OFF = f"{CPU_SCHEDULER_OPTION}=false"


def set_defaults(environ: MutableMapping[str, str] = os.environ) -> str:
  """Sets environ["XLA_FLAGS"] as the module docstring says and returns it; the user's own flags stay."""
  flags = environ.get("XLA_FLAGS")
  if flags is None:
    flags = GPU_DEFAULT
  if CPU_SCHEDULER_OPTION not in flags:
    flags = f"{flags} {CPU_SCHEDULER_OFF}".strip()
  environ["XLA_FLAGS"] = flags
  return flags
