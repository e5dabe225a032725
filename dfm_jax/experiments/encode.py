"""Motion representation experiment: train (or load) the DFM (N=0) and FLD (N=100) PAEs and compare reconstructions.

    python -m dfm_jax.experiments.encode --out runs/encode                    # train both, evaluate all 170 clips
    python -m dfm_jax.experiments.encode --out runs/encode --save-models dfm_jax/representation/models
    python -m dfm_jax.experiments.encode --out runs/eval --eval-only --clips 10  # the committed models
    python -m dfm_jax.experiments.encode --out runs/encode --set pae.noise=0.05 fld.forecast_steps=50
    python -m dfm_jax.experiments.encode --out runs/mine --motions my_clips/ --finetune --save-models models/mine
    python -m dfm_jax.experiments.encode --out runs/encode_humanoid --robot mit_humanoid  # its 42 gaits, d = 18

With --motions (a folder or .npz/.csv files, see dfm_jax.motion.motion_set) the PAEs train on that set (plus the
library with --include-library, where the set's clips are repeated so that half the training draws are theirs:
--motions-share), or fine-tune from the committed models with --finetune (without weight decay unless --weight-decay
or --set gives one: FINETUNE_WEIGHT_DECAY); every clip of the set is evaluated, and a warning names the clips
reconstructed more than 2x worse than the model's own training clips. --save-models keeps that baseline with each
model, so that train_dance and evaluate gate against it too (the library for the committed models).

DFM reconstructs each frame from a fresh encoding of the latest H frames; FLD encodes the first window once and
propagates φ with θ held (Eq. 1-2). Outputs: per_clip.csv/.md (MAE in rad against the designed reference, the
'orange curves' of the paper's Fig. 4), fig4/fig5/fig6 PNGs and summary.json. Rerunning with the same --out resumes
training from the checkpoints under OUT/train/. The effective PAE configs are written to OUT/config.json before
training starts (and to summary.json at the end).
"""

import argparse
import io
import json
import pathlib
import sys
import time

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from dfm_jax import atomic, overrides, robots  # noqa: E402
from dfm_jax import representation as rep  # noqa: E402
from dfm_jax.experiments import cli  # noqa: E402
from dfm_jax.representation import data as rep_data  # noqa: E402
from dfm_jax.representation import synthetic  # noqa: E402

MODELS = ("dfm", "fld")
UNSEEN_SPEEDS = (0.6, 0.9, 1.1, 1.4)  # Fig. 6: speeds not in the training library.
# Clips spread over a model's training clips (the library, for the committed models) whose reconstruction MAE is the
# quality gate's baseline.
BASELINE_CLIPS = 10


def parse_args(argv=None) -> argparse.Namespace:
  p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
  cli.add_out(p, "encode", "run folder (rerun with the same one to resume)")
  p.add_argument("--robot", default=robots.DEFAULT_ROBOT, choices=robots.known_robots(),
                 help="whose motion library to encode (the PAE's input width is its joint count)")
  p.add_argument("--eval-only", action="store_true", help="load models instead of training them")
  p.add_argument("--models-dir", type=pathlib.Path, default=None,
                 help="with --eval-only or --finetune: load DIR/dfm and DIR/fld (default: the committed models)")
  p.add_argument("--save-models", type=atomic.output_folder, default=None,
                 help="write the trained models as DIR/dfm and DIR/fld (npz + json, committable)")
  p.add_argument("--clips", type=int, default=None, help="evaluate N clips spread over the library (default all)")
  p.add_argument("--synthetic-dances", type=int, default=0,
                 help="use N synthetic dances instead of dfm_jax.motion (smoke runs only)")
  p.add_argument("--dance", default=None, help="dance for Fig. 4/5 (default: robot.json's figures.dance)")
  p.add_argument("--speed-dance", default=None, help="dance for Fig. 6 (default: robot.json's figures.speed_dance)")
  p.add_argument("--no-progress", action="store_true")
  m = cli.add_motion_set(p)
  cli.add_library_mix(m, "train on")
  m.add_argument("--finetune", action="store_true",
                 help="with --motions: start from the committed models (or --models-dir) and train --iterations more")
  g = p.add_argument_group("PAEConfig overrides (defaults: DFM Table I)")
  g.add_argument("--iterations", type=int)
  g.add_argument("--window", type=int)
  g.add_argument("--channels", type=int)
  g.add_argument("--hidden", type=lambda s: tuple(int(w) for w in s.split(",")), help="e.g. 64,64")
  g.add_argument("--batch-size", type=int)
  g.add_argument("--learning-rate", type=float)
  g.add_argument("--weight-decay", type=float, help="Table I's 5e-4; 0 with --finetune (FINETUNE_WEIGHT_DECAY)")
  g.add_argument("--noise", type=float)
  g.add_argument("--seed", type=int)
  g.add_argument("--val-every", type=int)
  g.add_argument("--checkpoint-every", type=int)
  g.add_argument("--fld-forecast-steps", type=int, default=100, help="FLD baseline N (paper: 100 at dt=0.01)")
  g.add_argument("--fld-forecast-sample-steps", type=int, default=0,
                 help="FLD: K random forecast steps per iteration instead of all N+1 (0 = exact Eq. 3)")
  g.add_argument("--set", nargs="+", default=[], metavar="SECTION.FIELD=VALUE",
                 help="override any PAEConfig field after the flags above: pae.FIELD (both models, not "
                      "forecast_steps/forecast_sample_steps), dfm.FIELD or fld.FIELD (one model), e.g. pae.noise=0.05 "
                      "fld.forecast_steps=50 (sections: pae, dfm, fld)")
  args = p.parse_args(argv)
  if not args.motions:
    given = [f for f, v in (("--include-library", args.include_library), ("--finetune", args.finetune),
                            ("--csv-fps", args.csv_fps), ("--extend", args.extend)) if v]
    if given:
      p.error(f"{', '.join(given)}: only with --motions PATH...")
  cli.check_library_mix(p, args)
  if args.finetune and args.eval_only:
    p.error("--finetune trains; --eval-only loads without training: expected one of them")
  if args.robot != robots.DEFAULT_ROBOT and args.synthetic_dances:
    p.error(f"--robot {args.robot}: --synthetic-dances are aibo's; use its gait library")
  try:
    model_configs(args)  # A typo in --set fails here, before the run folder exists.
    check_args(args)
  except ValueError as e:
    p.error(str(e))
  return args


def check_args(args: argparse.Namespace) -> None:
  """Flags outside the PAEConfig, checked before any folder is created."""
  if args.clips is not None and args.clips < 1:
    raise ValueError(f"--clips {args.clips}: expected a number of clips >= 1 (leave it out for all)")
  if args.synthetic_dances < 0:
    raise ValueError(f"--synthetic-dances {args.synthetic_dances}: expected >= 0")
  if args.models_dir is not None:
    if not (args.eval_only or getattr(args, "finetune", False)):
      raise ValueError("--models-dir is read with --eval-only or --finetune only; add one of them (or use "
                       "--save-models DIR to write models)")
    problem = cli.missing_models(args.models_dir, MODELS)
    if problem:
      raise ValueError(problem)


PER_MODEL_FIELDS = ("forecast_steps", "forecast_sample_steps")  # Set per model below; `pae.` cannot set them.


def model_configs(args: argparse.Namespace) -> dict[str, rep.PAEConfig]:
  """Table I defaults <- explicit flags <- `--set pae.*` (both models) <- N per model <- `--set dfm.*`/`fld.*`."""
  fields = ("iterations", "window", "channels", "hidden", "batch_size", "learning_rate", "weight_decay", "noise",
            "seed", "val_every", "checkpoint_every")
  flags = {f: getattr(args, f) for f in fields if getattr(args, f) is not None}
  if getattr(args, "finetune", False):
    flags.setdefault("weight_decay", FINETUNE_WEIGHT_DECAY)
  base = rep.PAEConfig(**flags, state_dim=robots.load_robot(getattr(args, "robot", robots.DEFAULT_ROBOT)).num_joints)
  assignments = getattr(args, "set", None) or []
  shared = [a for a in assignments if a.partition(".")[0].strip() == "pae"]
  for item in shared:
    if item.partition("=")[0].strip().partition(".")[2] in PER_MODEL_FIELDS:
      raise ValueError(f"--set {item}: {', '.join(PER_MODEL_FIELDS)} differ per model; expected dfm.FIELD or "
                       "fld.FIELD (or --fld-forecast-steps / --fld-forecast-sample-steps)")
  base = overrides.apply_all({"pae": base}, shared)["pae"]
  configs = {"pae": base, "dfm": base.replace(forecast_steps=0),
             "fld": base.replace(forecast_steps=args.fld_forecast_steps,
                                 forecast_sample_steps=args.fld_forecast_sample_steps)}
  configs = overrides.apply_all(configs, [a for a in assignments if a not in shared])
  return {name: configs[name] for name in MODELS}


def clip_library(args: argparse.Namespace):
  """The motion library (aibo: 34 dances x 5 speeds; mit_humanoid: its 42 gaits), or a synthetic stand-in for smoke
  runs."""
  if args.synthetic_dances:
    return synthetic.SyntheticLibrary(num_dances=args.synthetic_dances)
  import dfm_jax.motion  # pylint: disable=import-outside-toplevel  # here: synthetic smoke runs need no motion stage.
  return dfm_jax.motion.library_for(args.robot)


def _pick_dance(names, wanted: str | None, default: str) -> str:
  if wanted is not None:
    if wanted not in names:
      raise ValueError(f"--dance/--speed-dance: unknown dance {wanted!r}; known: {', '.join(names)}")
    return wanted
  if default in names:
    return default
  return next((n for n in names if default.split("_")[0] in n), names[0])


FINETUNE_FIELDS = ("iterations", "batch_size", "learning_rate", "weight_decay", "noise", "seed", "val_every",
                   "checkpoint_every")  # What --finetune may change; the architecture is the loaded model's.
# --finetune's weight decay unless one is given: with Table I's coupled L2 (5e-4), which pulls the loaded weights toward
# zero rather than toward the model, DFM's fine-tuning on the gait example's set stayed at 0.052 rad after 1,000
# iterations, against 0.040 without it (experiments/RESULTS.md, "A set of your own"; FLD's was not measured).
FINETUNE_WEIGHT_DECAY = 0.0


def loaded_models(args) -> dict:
  """The models --eval-only and --finetune start from (--models-dir, else the robot's committed ones), by name, with
  where each came from; {} when training from scratch."""
  if not (args.eval_only or getattr(args, "finetune", False)):
    return {}
  out = {}
  joints = robots.load_robot(args.robot).num_joints
  for name in MODELS:
    committed = rep.committed_name(name, args.robot)
    model = rep.load_model(args.models_dir / name) if args.models_dir else rep.load_committed(committed)
    where = args.models_dir / name / "config.json" if args.models_dir else f"committed:{committed}"
    if model.config.state_dim != joints:  # else the first clip fails on its shape, naming neither folder nor robot
      raise ValueError(f"{where}: field 'config.state_dim': found "
                       f"{model.config.state_dim}; expected {joints}, the joints of --robot {args.robot} (pass the "
                       "--robot the models were trained for, or models of this robot)")
    out[name] = (model, str(args.models_dir / name) if args.models_dir else f"committed:{committed}")
  return out


def training_config(config: rep.PAEConfig, init) -> rep.PAEConfig:
  """What a model trains with: `config`, or with --finetune the loaded model's own config (its architecture, N and
  window) with only FINETUNE_FIELDS taken from `config`."""
  return config if init is None else init.config.replace(**{f: getattr(config, f) for f in FINETUNE_FIELDS})


def training_clips(clips, config, name: str) -> tuple[list, list[str]]:
  """(the clips that model `name` trains on, the names of those left out): a non-looping clip with no room for the
  model's forecast of N frames (FLD's N = 100 after a window-long `--extend hold`) is still encoded and scored, but
  gives no training window."""
  used = [c for c in clips if rep_data.trains(c, config)]
  left_out = list(dict.fromkeys(c.name for c in clips if not rep_data.trains(c, config)))  # once, if repeated
  if left_out:
    need = rep_data.one_shot_frames(config)
    print(f"[encode] {name.upper()} model: {len(left_out)} one-shot clip(s) too short for its "
          f"N={config.forecast_steps} forecast left out of its training (still encoded and scored): "
          f"{', '.join(left_out)}; {need} frames or more would train it: pass the original recording through "
          "`python -m dfm_jax.motion check --extend mirror` instead of `--extend hold` (a loop of it), or set "
          "loop=True if it loops", flush=True)
  return used, left_out


def obtain_models(args, configs, clips, out: pathlib.Path, loaded: dict | None = None) -> tuple[dict, dict]:
  """Trains (resuming from OUT/train/<name>; with --finetune from the loaded model) or loads each model. `loaded`:
  `loaded_models(args)` when the caller has it already. Returns (models, training info)."""
  models, info = {}, {}
  for name, (model, source) in (loaded_models(args) if loaded is None else loaded).items():
    models[name], info[name] = model, {"source": source}
  for name in MODELS:
    if args.eval_only:
      continue
    init = models.get(name)
    config = training_config(configs[name], init)
    if init is not None:
      info[name]["finetuned_from"] = info[name].pop("source")
    start = time.perf_counter()
    used, left_out = training_clips(clips, config, name)
    info.setdefault(name, {})["num_training_clips"] = len({id(c) for c in used})  # a repeated clip counts once
    if left_out:
      info[name]["left_out_of_training"] = left_out
    result = rep.train(config, used, out / "train" / name, progress=not args.no_progress,
                       desc=f"{name.upper()} N={config.forecast_steps}", init=init)
    last = result.history[-1] if result.history else {}
    info[name] = {**info.get(name, {}), "source": str(out / "train" / name), "final_step": result.final_step,
                  "resumed_from": result.resumed_from, "wall_s": time.perf_counter() - start,
                  "timing": result.timing, "val_mae_rad": last.get("val_mae_rad"),
                  "val_last_frame_mae_rad": last.get("val_last_frame_mae_rad")}
    models[name] = result.model
  for name, model in models.items():
    info[name]["config"] = model.config.to_json()
    info[name]["size_mb"] = rep.model_size_bytes(model) / 1e6
  return models, info


def evaluate(models: dict, clips) -> list[dict]:
  """Per-clip MAE in rad over all frames and joints: DFM (fresh encoding) and FLD (encode once, propagate), plus
  each model under the other's encoding, which separates the effect of N from that of the encoding scheme."""
  rows = []
  for clip in clips:
    ref = np.asarray(clip.qpos, np.float32)
    q_dfm, _ = rep.dfm_reconstruct_clip(models["dfm"], ref, clip.loop)
    q_fld, _ = rep.fld_reconstruct_clip(models["fld"], ref)
    q_fld_fresh, _ = rep.dfm_reconstruct_clip(models["fld"], ref, clip.loop)
    q_dfm_prop, _ = rep.fld_reconstruct_clip(models["dfm"], ref)
    mae = lambda q: float(np.mean(np.abs(q - ref)))
    rows.append({"clip": clip.name, "speed": float(getattr(clip, "speed", 1.0)), "loop": bool(clip.loop),
                 "dfm_mae_rad": mae(q_dfm), "fld_mae_rad": mae(q_fld), "fld_model_fresh_mae_rad": mae(q_fld_fresh),
                 "dfm_model_propagated_mae_rad": mae(q_dfm_prop)})
  return rows


def baseline_mae(model, clips: list) -> float:
  """The quality gate's yardstick: the model's mean reconstruction MAE on BASELINE_CLIPS clips spread over `clips`,
  the distinct clips it trained on."""
  from dfm_jax.motion import motion_set  # pylint: disable=import-outside-toplevel
  distinct = list({id(c): c for c in clips}.values())  # a set's clips repeat in the training draws
  return float(np.mean(motion_set.reconstruction_mae(model, pick_clips(distinct, BASELINE_CLIPS))))


def model_baseline(model, model_dir: pathlib.Path | None, robot: str) -> tuple[float, str]:
  """(the gate's yardstick, what it was measured on) for a model from `model_dir` (None: a committed one): the MAE on
  its own training clips that `--save-models` kept, else on the robot's library, the committed models' training set
  (a model trained on a set alone may encode the library far worse than anything it saw). For such a model the gate
  finds the clips far worse than the rest of what it trained on, not whether it encodes the set well."""
  from dfm_jax import motion  # pylint: disable=import-outside-toplevel
  saved = rep.saved_baseline(model_dir) if model_dir is not None else None
  if saved is not None:
    return saved, "its training clips"
  return baseline_mae(model, motion.library_for(robot).all_clips()), "library"


def quality_gate(model, clips: list, robot: str, model_dir: pathlib.Path | None = None) -> tuple[str | None, str]:
  """(motion_set's warning naming the clips encoded far worse than the model's own training clips, or None; the line
  of their mean reconstruction MAE beside that baseline's) for a user's clips, as train_dance and evaluate print them;
  `model_dir` as for `model_baseline`."""
  from dfm_jax.motion import motion_set  # pylint: disable=import-outside-toplevel
  base, measured_on = model_baseline(model, model_dir, robot)
  maes = motion_set.reconstruction_mae(model, clips)
  return (motion_set.quality_warning([c.name for c in clips], maes, base, robot=robot),
          f"motion set reconstruction MAE {np.mean(maes):.4f} rad ({measured_on} {base:.4f})")


def motion_set_gate(rows: list[dict], base: float, measured_on: str, robot: str = robots.DEFAULT_ROBOT) -> dict:
  """The quality gate on a user's set: each clip's DFM reconstruction MAE against `base`, the DFM model's on its own
  training clips (or the library: `model_baseline`)."""
  from dfm_jax.motion import motion_set  # pylint: disable=import-outside-toplevel
  names, maes = [r["clip"] for r in rows], [r["dfm_mae_rad"] for r in rows]
  return {"baseline_dfm_mae_rad": base, "baseline_clips": measured_on, "factor": motion_set.GATE_FACTOR,
          "flagged": [n for n, _ in motion_set.flagged(names, maes, base)],
          "warning": motion_set.quality_warning(names, maes, base, robot=robot)}


def pick_clips(clips: list, count: int | None) -> list:
  """`count` clips evenly spread over the dance-major library (all when None)."""
  if count is None or count >= len(clips):
    return list(clips)
  return [clips[i] for i in np.linspace(0, len(clips) - 1, count).round().astype(int)]


# --- Outputs ---------------------------------------------------------------------------------------------------


def write_tables(rows: list[dict], out: pathlib.Path) -> None:
  atomic.write_csv(out / "per_clip.csv", rows)
  cols = list(rows[0])
  lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
  for r in rows:
    lines.append("| " + " | ".join(f"{v:.4f}" if isinstance(v, float) and k != "speed" else str(v)
                                   for k, v in r.items()) + " |")
  mean = {k: np.mean([r[k] for r in rows]) for k in cols if k.endswith("_rad")}
  lines.append("| **mean** | | | " + " | ".join(f"**{mean[k]:.4f}**" for k in cols if k in mean) + " |")
  atomic.write(out / "per_clip.md", "\n".join(lines) + "\n")


def _save_figure(fig, path: pathlib.Path) -> None:
  buf = io.BytesIO()
  fig.savefig(buf, format="png", dpi=110)
  plt.close(fig)
  atomic.write(path, buf.getvalue())


def _legend_on_top(ax, ncol: int, extend: bool = True, room: float = 0.4, **kwargs) -> None:
  """A legend in a band (`room` times the data's height) added above the curves, so that it hides none of them;
  `extend` once per shared y axis."""
  if extend:
    lo, hi = ax.get_ylim()
    ax.set_ylim(lo, hi + room * (hi - lo))
  ax.legend(loc="upper center", ncol=ncol, fontsize=7, title_fontsize=7, **kwargs)


def plot_reconstruction(models, clip, out: pathlib.Path,
                        joints: tuple[str, ...] = robots.load_robot().figures.reconstruction_joints,
                        joint_names: tuple[str, ...] = robots.load_robot().joint_names) -> pathlib.Path:
  """Fig. 4's orange curves: designed reference vs DFM and FLD reconstructions of `joints` (aibo: the rear-right
  leg)."""
  ref = np.asarray(clip.qpos, np.float32)
  q_dfm, _ = rep.dfm_reconstruct_clip(models["dfm"], ref, clip.loop)
  q_fld, _ = rep.fld_reconstruct_clip(models["fld"], ref)
  t = np.arange(ref.shape[0]) / clip.fps
  fig, axes = plt.subplots(len(joints), 1, figsize=(9, 2.2 * len(joints)), sharex=True)
  for ax, joint in zip(axes, joints):
    j = joint_names.index(joint)
    ax.plot(t, ref[:, j], color="tab:blue", label="reference")
    ax.plot(t, q_fld[:, j], color="tab:purple", ls="--", label="FLD (encode once, N=%d)" %
            models["fld"].config.forecast_steps)
    ax.plot(t, q_dfm[:, j], color="tab:orange", label="DFM (fresh encoding, N=0)")
    ax.set_ylabel(f"{joint} [rad]")
  for ax in axes:  # A legend on every panel: each reads on its own.
    ax.legend(loc="upper right", fontsize=8)
  axes[0].set_title(f"{clip.name} (speed {getattr(clip, 'speed', 1.0)}): reconstruction from the representation")
  axes[-1].set_xlabel("time [s]")
  path = out / "fig4_reconstruction.png"
  _save_figure(fig, path)
  return path


def plot_latents(models, clip, out: pathlib.Path) -> pathlib.Path:
  """Fig. 5: sin(2πφ) and f of every channel over one dance, FLD (left) and DFM (right); one colour per latent
  channel, the same in all four panels, each with its legend."""
  ref = np.asarray(clip.qpos, np.float32)
  _, z_dfm = rep.dfm_reconstruct_clip(models["dfm"], ref, clip.loop)
  _, z_fld = rep.fld_reconstruct_clip(models["fld"], ref)
  t = np.arange(ref.shape[0]) / clip.fps
  fig, axes = plt.subplots(2, 2, figsize=(12, 6), sharex=True)
  for col, (label, z) in enumerate((("FLD", z_fld), ("DFM", z_dfm))):
    phase, freq = np.asarray(z.phase), np.asarray(z.frequency)
    for ch in range(phase.shape[1]):
      axes[0, col].plot(t, np.sin(2 * np.pi * phase[:, ch]), lw=0.9, label=f"ch {ch}")
      axes[1, col].plot(t, freq[:, ch], lw=0.9, label=f"ch {ch}")
    axes[0, col].set_title(f"{label}: {clip.name}")
    axes[0, col].set_ylabel("sin(2π φ)")
    axes[1, col].set_ylabel("f [Hz]")
    axes[1, col].set_xlabel("time [s]")
  for ax in axes.flat:
    _legend_on_top(ax, 4, room=0.6, title="latent channel")
  path = out / "fig5_latents.png"
  _save_figure(fig, path)
  return path


def frequency_vs_speed(models, library, dance: str) -> dict:
  """Mean latent frequency per channel over the clip of `dance` at seen and unseen speeds (Fig. 6 data)."""
  speeds = sorted(set(synthetic.SPEEDS) | set(UNSEEN_SPEEDS))
  result = {"dance": dance, "speeds": speeds, "unseen": list(UNSEEN_SPEEDS)}
  for name in MODELS:
    per_speed = []
    for s in speeds:
      clip = library.build_clip(dance, speed=s)
      per_speed.append(np.asarray(rep.encode_clip(models[name], clip.qpos, clip.loop).frequency).mean(axis=0))
    result[name] = np.stack(per_speed).tolist()  # [speeds, c]
  return result


def plot_frequency_vs_speed(data: dict, out: pathlib.Path) -> pathlib.Path:
  """Fig. 6: one colour per latent channel (legend), filled markers at training speeds, open ones at unseen speeds."""
  from matplotlib.lines import Line2D  # pylint: disable=import-outside-toplevel
  speeds = np.array(data["speeds"])
  unseen = np.isin(speeds, data["unseen"])
  fig, axes = plt.subplots(1, 2, figsize=(11, 4), sharey=True)
  for ax, name in zip(axes, MODELS):
    freq = np.array(data[name])
    for ch in range(freq.shape[1]):
      line, = ax.plot(speeds, freq[:, ch], lw=1, label=f"ch {ch}")
      ax.plot(speeds[~unseen], freq[~unseen, ch], "o", color=line.get_color())
      ax.plot(speeds[unseen], freq[unseen, ch], "o", mfc="white", color=line.get_color())
    ax.set_title(f"{name.upper()}: {data['dance']} (open markers: unseen speeds)")
    ax.set_xlabel("speed factor")
  markers = [Line2D([], [], ls="", marker="o", color="gray", label="training speed"),
             Line2D([], [], ls="", marker="o", mfc="white", color="gray", label="unseen speed")]
  for k, ax in enumerate(axes):  # The y axis is shared: its band above the curves is added once.
    _legend_on_top(ax, 5, extend=k == 0, handles=ax.get_legend_handles_labels()[0] + markers,
                   title="colour: latent channel")
  axes[0].set_ylabel("mean latent frequency f [Hz]")
  path = out / "fig6_frequency_vs_speed.png"
  _save_figure(fig, path)
  return path


def load_motions(args) -> list | None:
  """The user's motion set (before the run folder exists), or None without --motions; bad files exit 2."""
  return cli.load_motion_set(args, "[encode] ")


def main(argv=None) -> dict:
  """Runs the experiment; bad input or a diverged training prints `error: ...` and exits 2 (no traceback)."""
  args = parse_args(argv)
  try:
    return run(args, argv)
  except (ValueError, FileNotFoundError) as e:  # The project's errors name the file, field and fix.
    print(f"error: {e}", file=sys.stderr)
    raise SystemExit(2) from None


def run(args: argparse.Namespace, argv=None) -> dict:
  library = clip_library(args)
  names = library.dance_names()
  if args.synthetic_dances:  # Stand-ins: _pick_dance takes the one nearest the robot's figure dances.
    figures = robots.load_robot(args.robot).figures
    fig_default, speed_default = figures.dance or names[0], figures.speed_dance or names[0]
  else:
    import dfm_jax.motion  # pylint: disable=import-outside-toplevel  # as clip_library: synthetic runs need none.
    fig_default = dfm_jax.motion.figure_dance(args.robot)
    speed_default = dfm_jax.motion.figure_dance(args.robot, "speed_dance")
  dance = _pick_dance(names, args.dance, fig_default)  # Before training, so a typo costs nothing.
  speed_dance = _pick_dance(names, args.speed_dance, speed_default)
  user_clips = load_motions(args)
  configs = model_configs(args)
  clips = library.all_clips()
  train_clips = clips
  if user_clips is not None:
    rows = cli.library_mix(args, len(user_clips), len(clips), "[encode] ")
    clips = user_clips + (list(clips) if args.include_library else [])
    train_clips = [clips[i] for i in rows]
  loaded = loaded_models(args)
  if not args.eval_only:  # A clip too short for a model fails here, before the run folder exists.
    for name in MODELS:
      init = loaded[name][0] if name in loaded else None
      fix = ("a longer recording, or the file's loop flag if it loops" if init is not None else
             "a longer recording, the file's loop flag if it loops, or a shorter --window (and for FLD fewer "
             "--fld-forecast-steps)")
      config = training_config(configs[name], init)
      # A one-shot that is one window long but has no room for the FLD forecast is left out of that model's training
      # only (`training_clips`); any other clip without a training window, or a set without one, is refused.
      refused = [c for c in clips if not rep_data.trains(c, config) and (c.loop or c.qpos.shape[0] < config.window)]
      if not any(rep_data.trains(c, config) for c in clips):
        refused = list(clips)
      rep_data.check_trainable(refused, config, f"{name.upper()} model", fix)
  out = args.out.absolute()
  out.mkdir(parents=True, exist_ok=True)
  print(f"[encode] run folder: {out}", flush=True)
  if not args.eval_only:
    atomic.write_json(out / "config.json", {name: c.to_json() for name, c in configs.items()})
  models, info = obtain_models(args, configs, train_clips, out, loaded)
  # Each model keeps its MAE on the clips it trained on, the yardstick of later runs' quality gates: measured here for
  # a model trained here, carried over for one only evaluated.
  if args.eval_only:
    saved = {n: rep.saved_baseline(args.models_dir / n) for n in MODELS} if args.models_dir else {}
    baselines = {n: b for n, b in saved.items() if b is not None}
  elif args.save_models is not None or user_clips is not None:
    baselines = {name: baseline_mae(model, train_clips) for name, model in models.items()}
  else:
    baselines = {}
  if args.save_models is not None:
    for name, model in models.items():
      info[name]["saved_to"] = str(rep.save_model(model, args.save_models / name, format="npz",
                                                  baseline_mae_rad=baselines.get(name)))
  start = time.perf_counter()
  eval_clips = pick_clips(clips, args.clips) if user_clips is None else user_clips
  rows = evaluate(models, eval_clips)
  eval_s = time.perf_counter() - start
  write_tables(rows, out)
  gate = None
  if user_clips is not None:
    base = ((baselines["dfm"], "its training clips") if "dfm" in baselines else
            model_baseline(models["dfm"], None, args.robot))
    gate = motion_set_gate(rows, *base, args.robot)
  fig_clip = library.build_clip(dance, speed=1.0)
  speed_data = frequency_vs_speed(models, library, speed_dance)
  spec = robots.load_robot(args.robot)
  figures = [plot_reconstruction(models, fig_clip, out, spec.figures.reconstruction_joints, spec.joint_names),
             plot_latents(models, fig_clip, out),
             plot_frequency_vs_speed(speed_data, out)]
  mean = lambda key: float(np.mean([r[key] for r in rows]))
  summary = {
      "dfm_recon_mae_rad": mean("dfm_mae_rad"), "fld_recon_mae_rad": mean("fld_mae_rad"),
      "fld_model_fresh_encoding_mae_rad": mean("fld_model_fresh_mae_rad"),
      "dfm_model_propagated_mae_rad": mean("dfm_model_propagated_mae_rad"),
      "num_clips_evaluated": len(rows), "num_training_clips": len(clips),
      "num_training_draws_per_pass": len(train_clips),
      "eval_s": eval_s,
      "training_speed": {n: info[n].get("timing") for n in MODELS}, "models": info,
      "frequency_vs_speed": speed_data, "figure_dance": dance, "motion_set_gate": gate, "robot": args.robot,
      "files": {"per_clip_csv": str(out / "per_clip.csv"), "per_clip_md": str(out / "per_clip.md"),
                "figures": [str(f) for f in figures]},
      "command": " ".join(sys.argv) if argv is None else " ".join(["encode", *argv]),
  }
  atomic.write(out / "summary.json", json.dumps(summary, indent=2))
  print(f"[encode] {len(rows)} clips: reconstruction MAE DFM {summary['dfm_recon_mae_rad']:.4f} rad, "
        f"FLD {summary['fld_recon_mae_rad']:.4f} rad "
        f"(FLD model, fresh encoding {summary['fld_model_fresh_encoding_mae_rad']:.4f} rad; "
        f"DFM model, propagated {summary['dfm_model_propagated_mae_rad']:.4f} rad)")
  for name in MODELS:
    timing = info[name].get("timing")
    if timing:
      print(f"[encode] {name} training: {timing['iterations_per_s']:.1f} it/s, {timing['windows_per_s']:.0f} "
            f"windows/s on {timing['device']}")
  if gate is not None:
    for r in rows:
      print(f"[encode]   {r['clip']}: DFM {r['dfm_mae_rad']:.4f} rad, FLD {r['fld_mae_rad']:.4f} rad")
    print(f"[encode] baseline, the DFM model on {gate['baseline_clips']} (up to {BASELINE_CLIPS} clips): "
          f"{gate['baseline_dfm_mae_rad']:.4f} rad")
    if gate["warning"]:
      print(f"[encode] {gate['warning']}")
  print(f"[encode] results: {out / 'summary.json'}, {out / 'per_clip.md'}, "
        f"figures {', '.join(f.name for f in figures)}")
  if args.save_models is not None:
    print(f"[encode] models saved to {args.save_models / 'dfm'} and {args.save_models / 'fld'}")
  return summary


if __name__ == "__main__":
  main()
