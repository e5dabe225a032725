"""How the cost of training grows with the work: PPO training env steps/s and memory against the number of envs,
the number of clips in the reference table and the clip length, and the PAE's training step against its dataset.

    python -m dfm_jax.experiments.bench_scaling --out runs/scaling            # GPU: the issue's sweep
    python -m dfm_jax.experiments.bench_scaling --out /tmp/s --envs 4 --clips 2 --clip-seconds 2 --pae-clips 2

Each point is one PPO iteration as the trainer runs it (lean_ppo's epoch program, one iteration: the unroll with the
policy and the gradient steps), compiled once and timed as the median of `--repeats` further runs; env steps/s =
the iteration's env steps / its wall-clock. batch_size = num_envs / num_minibatches, so every point does one unroll
per iteration, as the default GPU run. Memory is XLA's own account of the compiled program (arguments, outputs and
temporaries: `Compiled.memory_analysis()`), and the reference table's bytes.

The table's clips are synthetic (sines about the home pose): the lookup's cost does not depend on what the clips
hold. Beyond the first `SYNTHETIC_DISTINCT` clips the table repeats them, as augmentation by copies would, so that
17,000 clips cost no 17,000 encodings to build. Curves: envs at `--clips[0]` clips of `--clip-seconds[0]` s; clips
and clip lengths at `--base-envs` envs. The PAE rows time one optimiser step (batch 50 windows, Table I) on window
banks of `--pae-clips` clips. Writes DIR/summary.json after every point (the same --out again resumes: measured
points are kept) and DIR/scaling.png at the end.
"""

import argparse
import functools
import os
import pathlib
import statistics
import sys
import time

from dfm_jax import xla_flags  # before jax: XLA reads XLA_FLAGS once
xla_flags.set_defaults()
os.environ.setdefault("JAX_DEFAULT_MATMUL_PRECISION", "highest")

import jax  # noqa: E402
import numpy as np  # noqa: E402

from dfm_jax import atomic, overrides, readers, robots  # noqa: E402
from dfm_jax.experiments import cli  # noqa: E402
from dfm_jax.learning import config as cfg_lib  # noqa: E402
from dfm_jax.learning import env as env_lib  # noqa: E402
from dfm_jax.learning import lean_ppo, reference, tiny, train  # noqa: E402
from dfm_jax.learning import policy as policy_lib  # noqa: E402

SYNTHETIC_DISTINCT = 170  # clips built (and encoded) once; larger tables repeat them.


def _memory(compiled) -> dict:
  """Bytes of a compiled program by XLA's account (None where the backend gives none)."""
  stats = compiled.memory_analysis()
  if stats is None:
    return {"program_bytes": None}
  parts = {k: int(getattr(stats, f"{k}_size_in_bytes", 0)) for k in ("argument", "output", "temp", "alias")}
  # The state is donated, as the trainer donates it: its output reuses the argument's buffers (the aliased bytes).
  total = parts["argument"] + parts["output"] + parts["temp"] - parts["alias"]
  return {"program_bytes": total, **{f"{k}_bytes": v for k, v in parts.items()}}


@functools.lru_cache(maxsize=1)  # The envs curve's consecutive points share one table; 17,000 clips hold GBs.
def table_for(num_clips: int, seconds: float, env_cfg: cfg_lib.DanceEnvConfig) -> reference.ReferenceTable:
  """A reference table of `num_clips` synthetic clips of `seconds` s (see the module docstring)."""
  frames = max(int(round(seconds * env_cfg.spec.motion_fps)), 2)
  distinct = min(num_clips, SYNTHETIC_DISTINCT)
  table = reference.build_reference_table(tiny.synthetic_clips(distinct, frames, spec=env_cfg.spec), env_cfg,
                                          model="standin", rep=tiny.standin_representation(spec=env_cfg.spec))
  return table if num_clips == distinct else reference.select_clips(table, np.arange(num_clips) % distinct)


def table_bytes(table: reference.ReferenceTable) -> int:
  return int(sum(x.size * x.dtype.itemsize for x in jax.tree.leaves(table)))


def sized(ppo: cfg_lib.PPOConfig, num_envs: int) -> cfg_lib.PPOConfig:
  """`ppo` at `num_envs` with one unroll per iteration (batch_size * num_minibatches = num_envs)."""
  return ppo.replace(num_envs=num_envs, batch_size=max(num_envs // ppo.num_minibatches, 1))


def ppo_point(env_cfg: cfg_lib.DanceEnvConfig, ppo: cfg_lib.PPOConfig, network: cfg_lib.NetworkConfig,
              num_envs: int, num_clips: int, seconds: float, repeats: int) -> dict:
  """One PPO iteration's env steps/s and memory at this size."""
  ppo = sized(ppo, num_envs)
  t0 = time.perf_counter()
  table = table_for(num_clips, seconds, env_cfg)
  build_s = time.perf_counter() - t0
  env_cfg, _ = train.check_config(env_cfg, ppo)  # The reset pool sized for these envs, as training sizes it.
  env = env_lib.DanceEnv(env_cfg, table)
  nets = lean_ppo.make_networks(env.observation_size, env.action_size, ppo,
                                policy_lib.network_factory(network.hidden, network.init_noise_std))
  optimizer = lean_ppo.make_optimizer(ppo)
  # As the trainer builds them (lean_ppo.train): the table an argument of the programs, not a constant.
  reset, epoch, arrays = lean_ppo.make_training_fns(env, env_lib.wrap_for_training, nets, optimizer, ppo, 1)
  state = lean_ppo.init_state(lambda keys: reset(keys, arrays), nets, optimizer, ppo, jax.random.PRNGKey(0))
  t0 = time.perf_counter()
  compiled = jax.jit(epoch, donate_argnums=0).lower(state, arrays).compile()
  compile_s = time.perf_counter() - t0
  times = []
  for _ in range(repeats + 1):  # The first run warms up; each run trains on from the one before, as training does.
    t0 = time.perf_counter()
    state = jax.block_until_ready(compiled(state, arrays)[0])
    times.append(time.perf_counter() - t0)
  median = statistics.median(times[1:])
  steps = ppo.batch_size * ppo.num_minibatches // num_envs * ppo.unroll_length * num_envs
  return {"num_envs": num_envs, "num_clips": num_clips, "clip_seconds": seconds, "env_steps_per_iteration": steps,
          "iteration_s": median, "env_steps_per_s": steps / median, "compile_s": compile_s,
          "table_build_s": build_s, "table_bytes": table_bytes(table), **_memory(compiled)}


def pae_point(num_clips: int, seconds: float, steps: int, spec: robots.RobotSpec | None = None) -> dict:
  """The PAE's optimiser step (Table I's config) on a window bank of `num_clips` synthetic clips of robot `spec`."""
  from dfm_jax.representation import data, training  # pylint: disable=import-outside-toplevel
  from dfm_jax.representation.types import PAEConfig  # pylint: disable=import-outside-toplevel
  spec = spec or robots.load_robot()
  config = PAEConfig(state_dim=spec.num_joints)
  frames = max(int(round(seconds * spec.motion_fps)), config.window + 1)
  clips = tiny.synthetic_clips(min(num_clips, SYNTHETIC_DISTINCT), frames, spec=spec)
  clips = [clips[i % len(clips)] for i in range(num_clips)]
  mean, std = data.state_statistics(clips, config)
  bank = data.build_bank(clips, config, mean, std)
  state = training.init_train_state(config)
  step = lambda s: training.train_step(s, bank, std, config)[0]
  t0 = time.perf_counter()
  state = jax.block_until_ready(step(state))
  first_s = time.perf_counter() - t0
  t0 = time.perf_counter()
  for _ in range(steps):
    state = step(state)
  jax.block_until_ready(state)
  per_step = (time.perf_counter() - t0) / steps
  return {"num_clips": num_clips, "clip_seconds": seconds, "step_s": per_step, "first_step_s": first_s,
          "bank_bytes": table_bytes(bank), "iterations": config.iterations,
          "training_s_at_config_iterations": per_step * config.iterations}


def plot(out: pathlib.Path, rows: dict) -> pathlib.Path:
  import matplotlib  # pylint: disable=import-outside-toplevel
  matplotlib.use("Agg")
  import matplotlib.pyplot as plt  # pylint: disable=import-outside-toplevel
  fig, axes = plt.subplots(1, 4, figsize=(17, 3.6))
  for ax, (curve, key, label) in zip(axes[:3], (("envs", "num_envs", "envs"), ("clips", "num_clips", "clips"),
                                                ("clip_length", "clip_seconds", "clip length (s)"))):
    pts = rows[curve]
    x = [p[key] for p in pts]
    ax.plot(x, [p["env_steps_per_s"] / 1e3 for p in pts], "o-", color="C0")
    ax.set(xlabel=label, ylabel="PPO training, thousand env steps/s", title=f"against {label}")
    ax.set_xscale("log" if curve != "clip_length" else "linear")
    ax.set_ylim(0, 1.15 * max(p["env_steps_per_s"] / 1e3 for p in pts))  # a flat curve is not drawn on the frame
    mem = [p["program_bytes"] / 2**30 if p["program_bytes"] else np.nan for p in pts]
    twin = ax.twinx()
    twin.plot(x, mem, "s--", color="C3")
    twin.set_ylabel("program memory (GiB)", color="C3")
    twin.set_ylim(0, 1.15 * np.nanmax(mem) if np.isfinite(mem).any() else 1)
  pae = rows["pae"]
  axes[3].plot([p["num_clips"] for p in pae], [p["step_s"] * 1e3 for p in pae], "o-", color="C2")
  axes[3].set(xscale="log", xlabel="clips in the PAE dataset", ylabel="ms per optimiser step",
              title="PAE training step against dataset")
  axes[3].set_ylim(0, 1.15 * max(p["step_s"] * 1e3 for p in pae))
  fig.tight_layout()
  path = out / "scaling.png"
  fig.savefig(path, dpi=100)
  plt.close(fig)
  return path


def main(argv=None) -> int:
  parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
  cli.add_out(parser, "bench_scaling", "results folder (summary.json, scaling.png; run it again to resume)")
  parser.add_argument("--envs", type=int, nargs="+", default=[1024, 4096, 8192, 16384, 32768])
  parser.add_argument("--clips", type=int, nargs="+", default=[170, 1700, 17000])
  parser.add_argument("--clip-seconds", type=float, nargs="+", default=[6.0, 30.0])
  parser.add_argument("--robot", default=robots.DEFAULT_ROBOT, choices=robots.known_robots(),
                      help="robots/<name>/: the env's robot (its synthetic clips follow its joints)")
  parser.add_argument("--base-envs", type=int, default=8192, help="envs of the clips and clip-length curves")
  parser.add_argument("--pae-clips", type=int, nargs="+", default=[170, 1700, 17000])
  parser.add_argument("--pae-steps", type=int, default=200, help="timed PAE optimiser steps per point")
  parser.add_argument("--repeats", type=int, default=3, help="timed iterations per point after the compiling one")
  parser.add_argument("--set", nargs="+", default=[], metavar="SECTION.FIELD=VALUE",
                      help="override any config field (sections env, ppo, network), e.g. env.physics_impl=jax")
  args = parser.parse_args(argv)
  bad = [f"--{n} {v}" for n, vals in (("envs", args.envs + [args.base_envs]), ("clips", args.clips),
                                     ("pae-clips", args.pae_clips)) for v in vals if v < 1]
  bad += [f"--clip-seconds {s:g}" for s in args.clip_seconds if s <= 0]
  if bad:
    parser.error(f"{', '.join(bad)}: sizes must be positive")
  try:
    cfgs = overrides.apply_all({"env": cfg_lib.DanceEnvConfig(robot=args.robot), "ppo": cfg_lib.PPOConfig(),
                                "network": cfg_lib.NetworkConfig()}, args.set)
    for envs in dict.fromkeys(args.envs + [args.base_envs]):  # Every size now, not after earlier points ran.
      _, physics = train.check_config(cfgs["env"], sized(cfgs["ppo"], envs))
  except ValueError as e:
    parser.error(str(e))
  env_cfg, ppo, network = cfgs["env"], cfgs["ppo"], cfgs["network"]
  clips0, seconds0 = args.clips[0], args.clip_seconds[0]
  curves = {"envs": [(n, clips0, seconds0) for n in args.envs],
            "clips": [(args.base_envs, c, seconds0) for c in args.clips],
            "clip_length": [(args.base_envs, clips0, s) for s in args.clip_seconds]}
  # The clips and clip-length curves first (the 170 vs 17,000 goal), then the envs; shared points run once.
  order = list(dict.fromkeys(curves["clips"] + curves["clip_length"] + curves["envs"]))
  path = args.out / "summary.json"
  # What a resumed run must share with the measured points: the card, jax, and every config.
  base = {"device": jax.devices()[0].device_kind, "jax": jax.__version__, "physics": physics, "overrides": args.set,
          "env_config": env_cfg.to_json(), "ppo_config": ppo.to_json(), "network_config": network.to_json(),
          "pae_steps": args.pae_steps, "pae_clip_seconds": seconds0}
  found = readers.read_json(path) if path.exists() else {}
  if found and {k: found.get(k) for k in base} != base:
    differ = sorted(k for k in base if found.get(k) != base[k])
    cli.fail(f"{path}: measured with other {', '.join(differ)} ({found.get('device')}, --set {found.get('overrides')});"
             " pass a new --out")
  done = {tuple(p["key"]): p for p in found.get("points", [])}
  pae = {p["num_clips"]: p for p in found.get("pae", [])}
  args.out.mkdir(parents=True, exist_ok=True)
  if done or pae:
    print(f"resuming {path}: {len(done)} PPO and {len(pae)} PAE points already measured", flush=True)

  def save(complete: bool) -> dict:  # After every point: a run cut off keeps what it measured.
    summary = {**base, "complete": complete, "points": list(done.values()), "pae": list(pae.values())}
    atomic.write_json(path, summary)
    return summary

  print(f"PPO training iteration on {jax.devices()[0]}; {physics}", flush=True)
  for key in order:
    if key in done:
      continue
    t0 = time.perf_counter()
    p = {"key": list(key), **ppo_point(env_cfg, ppo, network, *key, args.repeats)}
    p["point_wall_s"] = time.perf_counter() - t0
    done[key] = p
    save(False)
    mem = f"{p['program_bytes'] / 2**30:.2f} GiB" if p["program_bytes"] else "n/a"
    print(f"  {key[0]:6d} envs {key[1]:6d} clips {key[2]:5.1f} s: {p['env_steps_per_s']:12,.0f} env steps/s, "
          f"program {mem}, table {p['table_bytes'] / 2**20:.1f} MiB (compiled in {p['compile_s']:.1f} s, "
          f"{p['point_wall_s']:.0f} s in all)", flush=True)
  for c in args.pae_clips:
    if c not in pae:
      pae[c] = pae_point(c, seconds0, args.pae_steps, env_cfg.spec)
      save(False)
    print(f"  PAE {c:6d} clips: {pae[c]['step_s'] * 1e3:.2f} ms a step, bank {pae[c]['bank_bytes'] / 2**20:.1f} MiB",
          flush=True)
  table_for.cache_clear()  # The last table (GBs at 17,000 clips) is not kept past the sweep.
  summary = save(True)
  rows = {name: [done[k] for k in keys] for name, keys in curves.items()}
  rows["pae"] = [pae[c] for c in args.pae_clips]
  summary.update(rows, clips_ratio_last_to_first=rows["clips"][-1]["env_steps_per_s"] / rows["clips"][0][
      "env_steps_per_s"], envs_peak_env_steps_per_s=max(p["env_steps_per_s"] for p in rows["envs"]))
  atomic.write_json(path, summary)
  figure = plot(args.out, rows)
  print(f"throughput at {args.clips[-1]} clips: {summary['clips_ratio_last_to_first']:.2f}x that at {clips0}; "
        f"results: {path.resolve()}, figure {figure.resolve()}")
  return 0


if __name__ == "__main__":
  sys.exit(main())
