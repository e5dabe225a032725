"""PAE speed benchmark: training iterations/s (DFM N=0, FLD N) and encoding throughput vs batch size and precision.

    python -m dfm_jax.experiments.bench_encoder --out runs/bench_encoder.json
    python -m dfm_jax.experiments.bench_encoder --out runs/bench_encoder.json --set pae.batch_size=256

Encoding runs at the default matmul precision (TF32 on Ampere/Hopper GPUs) and at 'highest' (full float32); the
reconstruction difference between the two tells whether TF32 is safe for the RL reference. Numbers are measured
after compilation, with the device synchronised, as the median of --repeats timed calls. The effective PAEConfig
is saved in the results file under "config".
"""

import argparse
import pathlib
import time

import jax
import jax.numpy as jnp
import numpy as np

from dfm_jax import atomic, motion, overrides, robots
from dfm_jax import representation as rep
from dfm_jax.experiments import timing
from dfm_jax.representation import data, synthetic, training

PRECISIONS = ("default", "highest")


def parse_args(argv=None) -> argparse.Namespace:
  p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
  p.add_argument("--out", type=atomic.output_file, default=None, help="JSON file for the results")
  p.add_argument("--batches", default="1024,4096,16384,32768", help="windows per encode call")
  p.add_argument("--train-steps", type=int, default=100, help="timed training steps per model")
  p.add_argument("--repeats", type=int, default=5)
  p.add_argument("--fld-forecast-steps", type=int, default=100)
  p.add_argument("--model", default="committed", choices=("committed", "init"),
                 help="committed DFM model if present (else init), or an untrained one")
  p.add_argument("--window", type=int, default=None)
  p.add_argument("--channels", type=int, default=None)
  p.add_argument("--hidden", type=lambda s: tuple(int(w) for w in s.split(",")), default=None)
  p.add_argument("--synthetic-dances", type=int, default=0, help="synthetic clips instead of dfm_jax.motion")
  p.add_argument("--robot", default=robots.DEFAULT_ROBOT, choices=sorted(motion.LIBRARIES),
                 help="robots/<name>/: its joints (the PAE's input width), its library and its committed model")
  p.add_argument("--set", nargs="+", default=[], metavar="SECTION.FIELD=VALUE",
                 help="override any PAEConfig field after --window/--channels/--hidden, e.g. pae.batch_size=256 "
                      "(section: pae; N comes from --fld-forecast-steps)")
  args = p.parse_args(argv)
  if args.synthetic_dances and args.robot != robots.DEFAULT_ROBOT:
    p.error(f"--synthetic-dances: the synthetic dances are aibo's; drop it for --robot {args.robot} (its library)")
  try:
    args.config = pae_config(args)  # A typo in --set fails here, before any benchmark.
  except ValueError as e:
    p.error(str(e))
  return args


def pae_config(args: argparse.Namespace) -> rep.PAEConfig:
  """Table I defaults <- --window/--channels/--hidden <- `--set pae.*`. Each benchmark sets its own N."""
  flags = {k: getattr(args, k) for k in ("window", "channels", "hidden") if getattr(args, k) is not None}
  for item in args.set:
    if item.partition("=")[0].strip() in ("pae.forecast_steps", "pae.forecast_sample_steps"):
      raise ValueError(f"--set {item}: the benchmark trains N = 0 and N = --fld-forecast-steps with exact Eq. 3; "
                       "expected --fld-forecast-steps instead")
  joints = robots.load_robot(args.robot).num_joints
  config = overrides.apply_all({"pae": rep.PAEConfig(state_dim=joints, **flags)}, args.set)["pae"]
  config.replace(forecast_steps=args.fld_forecast_steps)  # Checks N before any work starts.
  return config


def _clips(args):
  if args.synthetic_dances:
    return synthetic.SyntheticLibrary(args.synthetic_dances).all_clips()
  return motion.library_for(args.robot).all_clips()


def bench_training(config: rep.PAEConfig, clips, steps: int) -> dict:
  mean, std = data.state_statistics(clips, config)
  bank = data.build_bank(clips, config, mean, std)
  state = training.init_train_state(config)
  state, _ = training.train_step(state, bank, std, config)  # Compile.
  jax.block_until_ready(state)
  start = time.perf_counter()
  for _ in range(steps):
    state, metrics = training.train_step(state, bank, std, config)
  jax.block_until_ready(state)
  rate = steps / (time.perf_counter() - start)
  return {"forecast_steps": config.forecast_steps, "iterations_per_s": rate, "windows_per_s": rate * config.batch_size,
          "decoded_windows_per_s": rate * config.batch_size * (config.forecast_steps + 1),
          "loss": float(metrics["loss"]), "seconds_for_config_iterations": config.iterations / rate}


def _model(args, config: rep.PAEConfig, clips) -> tuple[rep.PAEModel, str]:
  if args.model == "committed":
    name = rep.committed_name("dfm", args.robot)
    try:
      committed = rep.load_committed(name)
    except FileNotFoundError:
      committed = None
    if committed is not None and committed.config.network_only() == config.network_only():
      return committed, f"committed:{name}"
  mean, std = data.state_statistics(clips, config)
  model = rep.init_model(config, jax.random.key(0)).replace(state_mean=jnp.asarray(mean), state_std=jnp.asarray(std))
  return model, "untrained"


def bench_encoding(model: rep.PAEModel, windows: np.ndarray, batches: list[int], repeats: int) -> tuple[list, dict]:
  rows, recon = [], {}
  for precision in PRECISIONS:
    with jax.default_matmul_precision(None if precision == "default" else precision):
      encode = jax.jit(lambda m, w: rep.encode(m, w))
      roundtrip = jax.jit(lambda m, w: rep.decode(m, rep.encode(m, w))[..., -1, :])
      for b in batches:
        w = jnp.asarray(windows[:b])
        _, t_enc = timing.time_calls(encode, model, w, repeats=repeats)  # The first call compiles.
        _, t_rt = timing.time_calls(roundtrip, model, w, repeats=repeats)
        rows.append({"precision": precision, "batch": b, "encode_windows_per_s": b / t_enc,
                     "encode_ms": 1e3 * t_enc, "encode_decode_windows_per_s": b / t_rt, "encode_decode_ms": 1e3 * t_rt})
      b = min(4096, windows.shape[0])
      recon[precision] = np.asarray(roundtrip(model, jnp.asarray(windows[:b])))
  truth = windows[:recon["default"].shape[0], -1]
  diff = {"windows": int(truth.shape[0]),
          "mean_abs_diff_rad": float(np.mean(np.abs(recon["default"] - recon["highest"]))),
          "max_abs_diff_rad": float(np.max(np.abs(recon["default"] - recon["highest"]))),
          "last_frame_mae_default_rad": float(np.mean(np.abs(recon["default"] - truth))),
          "last_frame_mae_highest_rad": float(np.mean(np.abs(recon["highest"] - truth)))}
  return rows, diff


def main(argv=None) -> dict:
  args = parse_args(argv)
  config = args.config
  clips = _clips(args)
  device = jax.devices()[0].device_kind
  print(f"[bench_encoder] device {device}, config window={config.window} channels={config.channels} "
        f"hidden={config.hidden}, {len(clips)} clips", flush=True)
  train_rows = [bench_training(config.replace(forecast_steps=n), clips, args.train_steps)
                for n in (0, args.fld_forecast_steps)]
  model, source = _model(args, config, clips)
  batches = [int(b) for b in args.batches.split(",")]
  windows = np.concatenate([rep.clip_windows(np.asarray(c.qpos, np.float32), config.window, c.loop) for c in clips])
  windows = windows[np.random.default_rng(0).permutation(windows.shape[0])]
  while windows.shape[0] < max(batches):
    windows = np.concatenate([windows, windows])
  enc_rows, diff = bench_encoding(model, windows, batches, args.repeats)
  print("training (batch %d windows, default precision):" % config.batch_size)
  print("  N    it/s    windows/s  decoded windows/s  s per %d it" % config.iterations)
  for r in train_rows:
    print(f"  {r['forecast_steps']:<4d} {r['iterations_per_s']:7.1f} {r['windows_per_s']:10.0f} "
          f"{r['decoded_windows_per_s']:17.0f}  {r['seconds_for_config_iterations']:8.1f}")
  print(f"encoding ({source} model):")
  print("  precision  batch    encode win/s  ms      encode+decode win/s  ms")
  for r in enc_rows:
    print(f"  {r['precision']:<9s}  {r['batch']:<6d}  {r['encode_windows_per_s']:12.0f}  {r['encode_ms']:6.2f}  "
          f"{r['encode_decode_windows_per_s']:19.0f}  {r['encode_decode_ms']:6.2f}")
  print(f"default vs highest reconstruction (last frame, {diff['windows']} windows): mean |diff| "
        f"{diff['mean_abs_diff_rad']:.2e} rad, max {diff['max_abs_diff_rad']:.2e} rad; MAE to input "
        f"{diff['last_frame_mae_default_rad']:.4f} vs {diff['last_frame_mae_highest_rad']:.4f} rad")
  result = {"device": device, "jax": jax.__version__, "robot": args.robot, "config": config.to_json(), "model": source,
            "training": train_rows, "encoding": enc_rows, "precision_difference": diff}
  if args.out is not None:
    atomic.write_json(args.out, result)
    print(f"[bench_encoder] wrote {args.out}")
  return result


if __name__ == "__main__":
  main()
