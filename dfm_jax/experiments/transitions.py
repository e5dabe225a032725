"""Transition experiment (DFM, Natural Transition, Fig. 7): random pairs of dances switched at random times.

    python -m dfm_jax.experiments.transitions --out runs/transitions            # committed PAE and policies
    python -m dfm_jax.experiments.transitions --out runs/tr-tiny --tiny --pairs 2 --seconds-after 0.6
    python -m dfm_jax.experiments.transitions --out runs/transitions-noisy --set env.noise_level=1

Each pair (A, B, t_s): A plays from its start; at t_s the command switches to B, which starts at its beginning.
Conditions, all run in MJX (batched over pairs, jitted, noise off):
- latent_interpolation: the DFM policy; both dances keep playing and the observed latents are
  blend(enc(A window), enc(B window), alpha) with alpha 0 -> 1 over 0.5 s (latent_blend.blend); q* decoded from them.
- hard_switch: the same DFM policy, the reference (latents and q*) jumps to B's at t_s.
- deepmimic_hard_switch (when a DeepMimic policy is available): the paper's baseline; its q_ref and clip phase jump.
Metrics in the transition window [t_s, t_s + 1 s): peak and RMS joint angular velocity and jerk of head pitch,
head yaw and all joints (jerk: second difference of the measured joint velocity); falls; tracking error
|q - q_ref_B| (rad) from t_s + 0.5 s to the end. The reference-level comparison (no physics) gives the same
velocity figures for the decoded blended reference, the decoded hard-switched one and the raw hard-switched q_ref.
Outputs: summary.json (peak_head_velocity, falls, ...), per_pair.csv, fig7_transition.png, config.json (the
evaluation env configs and the run's settings). The env configs are the policies' own with noise off and the
episode length of the run; `--set env.FIELD=VALUE` changes them after that (both policies' envs).
"""

import argparse
import json
import pathlib
import sys
import time

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from dfm_jax import atomic, overrides, policy_io, readers, robot  # noqa: E402
from dfm_jax.experiments import cli  # noqa: E402

WINDOW_S = 1.0  # Transition window after the switch: the 0.5 s blend plus 0.5 s of settling (dfm_jax choice).
HEAD = (robot.JOINT_NAMES.index("head_pitch"), robot.JOINT_NAMES.index("head_yaw"))


def parse_args(argv=None) -> argparse.Namespace:
  p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
  cli.add_out(p, "transitions")
  p.add_argument("--tiny", action="store_true", help="untrained tiny PAE + random policies (pipeline check only)")
  p.add_argument("--pae", type=pathlib.Path, default=None)
  p.add_argument("--policy", type=pathlib.Path, default=None, help="DFM policy folder (default: committed dfm)")
  p.add_argument("--deepmimic-policy", type=pathlib.Path, default=None,
                 help="DeepMimic policy folder (default: committed deepmimic if present, else skipped)")
  p.add_argument("--pairs", type=int, default=32)
  p.add_argument("--seed", type=int, default=0)
  p.add_argument("--switch-range", type=float, nargs=2, default=(1.0, 2.5), help="t_s drawn uniformly, s")
  p.add_argument("--seconds-after", type=float, default=2.0, help="simulated time after the latest switch")
  p.add_argument("--set", nargs="+", default=[], metavar="SECTION.FIELD=VALUE",
                 help="override any DanceEnvConfig field of the evaluation envs (after noise off), e.g. "
                      "env.noise_level=1 env.tilt_limit_rad=1.0 (section: env)")
  args = p.parse_args(argv)
  try:  # The policies' configs load later; names, values and the config's checks are tried on the defaults now.
    _env_overrides(args, _default_env_config())
  except ValueError as e:
    p.error(str(e))
  return args


def _default_env_config():
  from dfm_jax.learning.config import DanceEnvConfig  # pylint: disable=import-outside-toplevel
  return DanceEnvConfig()


def _env_overrides(args: argparse.Namespace, config):
  """`config` (a DanceEnvConfig) with the `--set env.*` assignments applied."""
  return overrides.apply_all({"env": config}, args.set)["env"]


# --- Metrics (pure NumPy; tests check them on known signals).
def derivative(x: np.ndarray, dt: float, axis: int = -2) -> np.ndarray:
  """Central differences (one-sided at the ends), as np.gradient."""
  return np.gradient(x, dt, axis=axis)


def window_metrics(qd: np.ndarray, dt: float, start: np.ndarray, length: int) -> dict[str, np.ndarray]:
  """Per pair [P]: peak and RMS |velocity| and |jerk| over steps [start, start + length) of qd [P, T, J].

  Jerk = d^2 qd / dt^2 (second derivative of velocity). Keys: '{velocity,jerk}_{peak,rms}_{head_pitch,head_yaw,
  head,all}'; 'head' pools pitch and yaw, 'all' pools the joints."""
  jerk = derivative(derivative(qd, dt, axis=1), dt, axis=1)
  steps = np.arange(qd.shape[1])[None, :]
  mask = (steps >= start[:, None]) & (steps < start[:, None] + length)  # [P, T]
  out = {}
  for name, x in (("velocity", qd), ("jerk", jerk)):
    for group, joints in (("head_pitch", [HEAD[0]]), ("head_yaw", [HEAD[1]]), ("head", list(HEAD)),
                          ("all", list(range(qd.shape[2])))):
      sel = np.abs(x[:, :, joints])  # [P, T, j]
      m = mask[:, :, None]
      out[f"{name}_peak_{group}"] = np.max(np.where(m, sel, 0.0), axis=(1, 2))
      out[f"{name}_rms_{group}"] = np.sqrt(np.sum(np.where(m, sel**2, 0.0), axis=(1, 2))
                                           / (m.sum(axis=(1, 2)) * len(joints)))
  return out


def draw_pairs(names, count: int, seed: int, switch_range, dt: float) -> list[tuple[int, int, int]]:
  """(a, b, switch step) with a != b."""
  rng = np.random.default_rng(seed)
  pairs = []
  for _ in range(count):
    a, b = rng.choice(len(names), size=2, replace=False)
    pairs.append((int(a), int(b), int(round(rng.uniform(*switch_range) / dt))))
  return pairs


def reference_sequences(model, table, pairs, num_steps: int, dt: float) -> dict[str, np.ndarray]:
  """Per condition [P, T + 1, ...] references for steps k = 0..T: latents (phase, f, a, b stacked [.., 4, c]),
  q* (decoded), and the raw q_ref (DeepMimic's) with its clip phase."""
  import jax.numpy as jnp  # pylint: disable=import-outside-toplevel
  from dfm_jax import representation as rep  # pylint: disable=import-outside-toplevel
  from dfm_jax.experiments import latent_blend  # pylint: disable=import-outside-toplevel
  from dfm_jax.representation.types import Latents  # pylint: disable=import-outside-toplevel
  n = table.num_frames
  loop = np.asarray(table.loop)
  fidx = lambda clip, t: np.where(loop[clip], np.mod(t, n), np.minimum(t, n - 1))
  k = np.arange(num_steps + 1)
  a = np.array([p[0] for p in pairs])[:, None]
  b = np.array([p[1] for p in pairs])[:, None]
  ks = np.array([p[2] for p in pairs])[:, None]
  fa, fb = fidx(a, k[None]), fidx(b, np.maximum(k[None] - ks, 0))
  after = k[None] >= ks  # [P, T+1]
  lat = {f: np.asarray(getattr(table, f)) for f in ("phase", "frequency", "amplitude", "offset")}
  lat_a = Latents(*(lat[f][a, fa] for f in lat))
  lat_b = Latents(*(lat[f][b, fb] for f in lat))
  alpha = np.where(after, np.asarray(latent_blend.ramp((k[None] - ks + 1) * dt)), 0.0)
  blended = latent_blend.blend(lat_a, lat_b, jnp.asarray(alpha, jnp.float32))
  hard = Latents(*(np.where(after[..., None], y, x) for x, y in zip(
      (lat_a.phase, lat_a.frequency, lat_a.amplitude, lat_a.offset),
      (lat_b.phase, lat_b.frequency, lat_b.amplitude, lat_b.offset))))
  out = {"alpha": alpha, "after": after}
  for name, latents in (("latent_interpolation", blended), ("hard_switch", hard)):
    flat = Latents(*(jnp.asarray(x, jnp.float32).reshape(-1, x.shape[-1]) for x in
                     (latents.phase, latents.frequency, latents.amplitude, latents.offset)))
    q_star = np.asarray(rep.reconstruct(model, flat)).reshape(len(pairs), num_steps + 1, 14)
    out[f"{name}/q_star"] = q_star
    out[f"{name}/latents"] = np.stack([np.asarray(x) for x in (latents.phase, latents.frequency,
                                                                latents.amplitude, latents.offset)], axis=2)
  q_ref = np.asarray(table.q_ref)
  frame = np.where(after, fb, fa)
  out["q_ref"] = np.where(after[..., None], q_ref[b, fb], q_ref[a, fa])
  out["frame"] = frame
  out["clip_phase"] = 2.0 * np.pi * frame / n
  out["q_ref_b"] = q_ref[b, fb]
  return out


def _latent_features(latents: np.ndarray) -> np.ndarray:
  """[.., 4, c] (phase, f, a, b stacked) -> the policy's reference features [.., 5c] (policy_io)."""
  return policy_io.latent_features(*(latents[..., i, :] for i in range(4))).astype(np.float32)


def mjx_rollouts(env, policy, q_target: np.ndarray, features: np.ndarray, clips_a: np.ndarray):
  """Closed loop in MJX with per-step references: (q, qd [P, T, 14], fallen [P, T]).

  At control step k (1..T) the policy sees the proprioception after step k-1 and the reference features of step
  k; the target is env.joint_targets(q_target_k, action), as in DanceEnv.step. Proprioception comes from the env's
  own `_observation` (its first policy_io.PROPRIO_SIZE entries), so the layout is the env's."""
  import jax  # pylint: disable=import-outside-toplevel
  import jax.numpy as jnp  # pylint: disable=import-outside-toplevel
  from mujoco import mjx  # pylint: disable=import-outside-toplevel
  cfg = env.config
  key = jax.random.PRNGKey(0)

  def one(clip, q_tgt, feats):
    state = env.reset_to(key, clip, 0, 0)
    info = state.info["dance"]
    obs = jnp.concatenate([state.obs[:policy_io.PROPRIO_SIZE], feats[1]])

    def body(carry, k):
      data, info, obs = carry
      action = policy(obs, key)[0]
      target = env.joint_targets(q_tgt[k], action)
      data = data.replace(ctrl=data.ctrl.at[env._act].set(target))  # pylint: disable=protected-access
      data = jax.lax.fori_loop(0, cfg.n_substeps, lambda _, d: mjx.step(env.mjx_model, d), data)
      info = info.replace(step=k, last_action=action)
      proprio = env._observation(data, info, key)[:policy_io.PROPRIO_SIZE]  # pylint: disable=protected-access
      nxt = jnp.minimum(k + 1, feats.shape[0] - 1)
      gravity = env._gravity(data)  # pylint: disable=protected-access
      fallen = (env.fall_contact(data) | (jnp.arccos(jnp.clip(-gravity[2], -1.0, 1.0)) > cfg.tilt_limit_rad))
      q = data.qpos[env._qadr]  # pylint: disable=protected-access
      qd = data.qvel[env._dadr]  # pylint: disable=protected-access
      return (data, info, jnp.concatenate([proprio, feats[nxt]])), (q, qd, fallen)

    steps = jnp.arange(1, q_tgt.shape[0])
    _, (q, qd, fallen) = jax.lax.scan(body, (state.pipeline_state, info, obs), steps)
    return q, qd, fallen

  q, qd, fallen = jax.jit(jax.vmap(one))(jnp.asarray(clips_a), jnp.asarray(q_target, jnp.float32),
                                         jnp.asarray(features, jnp.float32))
  # Prepend step 0 (the reset state) so index k is control step k, like the references.
  q0 = np.asarray(env.table.q_ref)[clips_a, 0][:, None]
  qd0 = np.asarray(env.table.qvel_ref)[clips_a, 0][:, None]
  return (np.concatenate([q0, np.asarray(q)], 1), np.concatenate([qd0, np.asarray(qd)], 1),
          np.concatenate([np.zeros((len(clips_a), 1), bool), np.asarray(fallen)], 1))


def _load(args):
  """(pieces, deepmimic (params-free inference fn, env config) or None, note)."""
  from dfm_jax.experiments import pieces as pieces_lib  # pylint: disable=import-outside-toplevel
  from dfm_jax.motion import library  # pylint: disable=import-outside-toplevel
  names = ("head_bob", "side_sway", "bounce") if args.tiny else library.dance_names()
  pieces = pieces_lib.load_without_bundle(args.tiny, args.pae, args.policy, names)
  if args.tiny:
    from dfm_jax.experiments import untrained  # pylint: disable=import-outside-toplevel
    _, dm_policy = untrained.random_policy(policy_io.observation_size("deepmimic"), seed=1)
    return pieces, names, (dm_policy, pieces.env_config.replace(conditioning="deepmimic")), "tiny untrained"
  try:
    _, dm_policy, dm_cfg = pieces_lib.load_policy_params(args.deepmimic_policy, "deepmimic")
  except FileNotFoundError as e:
    if args.deepmimic_policy is not None:
      raise
    return pieces, names, None, f"deepmimic_hard_switch skipped: {e}"
  return pieces, names, (dm_policy, dm_cfg), ""


def main(argv=None) -> int:
  args = parse_args(argv)
  try:
    pieces, names, deepmimic, note = _load(args)
  except (FileNotFoundError, readers.FileFormatError) as e:
    print(f"error: {e}", file=sys.stderr)
    return 2
  from dfm_jax.learning.env import DanceEnv  # pylint: disable=import-outside-toplevel
  from dfm_jax.learning.reference import build_reference_table  # pylint: disable=import-outside-toplevel
  from dfm_jax.motion import library  # pylint: disable=import-outside-toplevel
  dt = robot.CTRL_DT
  num_steps = int(round((args.switch_range[1] + args.seconds_after) / dt))
  if num_steps >= 600:
    print(f"error: --switch-range/--seconds-after give {num_steps} steps; expected < 600 (6 s clips)",
          file=sys.stderr)
    return 2
  t0 = time.time()
  cfg = _env_overrides(args, pieces.env_config.replace(noise_level=0.0, episode_length=num_steps))
  dm_cfg = None if deepmimic is None else _env_overrides(
      args, deepmimic[1].replace(noise_level=0.0, episode_length=num_steps))
  atomic.write_json(args.out / "config.json", {
      "env": cfg.to_json(), "deepmimic_env": None if dm_cfg is None else dm_cfg.to_json(), "overrides": args.set,
      "pairs": args.pairs, "seed": args.seed, "switch_range_s": list(args.switch_range),
      "seconds_after": args.seconds_after, "window_s": WINDOW_S})
  table = build_reference_table([library.build_clip(n, 1.0, 6.0) for n in names], cfg, pieces.model)
  env = DanceEnv(cfg, table)
  pairs = draw_pairs(names, args.pairs, args.seed, args.switch_range, dt)
  refs = reference_sequences(pieces.model, table, pairs, num_steps, dt)
  clips_a = np.array([p[0] for p in pairs])
  start = np.array([p[2] for p in pairs])
  length = int(round(WINDOW_S / dt))
  blend_steps = int(round(0.5 / dt))

  results, reference_level = {}, {}
  dfm_conditions = ("latent_interpolation", "hard_switch")
  for name in dfm_conditions:
    qd_ref = derivative(refs[f"{name}/q_star"], dt, axis=1)
    reference_level[f"{name}_decoded"] = _mean(window_metrics(qd_ref, dt, start, length))
  # Both DFM conditions in one batch: one compiled rollout.
  stacked = mjx_rollouts(env, pieces.policy, np.concatenate([refs[f"{n}/q_star"] for n in dfm_conditions]),
                         np.concatenate([_latent_features(refs[f"{n}/latents"]) for n in dfm_conditions]),
                         np.concatenate([clips_a] * len(dfm_conditions)))
  for i, name in enumerate(dfm_conditions):
    results[name] = tuple(x[i * len(pairs):(i + 1) * len(pairs)] for x in stacked)
  reference_level["hard_switch_raw_q_ref"] = _mean(window_metrics(derivative(refs["q_ref"], dt, axis=1), dt, start,
                                                                  length))
  if deepmimic is not None:
    dm_env = DanceEnv(dm_cfg, table)
    dm_policy = deepmimic[0]
    feats = policy_io.deepmimic_features(refs["q_ref"], refs["frame"], table.num_frames)
    results["deepmimic_hard_switch"] = mjx_rollouts(dm_env, dm_policy, refs["q_ref"], feats, clips_a)

  metrics, rows = {}, []
  for name, (q, qd, fallen) in results.items():
    m = window_metrics(qd, dt, start, length)
    steps = np.arange(q.shape[1])[None]
    late = (steps >= start[:, None] + blend_steps) & ~np.maximum.accumulate(fallen, axis=1)
    err = np.abs(q - refs["q_ref_b"]).mean(-1)
    m["tracking_mae_after_switch"] = np.where(late.any(1), (err * late).sum(1) / np.maximum(late.sum(1), 1),
                                              np.nan)
    m["fell"] = fallen.any(1)
    metrics[name] = m
    for i, (a, b, ks) in enumerate(pairs):
      rows.append({"condition": name, "pair": i, "dance_a": names[a], "dance_b": names[b], "switch_s": ks * dt,
                   **{k: float(v[i]) for k, v in m.items()}})
  summary = _summary(metrics, reference_level, pairs, names, pieces, note, time.time() - t0)
  _plot_fig7(args.out, results, refs, pairs, names, dt)
  _write(args.out, summary, rows)
  print(json.dumps({"peak_head_velocity_rad_s": summary["peak_head_velocity"], "falls": summary["falls"]}, indent=1))
  return 0


def _mean(m: dict[str, np.ndarray]) -> dict[str, float]:
  return {k: float(np.nanmean(v)) for k, v in m.items()}


def _summary(metrics, reference_level, pairs, names, pieces, note, wall_s) -> dict:
  return {
      "peak_head_velocity": {k: float(np.mean(m["velocity_peak_head"])) for k, m in metrics.items()},
      "falls": {k: int(np.sum(m["fell"])) for k, m in metrics.items()},
      "physics": {k: _mean(m) for k, m in metrics.items()},
      "reference_level": reference_level,
      "units": "rad/s (velocity), rad/s^3 (jerk), rad (tracking); means over pairs of per-pair peak/RMS in the "
               f"window [t_s, t_s + {WINDOW_S} s)",
      "pairs": [{"a": names[a], "b": names[b], "switch_s": ks * robot.CTRL_DT} for a, b, ks in pairs],
      "num_pairs": len(pairs), "tiny_untrained": pieces.tiny, "note": note, "sources": pieces.sources,
      "wall_s": wall_s,
  }


def _plot_fig7(out: pathlib.Path, results, refs, pairs, names, dt) -> None:
  out.mkdir(parents=True, exist_ok=True)
  order = [c for c in ("deepmimic_hard_switch", "hard_switch", "latent_interpolation") if c in results]
  a, b, ks = pairs[0]
  fig, axes = plt.subplots(1, len(order), figsize=(5 * len(order), 3.5), sharey=True, squeeze=False)
  for ax, name in zip(axes[0], order):
    qd = results[name][1][0]
    t = np.arange(qd.shape[0]) * dt
    blend_end = ks * dt + (0.5 if name == "latent_interpolation" else 0.0)
    ax.axvspan(0, ks * dt, color="tab:blue", alpha=0.12, label=f"A: {names[a]}")
    if blend_end > ks * dt:
      ax.axvspan(ks * dt, blend_end, color="tab:purple", alpha=0.12, label="A -> B blend")
    ax.axvspan(blend_end, t[-1], color="tab:orange", alpha=0.12, label=f"B: {names[b]}")
    ax.plot(t, qd[:, HEAD[0]], label="HP")
    ax.plot(t, qd[:, HEAD[1]], label="HY")
    ax.set_title(name.replace("_", " "))
    ax.set_xlabel("time [s]")
  axes[0, 0].set_ylabel("head joint velocity [rad/s]")
  axes[0, -1].legend(fontsize=7, loc="upper right")
  fig.tight_layout()
  fig.savefig(out / "fig7_transition.png", dpi=120)
  plt.close(fig)


def _write(out: pathlib.Path, summary: dict, rows: list[dict]) -> None:
  atomic.write_csv(out / "per_pair.csv", rows)
  atomic.write_json(out / "summary.json", summary)


if __name__ == "__main__":
  sys.exit(main())
