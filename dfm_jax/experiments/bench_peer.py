"""Speed against the peer on the same card, in one process: MuJoCo Playground's Go1 joystick (or its Berkeley Humanoid
joystick) with its own PPO config and our dance imitation, on each MJX backend.

    python -m dfm_jax.experiments.bench_peer --out runs/peer                       # GPU: 8192 envs, MJX-JAX and Warp
    python -m dfm_jax.experiments.bench_peer --out runs/peer --backends warp --dance-set env.reset_pool_size=2048
    python -m dfm_jax.experiments.bench_peer --out runs/peer_h --tasks berkeley dance --robot mit_humanoid
    python -m dfm_jax.experiments.bench_peer --out /tmp/p --tiny --backends jax    # tests: tiny sizes on CPU

For each backend (`jax`, and `warp` where warp imports) and each task (`go1`: Playground's `Go1JoystickFlatTerrain`,
`berkeley`: its `BerkeleyHumanoidJoystickFlatTerrain`, each with its `locomotion_params.brax_ppo_config` and brax's
`ppo.train` as Playground's `train_jax_ppo.py` calls it, without checkpoints; `dance`: `train_dance` with `--set` of
the env count, the backend and `ppo.run_evals=true`), all from wall-clock:
- physics-only env steps/s: n_substeps MJX steps per env step with random PD targets (a random walk of U(-0.3, 0.3)
  per step, as bench_env), over `--physics-steps` steps;
- PPO training env steps/s: the epochs after the first, less the time brax's evaluator spent in them;
- end to end: all env steps over the whole training call (compilation, evaluations, our checkpoints included), and
  over the epochs after the first with their evaluations (`steady_with_evals`);
- compile time: JAX's compile events during the training call; `startup_s` is the first epoch's wall-clock (the
  evaluation before training included) less a steady epoch's, so it also holds Warp's kernel builds.
Playground's Go1 and Berkeley Humanoid XMLs name menagerie meshes (cloned from GitHub on first use); where they are
missing, tiny boxes stand in for them. They are visual geoms only (contype 0, conaffinity 0; every body's inertia is
explicit), so the physics is Playground's. The summary says which were used. Writes DIR/summary.json; the dance runs'
folders go in DIR too.
"""

import argparse
import datetime
import functools
import importlib.util
import json
import os
import pathlib
import platform
import statistics
import struct
import sys
import time
import traceback
import xml.etree.ElementTree as ElementTree

from dfm_jax import xla_flags  # before jax: XLA reads XLA_FLAGS once
xla_flags.set_defaults()
os.environ.setdefault("JAX_DEFAULT_MATMUL_PRECISION", "highest")  # as train_dance; Playground's physics wants it too.

import jax  # noqa: E402
import jax.monitoring  # noqa: E402
import numpy as np  # noqa: E402
from mujoco import mjx  # noqa: E402

from dfm_jax import atomic, overrides, robots  # noqa: E402
from dfm_jax.experiments import timing, train_dance  # noqa: E402
from dfm_jax.experiments import brax_jax_compat  # noqa: E402,F401  (jax.device_put_replicated for brax's ppo.train)
from dfm_jax.learning import config as cfg_lib  # noqa: E402
from dfm_jax.learning import env as env_lib  # noqa: E402
from dfm_jax.learning import reference, tiny  # noqa: E402

BACKENDS = ("jax", "warp")

_COMPILE_EVENTS = ("/jax/core/compile/jaxpr_trace_duration", "/jax/core/compile/jaxpr_to_mlir_module_duration",
                   "/jax/core/compile/backend_compile_duration")
_compile_seconds = [0.0]


def _count_compile_time(event: str, duration_s: float, **_) -> None:
  if event in _COMPILE_EVENTS:
    _compile_seconds[0] += duration_s


jax.monitoring.register_event_duration_secs_listener(_count_compile_time)


def have(module: str) -> bool:
  return importlib.util.find_spec(module) is not None


def physics_rollout(mjx_model, n_substeps: int, steps: int):
  """jitted (batched mjx.Data, key) -> qpos after `steps` env steps of `n_substeps` MJX steps, the PD targets taking
  a random walk (U(-0.3, 0.3) per step; MuJoCo clamps them to the control range)."""
  @jax.jit
  def run(data, key):
    def body(d, k):
      d = d.replace(ctrl=d.ctrl + jax.random.uniform(k, d.ctrl.shape, minval=-0.3, maxval=0.3))
      d = jax.lax.fori_loop(0, n_substeps, lambda _, x: jax.vmap(mjx.step, (None, 0))(mjx_model, x), d)
      return d, ()
    return jax.lax.scan(body, data, jax.random.split(key, steps))[0].qpos
  return run


def physics_figures(mjx_model, n_substeps: int, data, num_envs: int, steps: int) -> dict:
  first, t = timing.time_calls(physics_rollout(mjx_model, n_substeps, steps), data, jax.random.PRNGKey(1))
  return {"physics_env_steps_per_s": num_envs * steps / t, "physics_compile_s": first - t, "physics_steps": steps,
          "n_substeps": n_substeps}


def epoch_figures(ends: list[float], steps: list[int], eval_s: list[float], start: float = 0.0) -> dict:
  """Figures from the wall-clock ends of the epochs (after each one's evaluation), their cumulative env steps and the
  evaluator's seconds in each; `start` is when the training call began."""
  out = {"epochs": len(ends), "env_steps": steps[-1] if steps else 0, "wall_s": ends[-1] - start if ends else None,
         "end_to_end_env_steps_per_s": steps[-1] / (ends[-1] - start) if ends else None}
  if len(ends) > 1:
    walls = np.diff(ends)
    span = ends[-1] - ends[0]
    out["steady_with_evals_env_steps_per_s"] = (steps[-1] - steps[0]) / span
    out["training_env_steps_per_s"] = (steps[-1] - steps[0]) / (span - sum(eval_s[1:]))
    out["eval_s_per_epoch"] = statistics.median(eval_s[1:])
    out["startup_s"] = (ends[0] - start) - statistics.median(walls)
  return out


# --- MuJoCo Playground's envs ----------------------------------------------------------------------------------------

def _box_stl(half: float = 0.02) -> bytes:
  """A binary STL of a cube (12 triangles), the stand-in for a missing visual mesh."""
  corners = np.array([[x, y, z] for x in (-half, half) for y in (-half, half) for z in (-half, half)], np.float32)
  faces = [(0, 1, 3), (0, 3, 2), (4, 6, 7), (4, 7, 5), (0, 4, 5), (0, 5, 1),
           (2, 3, 7), (2, 7, 6), (0, 2, 6), (0, 6, 4), (1, 5, 7), (1, 7, 3)]
  body = b"".join(struct.pack("<3f", 0, 0, 0) + corners[list(f)].tobytes() + b"\0\0" for f in faces)
  return b"\0" * 80 + struct.pack("<I", len(faces)) + body


# Playground's envs that the benchmark runs: task name -> (registry name, menagerie folder, constants module). The
# Berkeley Humanoid joystick is Playground's humanoid closest to the MIT Humanoid (12 leg joints, feet-only contacts).
PEERS = {
    "go1": ("Go1JoystickFlatTerrain", "unitree_go1", "mujoco_playground._src.locomotion.go1.go1_constants"),
    "berkeley": ("BerkeleyHumanoidJoystickFlatTerrain", "berkeley_humanoid",
                 "mujoco_playground._src.locomotion.berkeley_humanoid.berkeley_humanoid_constants"),
}
TASKS = (*PEERS, "dance")


def ensure_meshes(task: str) -> dict:
  """Writes box stand-ins for the menagerie meshes that the peer's XMLs name and that are missing (a machine without
  network cannot clone the menagerie); returns what was used."""
  import importlib  # pylint: disable=import-outside-toplevel
  from mujoco_playground._src import mjx_env  # pylint: disable=import-outside-toplevel
  _, folder, constants = PEERS[task]
  names = set()
  for path in (importlib.import_module(constants).ROOT_PATH / "xmls").glob("*.xml"):
    names |= {pathlib.PurePosixPath(m.get("file")).name for m in ElementTree.parse(str(path)).iter("mesh")
              if m.get("file")}
  assets = pathlib.Path(str(mjx_env.MENAGERIE_PATH)) / folder / "assets"
  missing = sorted(n for n in names if not (assets / n).exists())
  assets.mkdir(parents=True, exist_ok=True)
  for name in missing:
    atomic.write(assets / name, _box_stl())
  return {"menagerie": str(mjx_env.MENAGERIE_PATH), "stand_in_box_meshes": missing,
          "menagerie_meshes": sorted(names - set(missing))}


def peer_ppo_config(env_name: str, impl: str, num_envs: int, num_timesteps: int, num_evals: int, tiny_sizes: bool):
  """Playground's own PPO config for the peer env, with the env count and a shorter run; --tiny shrinks the batch so
  that a CPU test runs in minutes."""
  from mujoco_playground.config import locomotion_params  # pylint: disable=import-outside-toplevel
  rl = locomotion_params.brax_ppo_config(env_name, impl)
  rl.num_envs, rl.num_timesteps, rl.num_evals = num_envs, num_timesteps, num_evals
  if tiny_sizes:
    rl.batch_size, rl.num_minibatches, rl.unroll_length, rl.num_updates_per_batch = num_envs, 2, 4, 1
    rl.episode_length, rl.num_eval_envs = 20, 4
  return rl


def bench_peer(task: str, impl: str, num_envs: int, physics_steps: int, num_timesteps: int, num_evals: int,
               tiny_sizes: bool) -> dict:
  from brax.training.agents.ppo import networks as ppo_networks  # pylint: disable=import-outside-toplevel
  from brax.training.agents.ppo import train as ppo  # pylint: disable=import-outside-toplevel
  from mujoco_playground import registry, wrapper  # pylint: disable=import-outside-toplevel
  env_name = PEERS[task][0]
  meshes = ensure_meshes(task)
  rl = peer_ppo_config(env_name, impl, num_envs, num_timesteps, num_evals, tiny_sizes)
  num_eval_envs = rl.get("num_eval_envs", 128)  # train_jax_ppo.py's default.
  env_overrides = {"impl": impl}
  default_naconmax = registry.get_default_config(env_name).get("naconmax")
  if impl == "warp" and default_naconmax is not None:  # Playground sizes Warp's contact buffer for 8192 envs.
    env_overrides["naconmax"] = max(default_naconmax, default_naconmax * num_envs // 8192)
  env = registry.load(env_name, config_overrides=env_overrides)
  eval_env = registry.load(env_name, config_overrides=env_overrides)

  data = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(0), num_envs)).data
  result = {"env": env_name, "impl": impl, "num_envs": num_envs, "meshes": meshes, "env_overrides": env_overrides,
            **physics_figures(env.mjx_model, env.n_substeps, data, num_envs, physics_steps)}
  del data

  params = {k: v for k, v in rl.to_dict().items() if k not in ("network_factory", "num_eval_envs")}
  factory = functools.partial(ppo_networks.make_ppo_networks, **rl.network_factory)
  ends, steps, eval_s = [], [], []

  def progress(step, metrics):
    if step > 0:
      ends.append(time.time())
      steps.append(int(step))
      eval_s.append(float(metrics.get("eval/epoch_eval_time", 0.0)))

  compile_before = _compile_seconds[0]
  start = time.time()
  ppo.train(environment=env, eval_env=eval_env, wrap_env_fn=wrapper.wrap_for_brax_training, network_factory=factory,
            progress_fn=progress, num_eval_envs=num_eval_envs, seed=0, **params)
  result["train"] = {**epoch_figures(ends, steps, eval_s, start), "compile_s": _compile_seconds[0] - compile_before,
                     "ppo_config": {k: v for k, v in params.items() if np.isscalar(v) or v is None},
                     "num_eval_envs": num_eval_envs}
  return result


# --- our dance imitation ----------------------------------------------------------------------------------------------

def dance_sets(impl: str, num_envs: int, num_evals: int, extra: list[str]) -> list[str]:
  """train_dance `--set` list: the env count (a quarter per minibatch, as the defaults), the backend, evaluations."""
  sets = [f"ppo.num_envs={num_envs}", f"ppo.batch_size={max(num_envs // 4, 1)}", f"ppo.num_evals={num_evals}",
          "ppo.run_evals=true", f"env.physics_impl={impl}"]
  if impl == "warp":
    sets.append(f"env.warp_max_envs={num_envs}")
  return sets + extra


def bench_dance(impl: str, num_envs: int, physics_steps: int, num_timesteps: int, num_evals: int, tiny_sizes: bool,
                extra: list[str], run_dir: pathlib.Path, robot: str = robots.DEFAULT_ROBOT) -> dict:
  sets = dance_sets(impl, num_envs, num_evals, extra)
  env_sets = [s for s in sets if s.startswith("env.")]
  config = overrides.apply_all({"env": cfg_lib.DanceEnvConfig(robot=robot)}, env_sets)["env"]
  # Physics does not depend on the table's contents: synthetic clips, stand-in latents (as bench_env).
  table = reference.build_reference_table(tiny.synthetic_clips(4, 600, spec=config.spec), config, model="standin",
                                          rep=tiny.standin_representation(spec=config.spec))
  env = env_lib.DanceEnv(config, table)
  data = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(0), num_envs)).pipeline_state
  result = {"impl": impl, "num_envs": num_envs, "train_dance_set": sets,
            **physics_figures(env.mjx_model, config.n_substeps, data, num_envs, physics_steps)}
  del data, env, table

  # No end-of-run evaluation of the 170 clips: Playground's run has none, and it is outside every figure here.
  argv = ["--out", str(run_dir), "--robot", robot, "--num-timesteps", str(num_timesteps), "--no-eval", "--set", *sets]
  argv += ["--tiny"] if tiny_sizes else []
  if train_dance.main(argv) != 0:
    raise RuntimeError(f"train_dance {' '.join(argv)} failed")
  summary = json.loads((run_dir / "summary.json").read_text())
  rows = _read_rows(run_dir / "metrics.csv")
  ends = [float(r["wall_s"]) for r in rows]
  steps = [int(float(r["step"])) - summary.get("resumed_from_step", 0) for r in rows]
  eval_s = [float(r.get("eval/epoch_eval_time") or 0.0) for r in rows]
  result["train"] = {**epoch_figures(ends, steps, eval_s), "compile_s": summary.get("compile_s"),
                     "summary": {k: summary.get(k) for k in ("env_steps_per_s", "steady_env_steps_per_s", "wall_time_s",
                                                             "imitation_reward", "env_steps_this_session")}}
  return result


def _read_rows(path: pathlib.Path) -> list[dict]:
  import csv  # pylint: disable=import-outside-toplevel
  with path.open() as f:
    return list(csv.DictReader(f))


# --- main -------------------------------------------------------------------------------------------------------------

def versions() -> dict:
  out = {"python": platform.python_version()}
  for name in ("jax", "jaxlib", "mujoco", "mujoco_mjx", "brax", "flax", "optax", "warp_lang", "playground"):
    try:
      from importlib import metadata  # pylint: disable=import-outside-toplevel
      out[name] = metadata.version(name.replace("_", "-"))
    except Exception:  # pylint: disable=broad-except  (not installed)
      out[name] = None
  return out


def main(argv=None) -> int:
  parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
  parser.add_argument("--out", type=atomic.output_folder, required=True,
                      help="folder for summary.json and the dance runs")
  parser.add_argument("--envs", type=int, default=8192)
  parser.add_argument("--backends", nargs="+", default=list(BACKENDS), choices=BACKENDS,
                      help="MJX backends (warp is left out where it does not import)")
  parser.add_argument("--tasks", nargs="+", default=["go1", "dance"], choices=TASKS,
                      help="go1: Playground's Go1 joystick; berkeley: its Berkeley Humanoid joystick (against "
                           "--robot mit_humanoid); dance: our imitation of --robot")
  parser.add_argument("--physics-steps", type=int, default=100)
  parser.add_argument("--peer-timesteps", type=int, default=9_830_400,
                      help="the peer's training env steps: 3 epochs of 20 PPO steps of Playground's 163,840 (Go1's and "
                           "the Berkeley Humanoid's configs) at --peer-evals 4")
  parser.add_argument("--peer-evals", type=int, default=4)
  parser.add_argument("--dance-timesteps", type=int, default=11_796_480,
                      help="dance training env steps: 3 epochs of 20 iterations of 196,608 at 8192 envs")
  parser.add_argument("--dance-evals", type=int, default=4)
  parser.add_argument("--dance-set", nargs="+", default=[], metavar="SECTION.FIELD=VALUE",
                      help="more train_dance --set assignments, e.g. env.reset_pool_size=2048")
  parser.add_argument("--tiny", action="store_true",
                      help="tiny sizes on CPU (tests): train_dance --tiny, a small PPO batch for the peer")
  parser.add_argument("--robot", default=robots.DEFAULT_ROBOT, choices=robots.known_robots(),
                      help="our side's robot (train_dance --robot)")
  args = parser.parse_args(argv)
  if args.tiny and args.robot != robots.DEFAULT_ROBOT:
    parser.error(f"--robot {args.robot}: --tiny's synthetic clips are aibo's; drop --tiny")
  backends = [b for b in args.backends if b != "warp" or have("warp")]
  command = ["python -m dfm_jax.experiments.bench_peer"] + (argv if argv is not None else sys.argv[1:])
  results = {"device": str(jax.devices()[0]), "date_utc": datetime.datetime.now(datetime.timezone.utc).isoformat(),
             "command": " ".join(command), "versions": versions(), "robot": args.robot, "num_envs": args.envs,
             "skipped": [], "runs": []}
  if set(args.backends) - set(backends):
    results["skipped"].append("warp: the warp module does not import")
  tasks = list(args.tasks)
  if not have("mujoco_playground"):
    for task in [t for t in tasks if t in PEERS]:
      tasks.remove(task)
      results["skipped"].append(f"{task}: mujoco_playground is not installed (pip install playground==0.2.0)")
  for impl in backends:
    for task in tasks:
      t0 = time.time()
      try:
        if task in PEERS:
          run = bench_peer(task, impl, args.envs, args.physics_steps, args.peer_timesteps, args.peer_evals, args.tiny)
        else:
          run = bench_dance(impl, args.envs, args.physics_steps, args.dance_timesteps, args.dance_evals, args.tiny,
                            args.dance_set, args.out / f"dance_{impl}", args.robot)
      except Exception as e:  # pylint: disable=broad-except  (one failing run must not lose the others' figures)
        traceback.print_exc()
        run = {"impl": impl, "error": f"{type(e).__name__}: {e}"}
        print(f"error: {task} on {impl}: {e}", file=sys.stderr)
      run.update(task=task, call_s=time.time() - t0)
      results["runs"].append(run)
      atomic.write_json(args.out / "summary.json", results)  # after each run: a killed call keeps what finished
      print(json.dumps({k: v for k, v in run.items() if k not in ("meshes", "train_dance_set")}, default=float))
  atomic.write_json(args.out / "summary.json", results)
  return 0 if all("error" not in r for r in results["runs"]) else 1


if __name__ == "__main__":
  sys.exit(main())
