"""Latency of one controller step on one CPU core, encoder and decoder included.

    python -m dfm_jax.experiments.latency --out runs/latency   # the committed bundle; writes DIR/summary.json
    python -m dfm_jax.experiments.latency --full-size-random  # paper-size PAE (Table I) + 3 x 256 MLP, untrained

Reports median and p99 in ms for plain dancing steps (one encode) and transition steps (two encodes + blend).
"""

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
  os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import pathlib  # noqa: E402
import sys  # noqa: E402

import numpy as np  # noqa: E402

from dfm_jax import atomic, policy_io, robot  # noqa: E402
from dfm_jax.experiments import cli  # noqa: E402
from dfm_jax.inference import bundle as bundle_lib  # noqa: E402
from dfm_jax.inference import runtime  # noqa: E402


def measure(b: bundle_lib.ControllerBundle, steps: int = 2000) -> dict:
  """Times `steps` controller steps, switching dance every 100 steps. The joint positions read follow the controller's
  own targets (joint velocities read as 0: the step's cost does not depend on them), so every step runs the whole
  pipeline: a constant reading would be taken for a dead sensor after a second and the controller would hold
  (runtime's `frozen_steps`)."""
  c = runtime.DanceController(b)
  names = b.dance_names
  read = lambda q: runtime.SensorReading(q, np.zeros(14), np.ones(4), np.array([0, 0, 9.81]), np.zeros(3))
  reading = read(robot.HOME_QPOS.copy())
  c.play(names[0])
  for _ in range(20):
    reading = read(c.step(reading))
  times = {"dancing": [], "transition": []}
  for k in range(steps):
    if k % 100 == 0:
      c.play(names[(k // 100) % len(names)])
    reading = read(c.step(reading))
    if c.status.mode not in times:
      raise RuntimeError(f"latency: step {k} ran in mode {c.status.mode!r} (faults {c.status.faults}), not the whole "
                         "pipeline; its time would not be a control step's")
    times[c.status.mode].append(c.status.step_ms)
  stat = lambda x: ({"median_ms": float(np.median(x)), "p99_ms": float(np.percentile(x, 99)),
                     "max_ms": float(np.max(x)), "samples": len(x)} if x else None)  # A short run may lack a kind.
  return {"dancing": stat(times["dancing"]), "transition": stat(times["transition"]),
          "all": stat(times["dancing"] + times["transition"])}


def full_size_random_bundle() -> bundle_lib.ControllerBundle:
  import jax  # pylint: disable=import-outside-toplevel
  from dfm_jax import representation as rep  # pylint: disable=import-outside-toplevel
  from dfm_jax.experiments import untrained  # pylint: disable=import-outside-toplevel
  from dfm_jax.inference.numpy_pae import NumpyPAE  # pylint: disable=import-outside-toplevel
  from dfm_jax.learning.config import DanceEnvConfig  # pylint: disable=import-outside-toplevel
  model = rep.init_model(rep.PAEConfig(), jax.random.PRNGKey(0))
  params, _ = untrained.random_policy(policy_io.observation_size("dfm"), hidden=(256, 256, 256))
  return bundle_lib.make_bundle(NumpyPAE.from_model(model), bundle_lib.NumpyPolicy.from_brax_params(params),
                                DanceEnvConfig(), bundle_lib.dance_tracks(("head_bob", "side_sway", "bounce")))


def main(argv=None) -> int:
  p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
  cli.add_out(p, "latency")
  p.add_argument("--bundle", type=pathlib.Path, default=bundle_lib.COMMITTED_BUNDLE)
  p.add_argument("--full-size-random", action="store_true")
  p.add_argument("--steps", type=int, default=2000)
  p.add_argument("--cpu", type=int, default=None)
  args = p.parse_args(argv)
  if args.steps < 1:
    p.error(f"--steps {args.steps}: expected at least 1 control step")
  try:
    b = full_size_random_bundle() if args.full_size_random else bundle_lib.load_bundle(args.bundle)
  except FileNotFoundError as e:
    cli.fail(str(e))
  core = min(os.sched_getaffinity(0)) if args.cpu is None else args.cpu
  os.sched_setaffinity(0, {core})
  result = measure(b, args.steps)
  result.update(cpu_core=core, bundle="full-size random" if args.full_size_random else str(args.bundle),
                steps=args.steps)
  atomic.write_json(args.out / "summary.json", result)
  print(json.dumps(result, indent=1))
  print(f"results: {args.out / 'summary.json'}")
  return 0


if __name__ == "__main__":
  sys.exit(main())
