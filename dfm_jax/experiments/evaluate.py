"""Tracking accuracy (DFM Table IV, in simulation): each policy rolled out deterministically on every clip from frame 0
for the whole clip, MAE between the designer's joint positions and the simulated ones over all 14 joints.

    python -m dfm_jax.experiments.evaluate --out runs/eval                  # committed policies (dfm, fld, deepmimic)
    python -m dfm_jax.experiments.evaluate --policy runs/dfm/policy --clips 5 --out /tmp/eval
    python -m dfm_jax.experiments.evaluate --policy runs/mine/policy --motions my_clips/ --out /tmp/eval_mine

With --motions the policies are rolled out on that set (dfm_jax.motion.motion_set): clips of different lengths run
for the longest one, and each clip's MAE and falls count its own frames only (the table's valid_mask).

Writes mae.md (per speed and overall; per clip in mae.csv), summary.json ({"mae_rad": {policy: value}}) and
fig4_joint_tracking.png (reference, reconstruction and simulated angle for a rear-leg-lift dance, paper Fig. 4).
"""

import argparse
import os
import pathlib
import sys
import time

from dfm_jax import xla_flags  # before jax: XLA reads XLA_FLAGS once
xla_flags.set_defaults()
os.environ.setdefault("JAX_DEFAULT_MATMUL_PRECISION", "highest")

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from dfm_jax import atomic, robot  # noqa: E402
from dfm_jax.experiments import compile_cache  # noqa: E402
from dfm_jax.learning import env as env_lib  # noqa: E402
from dfm_jax.learning import policy as policy_lib  # noqa: E402
from dfm_jax.learning import reference  # noqa: E402

PLOT_DANCE = "rear_leg_alternate"
PLOT_JOINTS = ("RR_hip_pitch", "RR_knee", "FL_hip_pitch")
ROLLOUT_BATCH = 24  # clips per compiled rollout (envs in one vmap)


def _inputs(meta: dict, num_clips: int | None, trained_clips: bool = False, motions: list | None = None):
  """Clips and PAE model as the policy was trained (tiny runs: synthetic clips and the tiny untrained PAE); all 170
  library clips, or with `trained_clips` the ones the policy was trained on."""
  representation = meta.get("representation", "")
  if representation == "tiny-untrained" or all(n.startswith("synthetic_") for n in meta.get("clips", [])):
    from dfm_jax.experiments import train_dance  # pylint: disable=import-outside-toplevel
    clips, model, rep, _ = train_dance.load_inputs(meta["conditioning"], "tiny")
  else:
    from dfm_jax.motion import library  # pylint: disable=import-outside-toplevel
    clips, model, rep = library.all_clips(), None, None
    if trained_clips:
      clips = library.clips_from_labels(meta["clips"])
    if representation.startswith("committed:"):
      from dfm_jax import representation as rep  # pylint: disable=import-outside-toplevel
      model = rep.load_committed(representation.split(":", 1)[1])
    elif representation and pathlib.Path(representation).is_dir():  # train_dance --models-dir: a saved PAE.
      from dfm_jax import representation as rep  # pylint: disable=import-outside-toplevel
      model = rep.load_model(pathlib.Path(representation))
  if motions is not None:
    clips = motions
  if num_clips:
    plot = [c for c in clips if getattr(c, "name", "") == PLOT_DANCE and c.speed == 1.0]
    clips = (plot + [c for c in clips if not any(c is p for p in plot)])[:num_clips]  # identity: clips hold arrays
  return clips, model, rep


def rollout(folder: pathlib.Path, num_clips: int | None = None, trained_clips: bool = False,
            batch: int = ROLLOUT_BATCH, motions: list | None = None) -> dict:
  """Simulated joints [N, T, 14] with reference and reconstruction, for every clip, noise off, no resets.

  Clips run `batch` at a time through one compiled rollout (the last batch padded): on the 2-core CPU machine one
  rollout of all 170 clips at once never returned (XLA's CPU runtime sat idle waiting on it, 2026-12-13)."""
  policy, env_cfg, meta = policy_lib.load_policy(folder)
  clips, model, rep = _inputs(meta, num_clips, trained_clips, motions)
  if motions is not None and model is not None:
    _quality_gate(model, clips)
  num_frames = max(c.qpos.shape[0] for c in clips)
  # Every rollout starts at frame 0, so FLD's held-latent reference is needed for that start only (the training
  # grid of starts would decode a whole clip per start and clip: over an hour for 170 clips on CPU).
  # Table IV's simulator is MJX's JAX physics for every policy, whichever backend trained it (physics_impl).
  env_cfg = env_cfg.replace(noise_level=0.0, episode_length=num_frames - 1, fld_start_stride=num_frames,
                            physics_impl="jax", warp_graph_mode="")
  table = reference.build_reference_table(clips, env_cfg, model=model, rep=rep)
  env = env_lib.DanceEnv(env_cfg, table)
  n = len(clips)
  batch = min(batch, n)

  @jax.jit
  def run(keys, clip_ids):
    zeros = jnp.zeros(batch, jnp.int32)
    state = jax.vmap(env.reset_to)(keys, clip_ids, zeros, zeros)

    def body(state, key):
      action, _ = jax.vmap(policy)(state.obs, jax.random.split(key, batch))
      state = jax.vmap(env.step)(state, action)
      return state, (state.pipeline_state.qpos[:, 7:], state.done)

    _, (q, done) = jax.lax.scan(body, state, jax.random.split(keys[0], num_frames - 1))
    return state.pipeline_state.qpos[:, 7:], q, done

  keys = jax.random.split(jax.random.key(0), n)
  q_sim, fell = [], []
  for start in range(0, n, batch):
    ids = np.minimum(np.arange(start, start + batch), n - 1)  # Pad the last batch with the last clip.
    keep = min(batch, n - start)
    q0, q, done = run(keys[ids], jnp.asarray(ids, jnp.int32))
    q_sim.append(np.concatenate([np.asarray(q0)[:, None], np.swapaxes(np.asarray(q), 0, 1)], axis=1)[:keep])
    fell.append(np.swapaxes(np.asarray(done), 0, 1)[:keep] > 0)  # [keep, T - 1]
    if n > batch:
      print(f"      clips {start + keep}/{n}", flush=True)
  fld = env_cfg.conditioning == "fld"  # FLD's reference from frame 0 is the held-theta one of start 0.
  q_star = np.asarray(table.fld_q_star[:, 0, :num_frames] if fld else table.q_star)
  mask = np.asarray(reference.valid_mask(table))  # [N, T]; step k ends on frame k + 1.
  fell = (np.concatenate(fell) & mask[:, 1:]).any(axis=1)
  return {"clips": clips, "q_sim": np.concatenate(q_sim), "q_ref": np.asarray(table.q_ref), "q_star": q_star,
          "fell": fell, "mask": mask, "conditioning": env_cfg.conditioning}


def _quality_gate(model, clips: list) -> None:
  """Prints the motion set's reconstruction error against the library's, before any rollout compiles."""
  from dfm_jax.experiments.encode import BASELINE_CLIPS, pick_clips  # pylint: disable=import-outside-toplevel
  from dfm_jax.motion import library, motion_set  # pylint: disable=import-outside-toplevel
  base = float(np.mean(motion_set.reconstruction_mae(model, pick_clips(library.all_clips(), BASELINE_CLIPS))))
  maes = motion_set.reconstruction_mae(model, clips)
  print(motion_set.quality_warning([c.name for c in clips], maes, base)
        or f"      motion set reconstruction MAE {np.mean(maes):.4f} rad (library {base:.4f})", flush=True)


def mae_tables(results: dict[str, dict]) -> tuple[list[dict], dict[str, float]]:
  """Per-clip rows and the overall MAE per policy (mean |q_ref - q_sim| over joints and frames)."""
  rows, overall = [], {}
  for name, r in results.items():
    mask = r.get("mask", np.ones(r["q_ref"].shape[:2], bool))  # padding of shorter clips counts for nothing.
    err = (np.abs(r["q_ref"] - r["q_sim"]).mean(axis=2) * mask).sum(axis=1) / mask.sum(axis=1)
    overall[name] = float(err.mean())
    for clip, e, fell in zip(r["clips"], err, r["fell"]):
      rows.append({"policy": name, "clip": clip.name, "speed": clip.speed, "mae_rad": float(e), "fell": bool(fell)})
  return rows, overall


def write_report(out: pathlib.Path, results: dict[str, dict]) -> dict:
  out.mkdir(parents=True, exist_ok=True)
  rows, overall = mae_tables(results)
  atomic.write_csv(out / "mae.csv", rows)
  speeds = sorted({r["speed"] for r in rows})
  names = list(results)
  lines = ["| speed | " + " | ".join(names) + " |", "|---|" + "---|" * len(names)]
  for s in speeds:
    cells = [np.mean([r["mae_rad"] for r in rows if r["policy"] == n and r["speed"] == s]) for n in names]
    lines.append(f"| {s:g} | " + " | ".join(f"{c:.4f}" for c in cells) + " |")
  lines.append("| **all** | " + " | ".join(f"**{overall[n]:.4f}**" for n in names) + " |")
  falls = {n: int(sum(r["fell"] for r in rows if r["policy"] == n)) for n in names}
  text = ("# Tracking MAE (rad), designer reference vs simulated joints, all 14 joints, whole clip\n\n"
          + "\n".join(lines) + f"\n\nClips with a fall: {falls}. Paper (hardware): FLD 0.132, DFM 0.094.\n")
  atomic.write(out / "mae.md", text)
  summary = {"mae_rad": overall, "falls": falls, "num_clips": {n: len(r["clips"]) for n, r in results.items()}}
  atomic.write_json(out / "summary.json", summary)
  _plot(out / "fig4_joint_tracking.png", results)
  print(text)
  return summary


def _plot(path: pathlib.Path, results: dict[str, dict]) -> None:
  import matplotlib  # pylint: disable=import-outside-toplevel
  matplotlib.use("Agg")
  import matplotlib.pyplot as plt  # pylint: disable=import-outside-toplevel
  fig, axes = plt.subplots(len(PLOT_JOINTS), len(results), figsize=(4 * len(results), 2.5 * len(PLOT_JOINTS)),
                           squeeze=False)
  for col, (name, r) in enumerate(results.items()):
    names = [c.name for c in r["clips"]]
    i = names.index(PLOT_DANCE) if PLOT_DANCE in names else 0
    t = np.arange(r["q_ref"].shape[1]) / robot.MOTION_FPS
    for row, joint in enumerate(PLOT_JOINTS):
      j = robot.JOINT_NAMES.index(joint)
      ax = axes[row, col]
      ax.plot(t, r["q_ref"][i, :, j], label="reference")
      ax.plot(t[:r["q_star"].shape[1]], r["q_star"][i, :, j], label="reconstruction")
      ax.plot(t, r["q_sim"][i, :, j], label="simulated")
      ax.set_title(f"{name}: {names[i]} {joint}", fontsize=8)
      ax.set_xlabel("s")
      ax.set_ylabel("rad")
  axes[0, 0].legend(fontsize=7)
  fig.tight_layout()
  fig.savefig(path, dpi=100)
  plt.close(fig)


def main(argv=None) -> int:
  compile_cache.enable()
  parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
  parser.add_argument("--policy", type=pathlib.Path, action="append",
                      help="policy folder (repeatable); default: committed dfm, fld, deepmimic")
  parser.add_argument("--clips", type=int, default=None, help="evaluate only the first N clips")
  parser.add_argument("--trained-clips", action="store_true",
                      help="evaluate each policy on the clips it was trained on (default: all 170 clips)")
  parser.add_argument("--out", type=pathlib.Path, default=pathlib.Path("runs/evaluate"))
  m = parser.add_argument_group("a motion set of your own (dfm_jax.motion.motion_set)")
  m.add_argument("--motions", nargs="+", type=pathlib.Path, metavar="PATH", help="folder(s) or .npz/.csv clip files")
  m.add_argument("--csv-fps", type=float, help="frame rate of the set's .csv files")
  m.add_argument("--extend", choices=("tile", "hold", "mirror"), help="how clips under one window are extended")
  args = parser.parse_args(argv)
  if not args.motions and (args.csv_fps or args.extend):
    parser.error("--csv-fps, --extend: only with --motions PATH...")
  if args.motions and (args.clips or args.trained_clips):
    parser.error("--motions evaluates the whole set: expected no --clips or --trained-clips with it")
  motions = None
  if args.motions:
    from dfm_jax.motion import MotionError, motion_set  # pylint: disable=import-outside-toplevel
    try:
      motions = motion_set.load_motion_set(args.motions, csv_fps=args.csv_fps, extend=args.extend)
    except MotionError as e:
      print(f"error: {e}", file=sys.stderr)
      return 2
    print(f"motion set: {motion_set.describe(motions)}", flush=True)
  folders = args.policy or [policy_lib.POLICIES_DIR / n for n in ("dfm", "fld", "deepmimic")
                            if (policy_lib.POLICIES_DIR / n).exists()]
  if not folders:
    raise FileNotFoundError(f"No committed policies under {policy_lib.POLICIES_DIR}; train one with "
                            "python -m dfm_jax.experiments.train_dance and pass --policy DIR/policy")
  results = {}
  for i, folder in enumerate(folders):
    print(f"[{i + 1}/{len(folders)}] rolling out {folder} ...", flush=True)
    t0 = time.time()
    r = rollout(folder, args.clips, args.trained_clips, motions=motions)
    name = folder.name if folder.name != "policy" else f"{r['conditioning']}:{folder.parent.name}"
    print(f"      {name}: {len(r['clips'])} clips x {r['q_sim'].shape[1]} frames in {time.time() - t0:.0f} s",
          flush=True)
    results[name] = r
  write_report(args.out, results)
  return 0


if __name__ == "__main__":
  sys.exit(main())
