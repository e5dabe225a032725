"""Latency of one controller step on one CPU core, encoder and decoder included.

    python -m dfm_jax.experiments.latency --out runs/latency   # the committed bundle; writes DIR/summary.json
    python -m dfm_jax.experiments.latency --full-size-random  # paper-size PAE (Table I) + 3 x 256 MLP, untrained
    python -m dfm_jax.experiments.latency --robot mit_humanoid --bundle runs/h.npz --out runs/latency-h

Reports median and p99 in ms for plain dancing steps (one encode) and transition steps (two encodes + blend).
`--robot` (default aibo) picks the robot: its committed bundle by default, and a --bundle of another robot is refused.
"""

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
  os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import pathlib  # noqa: E402
import sys  # noqa: E402

import numpy as np  # noqa: E402

from dfm_jax import atomic, motion, policy_io, readers, robots  # noqa: E402
from dfm_jax.experiments import cli  # noqa: E402
from dfm_jax.inference import bundle as bundle_lib  # noqa: E402
from dfm_jax.inference import runtime  # noqa: E402



def measure(b: bundle_lib.ControllerBundle, steps: int = 2000) -> dict:
  """Times `steps` controller steps, switching dance every 100 steps. The joint positions read follow the controller's
  own targets (joint velocities read as 0: the step's cost does not depend on them), so every step runs the whole
  pipeline: a constant reading would be taken for a dead sensor after a second and the controller would hold
  (runtime's `frozen_steps`)."""
  c = runtime.DanceController(b)
  names, spec = b.dance_names, b.spec
  read = lambda q: runtime.SensorReading(q, np.zeros(spec.num_joints), np.ones(len(spec.feet)),
                                         np.array([0, 0, 9.81]), np.zeros(3))
  reading = read(spec.home_qpos.copy())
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


def full_size_random_bundle(robot: str = robots.DEFAULT_ROBOT) -> bundle_lib.ControllerBundle:
  import jax  # pylint: disable=import-outside-toplevel
  from dfm_jax import representation as rep  # pylint: disable=import-outside-toplevel
  from dfm_jax.experiments import untrained  # pylint: disable=import-outside-toplevel
  from dfm_jax.inference.numpy_pae import NumpyPAE  # pylint: disable=import-outside-toplevel
  from dfm_jax.learning.config import DanceEnvConfig  # pylint: disable=import-outside-toplevel
  spec = robots.load_robot(robot)
  model = rep.init_model(rep.PAEConfig(state_dim=spec.num_joints), jax.random.PRNGKey(0))
  params, _ = untrained.random_policy(policy_io.observation_size("dfm", spec=spec), hidden=(256, 256, 256),
                                      action_size=spec.num_joints)
  tracks = bundle_lib.dance_tracks(motion.figure_dances(robot, "few_dances"), robot)
  return bundle_lib.make_bundle(NumpyPAE.from_model(model), bundle_lib.NumpyPolicy.from_brax_params(params),
                                DanceEnvConfig(robot=robot), tracks)


def main(argv=None) -> int:
  p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
  cli.add_out(p, "latency")
  p.add_argument("--robot", default=robots.DEFAULT_ROBOT, choices=sorted(motion.LIBRARIES),
                 help="robots/<name>/: the robot whose controller is timed")
  p.add_argument("--bundle", type=pathlib.Path, default=None,
                 help="controller bundle of --robot (default: its committed one under dfm_jax/inference/controllers/)")
  p.add_argument("--full-size-random", action="store_true")
  p.add_argument("--steps", type=int, default=2000)
  p.add_argument("--cpu", type=int, default=None)
  args = p.parse_args(argv)
  if args.steps < 1:
    p.error(f"--steps {args.steps}: expected at least 1 control step")
  args.bundle = args.bundle or bundle_lib.committed_bundle(args.robot)
  try:
    if args.full_size_random:
      b = full_size_random_bundle(args.robot)
    else:
      b = bundle_lib.load_bundle(args.bundle, args.robot)
  except FileNotFoundError as e:
    cli.fail(str(e))
  except readers.FileFormatError as e:
    cli.fail(f"--bundle: {e}")
  allowed = os.sched_getaffinity(0)
  core = min(allowed) if args.cpu is None else args.cpu
  os.sched_setaffinity(0, {core})
  try:
    result = measure(b, args.steps)
  finally:  # A caller in the same process (the tests) gets its cores back.
    os.sched_setaffinity(0, allowed)
  result.update(cpu_core=core, bundle="full-size random" if args.full_size_random else str(args.bundle),
                steps=args.steps, robot=b.robot, joints=b.spec.num_joints)
  atomic.write_json(args.out / "summary.json", result)
  print(json.dumps(result, indent=1))
  print(f"results: {args.out / 'summary.json'}")
  return 0


if __name__ == "__main__":
  sys.exit(main())
