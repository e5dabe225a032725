"""Transition experiment (DFM, Natural Transition, Fig. 7): random pairs of dances switched at random times.

    python -m dfm_jax.experiments.transitions --out runs/transitions            # committed PAE and policies
    python -m dfm_jax.experiments.transitions --out runs/tr-tiny --tiny --pairs 2 --seconds-after 0.6
    python -m dfm_jax.experiments.transitions --out runs/transitions-noisy --set env.noise_level=1
    python -m dfm_jax.experiments.transitions --out runs/tr-harder --harder --pairs 200 --policy A --policy B
    python -m dfm_jax.experiments.transitions --out runs/tr-mujoco --harder --sim2sim       # also in plain MuJoCo
    python -m dfm_jax.experiments.transitions --out runs/tr-mine --motions my_clips/ --pae DIR/dfm --policy P
    python -m dfm_jax.experiments.transitions --out runs/tr-h --robot mit_humanoid   # the humanoid's committed ones

`--robot` (default aibo) picks the robot and with it the timing, the library (aibo: 34 dances; mit_humanoid: 42
gaits), the committed PAE and policies and the joints measured (robot.json's `figures.transition`: aibo's head pitch
and yaw, as the paper's Fig. 7; the humanoid has no head, so its left hip pitch and knee, the joints that swing fastest
in its gaits); a --policy, --deepmimic-policy or --pae of another robot is refused.

With `--motions PATH...` the pairs are drawn from a motion set of your own (dfm_jax.motion.motion_set) instead of the
34 dances: clips of any length, each played from its start, a loop wrapping at its own length and a non-looping clip
holding its last frame; pass the PAE and policy trained on the set (`encode --motions ... --save-models DIR`,
`train_dance --motions ... --models-dir DIR`).

Each pair (A, B, t_s): A plays from its start; at t_s the command switches to B, which starts at its beginning.
Conditions, all run in MJX (batched over pairs, jitted, noise off):
- latent_interpolation: the DFM policy; both dances keep playing and the observed latents are
  blend(enc(A window), enc(B window), alpha) with alpha 0 -> 1 over 0.5 s (latent_blend.blend); q* decoded from them.
- hard_switch: the same DFM policy, the reference (latents and q*) jumps to B's at t_s.
- deepmimic_hard_switch (when a DeepMimic policy is available): the paper's baseline; its q_ref and clip phase jump.
Metrics in the transition window [t_s, t_s + 1 s): peak and RMS joint angular velocity and jerk of each measured
joint (aibo: head pitch, head yaw), of them pooled (aibo: 'head') and of all joints (jerk: second difference of the
measured joint velocity); falls; tracking error |q - q_ref_B| (rad) from t_s + 0.5 s to the end. The
reference-level comparison (no physics) gives the same velocity figures for the decoded blended reference, the
decoded hard-switched one and the raw hard-switched q_ref. Outputs: summary.json (robot, measured_joints,
peak_head_velocity (the humanoid: peak_left_leg_velocity), falls, ...), per_pair.csv, fig7_transition.png,
config.json (the robot, the evaluation env configs and the run's settings). The env configs are the policies' own
with noise off, no live reference and the episode length of the run; `--set env.FIELD=VALUE` changes them after
that (all policies' envs).

The harder benchmark (issue 40), `--harder [--pairs 200] [--policy DIR]...`: every reference built as the 100 Hz
runtime builds it (learning.live_reference: the played window of the speed-1 tracks, a fresh encoding each step,
the 0.5 s blend, q* decoded from it), in MJX:
- switches (`harder_scenarios`): every dance as source and target, the switch at a dance time of A stratified over
  A's whole cycle (after 1 s of A), each flagged `aperiodic` where A is then inside an aperiodic segment
  (`aperiodic_frames`: the 1 s of motion around the frame repeats nowhere within 0.3-4 s; the library tags only
  whole dances);
- tempo sweeps, per dance: a ramp 0.5 -> 1.5 -> 0.5 and steps 1.0, 1.5, 0.5, 1.0 over --tempo-seconds;
- starts (`settled_starts`): a switch scenario starts LEAD_S before its switch, in the state its policy reached itself
  dancing A from the beginning (a pre-roll per policy and source dance), not on A's reference pose placed mid-motion;
  a fall on the way counts as one before the switch (summary.json's settling_falls counts them per policy);
- conditions: latent_interpolation and hard_switch per DFM policy (prefixed `LABEL:` when several are given),
  deepmimic_hard_switch (q_ref the played pose, its clip phase from the dance time).
Metrics: falls (and, of them, those before the switch, in the source's lead-in), peak and RMS velocity and jerk of
the measured joints (switch: [t_s, t_s + 1 s); tempo: after
0.5 s), tracking MAE against the played (time-warped) pose from 0.5 s after the switch, or over the sweep after
0.5 s; per group (switch, switch_aperiodic, switch_periodic, tempo_ramp, tempo_step) in summary.json, per scenario
in per_scenario.csv, and fig7_aperiodic_switch.png (a switch inside an aperiodic segment where there is one).
With `--sim2sim [--bundle FILE]` the same scenarios also run through the exported NumPy controller
(`runtime.DanceController`, the first DFM policy's bundle) in plain MuJoCo, each from its MJX run's settled start
state, with the runtime's own IMU-filtered gravity: condition `mujoco:latent_interpolation`, the path a robot runs; plus
switch_<A>_to_<B>_mujoco.gif, the figure's switch in MuJoCo beside the q* it tracks.
"""

import argparse
import json
import os
import pathlib
import sys
import time

from dfm_jax import xla_flags  # before jax: XLA reads XLA_FLAGS once

# The CPU scheduler flag only: without it --harder's rollout of the humanoid's 88 scenarios never returns on a 2-core
# CPU (xla_flags); XLA_FLAGS set (if empty) keeps the GPU default off, so GPU runs keep the committed figures' matmuls.
os.environ.setdefault("XLA_FLAGS", "")
xla_flags.set_defaults()
import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from dfm_jax import atomic, motion, overrides, policy_io, readers, robots  # noqa: E402
from dfm_jax.experiments import cli  # noqa: E402

WINDOW_S = 1.0  # Transition window after the switch: the 0.5 s blend plus 0.5 s of settling (dfm_jax choice).
CLIP_S = 6.0  # The library clips of the reference table; a run must end inside them.
MUJOCO = "mujoco:latent_interpolation"  # --sim2sim's condition: the exported controller in plain MuJoCo.


def measured_indices(robot: str = robots.DEFAULT_ROBOT) -> tuple[int, ...]:
  """Indices of the measured joints (robot.json's figures.transition.joints) in the robot's joint order."""
  spec = robots.load_robot(robot)
  return tuple(spec.joint_index(j) for j in spec.figures.transition.joints)


def parse_args(argv=None) -> argparse.Namespace:
  p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
  cli.add_out(p, "transitions")
  p.add_argument("--robot", default=robots.DEFAULT_ROBOT, choices=sorted(motion.LIBRARIES),
                 help="robots/<name>/: the robot, its library, its committed PAE and policies, the joints measured")
  p.add_argument("--tiny", action="store_true", help="untrained tiny PAE + random policies (pipeline check only)")
  p.add_argument("--pae", type=pathlib.Path, default=None,
                 help="PAE model folder (default: the one the --policy was trained with, as its metadata records)")
  p.add_argument("--policy", type=pathlib.Path, action="append", default=None,
                 help="DFM policy folder (default: the robot's committed dfm); repeat it to compare policies "
                      "(--harder)")
  p.add_argument("--deepmimic-policy", type=pathlib.Path, default=None,
                 help="DeepMimic policy folder (default: the robot's committed deepmimic if present, else skipped)")
  p.add_argument("--pairs", type=int, default=None, help="switch pairs (default 32; --harder: 200)")
  p.add_argument("--seed", type=int, default=0)
  p.add_argument("--switch-range", type=float, nargs=2, default=(1.0, 2.5), help="t_s drawn uniformly, s")
  p.add_argument("--seconds-after", type=float, default=2.0, help="simulated time after the latest switch")
  p.add_argument("--harder", action="store_true",
                 help="the harder benchmark (issue 40): pairs over every dance as source and target, switch times "
                      "over the whole dance, tempo ramps and steps, through the runtime's live reference")
  p.add_argument("--tempo-seconds", type=float, default=TEMPO_S, help="length of the tempo sweeps (--harder), s")
  p.add_argument("--sim2sim", action="store_true",
                 help="--harder: the same scenarios also through the exported NumPy controller in plain MuJoCo "
                      "(condition mujoco:latent_interpolation), the path a robot runs")
  p.add_argument("--bundle", type=pathlib.Path, default=None,
                 help="--sim2sim: the controller bundle of the (first) DFM policy (default: the robot's committed)")
  p.add_argument("--set", nargs="+", default=[], metavar="SECTION.FIELD=VALUE",
                 help="override any DanceEnvConfig field of the evaluation envs (after noise off), e.g. "
                      "env.noise_level=1 env.tilt_limit_rad=1.0 (section: env)")
  cli.add_motion_set(p)
  args = p.parse_args(argv)
  if not args.motions and (args.csv_fps or args.extend):
    p.error("--csv-fps, --extend: only with --motions PATH...")
  if args.motions and (args.harder or args.tiny):
    p.error("--motions: with the plain switch benchmark only (--harder plays the library's tracks, --tiny synthetic "
            "dances)")
  if args.pairs is None:
    args.pairs = 200 if args.harder else 32
  if args.pairs < 1:
    p.error(f"--pairs: found {args.pairs}; expected >= 1")
  if args.policy and len(args.policy) > 1 and not args.harder:
    p.error("several --policy folders are compared by --harder only")
  if args.sim2sim and not args.harder:
    p.error("--sim2sim: with --harder only (the harder benchmark's scenarios run through the runtime)")
  if args.bundle is not None and (args.tiny or not args.sim2sim):
    p.error("--bundle: only with --sim2sim, without --tiny (the tiny pieces bring their own bundle)")
  if args.sim2sim and not args.tiny and args.bundle is None:
    from dfm_jax.inference import bundle as bundle_lib  # pylint: disable=import-outside-toplevel
    if not bundle_lib.committed_bundle(args.robot).exists():
      p.error(f"--sim2sim: robot '{args.robot}' has no committed bundle ({bundle_lib.committed_bundle(args.robot)});"
              f" export it with {bundle_lib.create_command(args.robot)}, or pass --bundle FILE.npz")
  if args.sim2sim and args.policy and not args.tiny and args.bundle is None:
    p.error("--sim2sim with --policy: pass --bundle, the controller exported from the first --policy "
            "(python -m dfm_jax.experiments.export_bundle --policy DIR --out FILE.npz)")
  spec = robots.load_robot(args.robot)
  if abs(spec.ctrl_dt * spec.motion_fps - 1.0) > 1e-9:  # The references advance one motion frame per control step.
    p.error(f"--robot {args.robot}: {spec.mjcf.parent / robots.ROBOT_FILE} has ctrl_dt {spec.ctrl_dt} s and "
            f"motion_fps {spec.motion_fps}; the transition experiment expects one motion frame per control step")
  from dfm_jax.experiments import pieces as pieces_lib  # pylint: disable=import-outside-toplevel
  problem = pieces_lib.robot_mismatch(args.robot, pae_dir=args.pae, policies=[
      ("--policy", f) for f in args.policy or []] + [("--deepmimic-policy", args.deepmimic_policy)])
  if problem:
    p.error(problem)
  try:  # The policies' configs load later; names, values and the config's checks are tried on the defaults now.
    _env_overrides(args, _default_env_config(args.robot))
  except ValueError as e:
    p.error(str(e))
  return args


def _default_env_config(robot: str = robots.DEFAULT_ROBOT):
  from dfm_jax.learning.config import DanceEnvConfig  # pylint: disable=import-outside-toplevel
  return DanceEnvConfig(robot=robot)


def _evaluation_config(config, num_steps: int):
  """A policy's env config for scripted evaluation: noise off, `num_steps` long, no live reference of its own (the
  experiment scripts every reference)."""
  return config.replace(noise_level=0.0, episode_length=num_steps, switch_rate_hz=0.0, tempo_change_rate_hz=0.0)


def _env_overrides(args: argparse.Namespace, config):
  """`config` (a DanceEnvConfig) with the `--set env.*` assignments applied."""
  return overrides.apply_all({"env": config}, args.set)["env"]


# --- Metrics (pure NumPy; tests check them on known signals).
def derivative(x: np.ndarray, dt: float, axis: int = -2) -> np.ndarray:
  """Central differences (one-sided at the ends), as np.gradient."""
  return np.gradient(x, dt, axis=axis)


def window_metrics(qd: np.ndarray, dt: float, start: np.ndarray, length: int,
                   robot: str = robots.DEFAULT_ROBOT) -> dict[str, np.ndarray]:
  """Per pair [P]: peak and RMS |velocity| and |jerk| over steps [start, start + length) of qd [P, T, J].

  Jerk = d^2 qd / dt^2 (second derivative of velocity). Keys: '{velocity,jerk}_{peak,rms}_{JOINT,GROUP,all}' for
  each measured joint of the robot (figures.transition) and their group (aibo: head_pitch, head_yaw, head), 'all'
  pooling the joints."""
  jerk = derivative(derivative(qd, dt, axis=1), dt, axis=1)
  steps = np.arange(qd.shape[1])[None, :]
  mask = (steps >= start[:, None]) & (steps < start[:, None] + length)  # [P, T]
  measured, idx = robots.load_robot(robot).figures.transition, list(measured_indices(robot))
  groups = [(j, [i]) for j, i in zip(measured.joints, idx)] + [(measured.group, idx), ("all", list(range(qd.shape[2])))]
  out = {}
  for name, x in (("velocity", qd), ("jerk", jerk)):
    for group, joints in groups:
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
  from dfm_jax.representation import latent_blend  # pylint: disable=import-outside-toplevel
  from dfm_jax.representation.types import Latents  # pylint: disable=import-outside-toplevel
  n = table.num_frames
  loop = np.asarray(table.loop)
  length = np.full(len(loop), n) if table.length is None else np.asarray(table.length)  # a motion set's own lengths
  fidx = lambda clip, t: np.where(loop[clip], np.mod(t, length[clip]), np.minimum(t, length[clip] - 1))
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
    q_star = np.asarray(rep.reconstruct(model, flat)).reshape(len(pairs), num_steps + 1, table.q_ref.shape[-1])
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


def mjx_rollouts(env, policy, q_target: np.ndarray, features: np.ndarray, clips_a: np.ndarray, start_pose=None,
                 latents=None):
  """Closed loop in MJX with per-step references: (q, qd [P, T + 1, J], fallen [P, T + 1]), index k control step k.

  Rollout p plays clip p of reference.scripted_table(q_target, features, latents) ([P, T + 1, ...]; latents, which
  a latent-conditioned policy's env needs, [P, T + 1, 4, c]) through env's DanceEnv.step: at control step k (1..T)
  the policy sees the proprioception after step k-1 and features[p, k], and the PD target is
  env.joint_targets(q_target[p, k], action). Each starts on frame 0 of env.table's clip `clips_a`, or where given
  on start_pose: joints (q0, qd0) [P, J] or whole MuJoCo states (qpos [P, nq], qvel [P, nv])."""
  from dfm_jax.learning import rollout as rollout_lib  # pylint: disable=import-outside-toplevel
  from dfm_jax.learning.reference import scripted_table  # pylint: disable=import-outside-toplevel
  if start_pose is None:
    start_pose = (np.asarray(env.table.q_ref)[clips_a, 0], np.asarray(env.table.qvel_ref)[clips_a, 0])
  first, steps = rollout_lib.rollout(env, policy, np.arange(len(q_target)), q_target.shape[1] - 1,
                                     start_pose=start_pose, record=rollout_lib.joints_and_done,
                                     table=scripted_table(q_target, features, latents))
  with_start = lambda key: np.concatenate([first[key][:, None], steps[key]], axis=1)
  return with_start("q"), with_start("qd"), with_start("done") > 0.5


def _load(args):
  """(pieces, deepmimic (policy, env config) or None, note)."""
  from dfm_jax.experiments import pieces as pieces_lib  # pylint: disable=import-outside-toplevel
  names = motion.figure_dances(args.robot, "few_dances") if args.tiny else motion.library_for(args.robot).dance_names()
  if args.motions:
    names = tuple(c.name for c in args.clips)
  policy = args.policy[0] if args.policy else None
  if args.sim2sim and not args.tiny:  # The tiny pieces come with their bundle.
    pieces = pieces_lib.load(False, args.pae, policy, args.bundle, names, args.robot)
  else:
    pieces = pieces_lib.load_without_bundle(args.tiny, args.pae, policy, names, args.robot)
  if args.tiny:
    from dfm_jax.experiments import untrained  # pylint: disable=import-outside-toplevel
    spec = robots.load_robot(args.robot)
    _, dm_policy = untrained.random_policy(policy_io.observation_size("deepmimic", spec=spec), seed=1,
                                           action_size=spec.num_joints)
    return pieces, names, (dm_policy, pieces.env_config.replace(conditioning="deepmimic")), "tiny untrained"
  try:
    _, dm_policy, dm_cfg = pieces_lib.load_policy_params(args.deepmimic_policy, "deepmimic", args.robot)
  except FileNotFoundError as e:
    if args.deepmimic_policy is not None:
      raise
    return pieces, names, None, f"deepmimic_hard_switch skipped: {e}"
  return pieces, names, (dm_policy, dm_cfg), ""


def main(argv=None) -> int:
  args = parse_args(argv)
  args.clips = cli.load_motion_set(args)  # None without --motions; a bad file ends here, naming file and field.
  if args.clips is not None and len(args.clips) < 2:
    cli.fail(f"--motions: found {len(args.clips)} clip; a switch needs two (add clips to the set)")
  try:
    pieces, names, deepmimic, note = _load(args)
  except (FileNotFoundError, readers.FileFormatError) as e:
    print(f"error: {e}", file=sys.stderr)
    return 2
  from dfm_jax.learning.env import DanceEnv  # pylint: disable=import-outside-toplevel
  from dfm_jax.learning.reference import build_reference_table  # pylint: disable=import-outside-toplevel
  if args.harder:
    try:
      policies = _dfm_policies(args, pieces)
    except FileNotFoundError as e:
      print(f"error: {e}", file=sys.stderr)
      return 2
    return harder_main(args, pieces, names, policies, deepmimic, note)
  dt = robots.load_robot(args.robot).ctrl_dt
  num_steps = int(round((args.switch_range[1] + args.seconds_after) / dt))
  if num_steps >= int(round(CLIP_S / dt)):
    print(f"error: --switch-range/--seconds-after give {num_steps} steps; expected < {int(round(CLIP_S / dt))} "
          f"({CLIP_S:g} s clips)", file=sys.stderr)
    return 2
  t0 = time.time()
  cfg = _env_overrides(args, _evaluation_config(pieces.env_config, num_steps))
  dm_cfg = None if deepmimic is None else _env_overrides(args, _evaluation_config(deepmimic[1], num_steps))
  atomic.write_json(args.out / "config.json", {
      "robot": args.robot, "env": cfg.to_json(), "deepmimic_env": None if dm_cfg is None else dm_cfg.to_json(),
      "overrides": args.set, "pairs": args.pairs, "seed": args.seed, "switch_range_s": list(args.switch_range),
      "seconds_after": args.seconds_after, "window_s": WINDOW_S,
      "motions": [str(m) for m in args.motions or []], "pae": str(args.pae or "committed"),
      "policy": str(args.policy[0] if args.policy else "committed")})
  clips = args.clips or [motion.library_for(args.robot).build_clip(n, 1.0, CLIP_S) for n in names]
  table = build_reference_table(clips, cfg, pieces.model)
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
    reference_level[f"{name}_decoded"] = _mean(window_metrics(qd_ref, dt, start, length, args.robot))
  # Both DFM conditions in one batch: one compiled rollout.
  stacked = mjx_rollouts(env, pieces.policy, np.concatenate([refs[f"{n}/q_star"] for n in dfm_conditions]),
                         np.concatenate([_latent_features(refs[f"{n}/latents"]) for n in dfm_conditions]),
                         np.concatenate([clips_a] * len(dfm_conditions)),
                         latents=np.concatenate([refs[f"{n}/latents"] for n in dfm_conditions]))
  for i, name in enumerate(dfm_conditions):
    results[name] = tuple(x[i * len(pairs):(i + 1) * len(pairs)] for x in stacked)
  reference_level["hard_switch_raw_q_ref"] = _mean(window_metrics(derivative(refs["q_ref"], dt, axis=1), dt, start,
                                                                  length, args.robot))
  if deepmimic is not None:
    dm_env = DanceEnv(dm_cfg, table)
    dm_policy = deepmimic[0]
    feats = policy_io.deepmimic_features(refs["q_ref"], refs["frame"], table.num_frames)
    results["deepmimic_hard_switch"] = mjx_rollouts(dm_env, dm_policy, refs["q_ref"], feats, clips_a)

  metrics, rows = {}, []
  for name, (q, qd, fallen) in results.items():
    m = window_metrics(qd, dt, start, length, args.robot)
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
  summary = _summary(metrics, reference_level, pairs, names, pieces, note, time.time() - t0, dt, args.robot)
  _plot_fig7(args.out, results, pairs, names, dt, args.robot)
  _write(args.out, summary, rows)
  peak = f"peak_{robots.load_robot(args.robot).figures.transition.group}_velocity"
  print(json.dumps({"robot": args.robot, "measured_joints": summary["measured_joints"], f"{peak}_rad_s": summary[peak],
                    "falls": summary["falls"]}, indent=1))
  return 0


def _mean(m: dict[str, np.ndarray]) -> dict[str, float]:
  return {k: float(np.nanmean(v)) for k, v in m.items()}


def _summary(metrics, reference_level, pairs, names, pieces, note, wall_s, dt, robot) -> dict:
  measured = robots.load_robot(robot).figures.transition
  group = measured.group
  return {
      "robot": robot, "measured_joints": list(measured.joints),
      f"peak_{group}_velocity": {k: float(np.mean(m[f"velocity_peak_{group}"])) for k, m in metrics.items()},
      "falls": {k: int(np.sum(m["fell"])) for k, m in metrics.items()},
      "physics": {k: _mean(m) for k, m in metrics.items()},
      "reference_level": reference_level,
      "units": "rad/s (velocity), rad/s^3 (jerk), rad (tracking); means over pairs of per-pair peak/RMS in the "
               f"window [t_s, t_s + {WINDOW_S} s)",
      "pairs": [{"a": names[a], "b": names[b], "switch_s": ks * dt} for a, b, ks in pairs],
      "num_pairs": len(pairs), "tiny_untrained": pieces.tiny, "note": note, "sources": pieces.sources,
      "wall_s": wall_s,
  }


_FIG7_ORDER = ("deepmimic_hard_switch", "hard_switch", "latent_interpolation", MUJOCO)


def _plot_fig7(out: pathlib.Path, results, pairs, names, dt, robot: str = robots.DEFAULT_ROBOT, index: int = 0,
               filename: str = "fig7_transition.png") -> None:
  """Velocities of the measured joints (aibo: the head's) of pair `index` under each condition (the paper's
  Fig. 7)."""
  out.mkdir(parents=True, exist_ok=True)
  measured = robots.load_robot(robot).figures.transition
  order = [c for c in _FIG7_ORDER if c in results]
  a, b, ks = pairs[index]
  fig, axes = plt.subplots(1, len(order), figsize=(5 * len(order), 3.5), sharey=True, squeeze=False)
  for ax, name in zip(axes[0], order):
    qd = results[name][1][index]
    t = np.arange(qd.shape[0]) * dt
    blend_end = ks * dt + (latent_blend_s() if name.endswith("latent_interpolation") else 0.0)
    ax.axvspan(0, ks * dt, color="tab:blue", alpha=0.12, label=f"A: {names[a]}")
    if blend_end > ks * dt:
      ax.axvspan(ks * dt, blend_end, color="tab:purple", alpha=0.12, label="A -> B blend")
    ax.axvspan(blend_end, t[-1], color="tab:orange", alpha=0.12, label=f"B: {names[b]}")
    for j, label in zip(measured_indices(robot), measured.labels):
      ax.plot(t, qd[:, j], label=label)
    ax.set_title(name.replace("_", " ").replace(":", ": "))
    ax.set_xlabel("time [s]")
  axes[0, 0].set_ylabel(f"{measured.group.replace('_', ' ')} joint velocity [rad/s]")
  for ax in axes[0]:  # A legend on every panel: each condition's shading differs.
    ax.legend(fontsize=7, loc="upper right")
  fig.tight_layout()
  fig.savefig(out / filename, dpi=120)
  plt.close(fig)


def _write(out: pathlib.Path, summary: dict, rows: list[dict]) -> None:
  atomic.write_csv(out / "per_pair.csv", rows)
  atomic.write_json(out / "summary.json", summary)



# --- The harder benchmark (--harder, issue 40): references built as the runtime builds them (live_reference).
LEAD_S = 1.0  # The source dance plays this long before its switch.
TEMPO_S = 4.0  # Tempo sweeps: a ramp 0.5 -> 1.5 -> 0.5 and steps 1.0, 1.5, 0.5, 1.0 (a quarter each) over this long.
TEMPO_SETTLE_S = 0.5  # Tracking under tempo change is measured after the start's first half second.
# Aperiodic segments (the library tags whole dances, not segments; `aperiodic_frames` defines them from the data).
APERIODIC_HALF_WINDOW_S = 0.5
APERIODIC_LAGS_S = (0.3, 4.0)
APERIODIC_FLOOR_RAD = 0.05
APERIODIC_THRESHOLD = 0.5


def aperiodic_frames(qpos: np.ndarray, loop: bool, fps: float = robots.load_robot().motion_fps) -> np.ndarray:
  """[T] bool: frames inside an aperiodic segment, where the motion around them repeats nowhere nearby.

  Score e(t) = min over lags L (APERIODIC_LAGS_S, either way; looping tracks wrap, others may not run off their
  ends) of the mean squared joint difference between the 1 s of motion around t and the same stretch L later,
  divided by the stretch's own variance (at least APERIODIC_FLOOR_RAD^2, so that a hold compares by its absolute
  error); e = 0 for motion that recurs, ~2 for unrelated motion. Frames with e > APERIODIC_THRESHOLD are aperiodic:
  one-off accents, freezes and transitions of a longer phrase."""
  from scipy.ndimage import uniform_filter1d  # pylint: disable=import-outside-toplevel
  x = np.asarray(qpos, np.float64)
  n = len(x)
  size = 2 * int(round(APERIODIC_HALF_WINDOW_S * fps)) + 1
  mode = "wrap" if loop else "nearest"
  mean = uniform_filter1d(x, size, axis=0, mode=mode)
  var = np.mean(uniform_filter1d(x**2, size, axis=0, mode=mode) - mean**2, axis=1)
  lo, hi = (int(round(v * fps)) for v in APERIODIC_LAGS_S)
  lags = np.concatenate([np.arange(lo, hi + 1), -np.arange(lo, hi + 1)])
  t = np.arange(n)
  best = np.full(n, np.inf)
  for lag in lags:
    other = np.mod(t + lag, n) if loop else np.clip(t + lag, 0, n - 1)
    diff = uniform_filter1d(np.mean((x - x[other]) ** 2, axis=1), size, mode=mode)
    if not loop:
      half = size // 2
      diff = np.where((t + lag - half >= 0) & (t + lag + half <= n - 1) & (t - half >= 0) & (t + half <= n - 1),
                      diff, np.inf)
    best = np.minimum(best, diff)
  return best / np.maximum(var, APERIODIC_FLOOR_RAD**2) > APERIODIC_THRESHOLD


def harder_scenarios(tracks, count: int, seed: int, num_steps: int, dt: float,
                     fps: float = robots.load_robot().motion_fps) -> list[dict]:
  """`count` switches over every dance as source and target, then two tempo sweeps per dance (tracks at `fps`).

  Switch i: A = i mod D, B = A + 1 + (i // D) mod (D - 1) (mod D); the switch lands at A's dance time u, stratified
  over A's cycle (the i // D-th of ceil(count / D) strata, jittered), after LEAD_S of A at speed 1; B starts at its
  beginning, as the runtime's `play`. Each scenario: kind, a, b, tau0 (A's time at the start), switch step (-1:
  none), speeds [num_steps + 1] and aperiodic (A at u inside an aperiodic segment, `aperiodic_frames`)."""
  rng = np.random.default_rng(seed)
  d = len(tracks)
  strata = -(-count // d)
  lead = int(round(LEAD_S / dt))
  masks = [aperiodic_frames(t.qpos, t.loop, fps) for t in tracks]
  out = []
  for i in range(count):
    a = i % d
    b = (a + 1 + (i // d) % max(d - 1, 1)) % d
    cycle = len(tracks[a].qpos) / fps
    first = 0.0 if tracks[a].loop else LEAD_S  # A non-looping track holds frame 0 before its start.
    u = first + (i // d + rng.uniform()) / strata * (cycle - first)
    frame = int(u * fps) % len(tracks[a].qpos)
    out.append({"kind": "switch", "a": a, "b": b, "tau0": u - LEAD_S, "switch_step": lead, "switch_tau_a": u,
                "speeds": np.ones(num_steps + 1), "aperiodic": bool(masks[a][frame])})
  k = np.arange(num_steps + 1) / num_steps
  ramp = 0.5 + 2.0 * np.minimum(k, 1.0 - k)  # 0.5 -> 1.5 -> 0.5
  steps = np.array([1.0, 1.5, 0.5, 1.0])[np.minimum((k * 4).astype(int), 3)]
  for a in range(d):
    for kind, speeds in (("tempo_ramp", ramp), ("tempo_step", steps)):
      out.append({"kind": kind, "a": a, "b": a, "tau0": 0.0, "switch_step": -1, "switch_tau_a": float("nan"),
                  "speeds": speeds, "aperiodic": False})
  return out


def live_sequences(live, scenarios: list[dict], num_steps: int, dt: float, blend: bool) -> dict[str, np.ndarray]:
  """Per scenario [P, num_steps + 1, ...], index k = runtime step k (index 0 repeats 1): latents [.., 4, c], q*, the
  played pose (the time-warped reference), dance time tau and dance. The runtime's order: speed, then the switch
  (B from its beginning; blend False: the reference jumps to B), then the step's advance."""
  import jax  # pylint: disable=import-outside-toplevel
  import jax.numpy as jnp  # pylint: disable=import-outside-toplevel
  from dfm_jax.learning import live_reference as lr  # pylint: disable=import-outside-toplevel

  def record(st):
    lat = jnp.stack([st.latents.phase, st.latents.frequency, st.latents.amplitude, st.latents.offset])
    return lat, st.q_star, st.window[-1], st.tau, st.dance

  def one(a, b, tau0, ks, speeds):
    state = lr.start(live, a, tau0, speeds[1], dt)

    def body(state, k):
      state = state.replace(speed=speeds[k])
      switched = lr.switch(live, state, b, dt)
      switched = switched.replace(blending=switched.blending & blend)
      state = jax.tree.map(lambda x, y: jnp.where(k == ks, x, y), switched, state)
      state = lr.advance(live, state, dt)
      return state, record(state)

    _, seq = jax.lax.scan(body, state, jnp.arange(2, num_steps + 1))
    first = record(state)
    return jax.tree.map(lambda f, s: jnp.concatenate([f[None], f[None], s]), first, seq)

  arr = lambda key, dtype: jnp.asarray(np.array([s[key] for s in scenarios]), dtype)
  lat, q_star, played, tau, dance = jax.jit(jax.vmap(one))(arr("a", jnp.int32), arr("b", jnp.int32),
                                                           arr("tau0", jnp.float32), arr("switch_step", jnp.int32),
                                                           arr("speeds", jnp.float32))
  q0, qd0 = jax.vmap(lambda a, tau: lr.sample_pose(live, a, tau))(arr("a", jnp.int32), arr("tau0", jnp.float32))
  speed0 = arr("speeds", jnp.float32)[:, 1:2]
  return {"latents": np.asarray(lat), "q_star": np.asarray(q_star), "played": np.asarray(played),
          "tau": np.asarray(tau), "dance": np.asarray(dance), "q0": np.asarray(q0), "qd0": np.asarray(qd0 * speed0)}


def settling_steps(scen: list[dict], cycles: np.ndarray, dt: float) -> np.ndarray:
  """Per scenario, the control steps that its source dance A plays from its beginning to reach the scenario's start
  tau0 (mod A's cycle, `cycles` [dances] in s: a start before A's beginning is one cycle on); 0 for a tempo sweep,
  which starts at the beginning."""
  return np.array([int(round(np.mod(s["tau0"], cycles[s["a"]]) / dt)) if s["switch_step"] >= 0 else 0 for s in scen],
                  int)


def settled_starts(env, policy, live, scen: list[dict], reference_start: tuple[np.ndarray, np.ndarray], dt: float,
                   cycles: np.ndarray, reference) -> dict:
  """Where each scenario starts, as whole MuJoCo states: a switch from the state that `policy` reached itself dancing
  its source dance A from the beginning (the runtime's `play`, speed 1) to the scenario's start tau0 (mod A's cycle),
  rather than A's reference pose placed level on the floor mid-motion, a state no dancing robot is in (it made every
  policy fall in a few lead-ins); a tempo sweep, which starts at the beginning, from its `reference_start` (q0, qd0
  [P, J], live_sequences') placed as a reset places it. Returns {"qpos" [P, nq], "qvel" [P, nv], "preroll_fell" [P]:
  the policy fell on its way to the start}.
  `reference(seq)` -> (the q_target that the PD targets add the action to [D, T + 1, J], the observed reference
  features [D, T + 1, F], latents [D, T + 1, 4, c] or None) of a live_sequences output, as the policy's scenarios
  give them to mjx_rollouts (DFM: q* and the latents; DeepMimic: the played pose and its clip phase); `cycles`
  [dances] in s. The policy's last action starts at zero, as at any reset: its first step after the start differs
  from one that continued the pre-roll."""
  import jax  # pylint: disable=import-outside-toplevel
  from dfm_jax.learning import rollout as rollout_lib  # pylint: disable=import-outside-toplevel
  from dfm_jax.learning.reference import scripted_table  # pylint: disable=import-outside-toplevel
  switch = np.array([s["switch_step"] >= 0 for s in scen])
  k0 = settling_steps(scen, cycles, dt)
  dances = sorted({s["a"] for s, w in zip(scen, switch) if w})
  steps = max(int(k0.max()), 1)
  pre = [{"a": a, "b": a, "tau0": 0.0, "switch_step": -1, "speeds": np.ones(steps + 1)} for a in dances]
  seq = live_sequences(live, pre, steps, dt, blend=True)
  first, after = rollout_lib.rollout(env, policy, np.arange(len(pre)), steps, start_pose=(seq["q0"], seq["qd0"]),
                                     record=rollout_lib.state_and_done, table=scripted_table(*reference(seq)))
  path = {k: np.concatenate([first[k][:, None], after[k]], axis=1) for k in first}
  qpos, qvel = (np.array(x) for x in jax.jit(jax.vmap(env.placed_state))(*reference_start))
  fell = np.zeros(len(scen), bool)
  row = {a: i for i, a in enumerate(dances)}
  for i, s in enumerate(scen):
    if switch[i]:
      r = row[s["a"]]
      qpos[i], qvel[i] = path["qpos"][r, k0[i]], path["qvel"][r, k0[i]]
      fell[i] = bool((path["done"][r, :k0[i] + 1] > 0.5).any())
  return {"qpos": qpos, "qvel": qvel, "preroll_fell": fell}


def _dfm_policies(args, pieces) -> list[tuple[str, object, object]]:
  """(label, inference fn, env config) of each DFM policy: --policy in order (default: the committed one)."""
  from dfm_jax.experiments import pieces as pieces_lib  # pylint: disable=import-outside-toplevel
  folders = args.policy or [None]
  # A run's policy folder is RUN/policy: the run's name tells policies apart where the folder's would not.
  name = lambda f: pathlib.Path(f).resolve().parent.name if pathlib.Path(f).name == "policy" else pathlib.Path(f).name
  labels = [("dfm" if f is None or args.tiny else name(f)) for f in folders]
  out = [(labels[0], pieces.policy, pieces.env_config)]
  for label, folder in list(zip(labels, folders))[1:]:
    if args.tiny:
      break
    _, inference, env_config = pieces_lib.load_policy_params(folder, "dfm", args.robot)
    out.append((label, inference, env_config))
  return out


def _scenario_metrics(q, qd, fallen, scen, seqs, dt, num_steps, robot) -> dict[str, np.ndarray]:
  """Per scenario: window metrics from the switch (switches) or over the sweep after TEMPO_SETTLE_S (tempo), falls,
  and tracking MAE |q - played pose| (rad) from 0.5 s after the switch, or over the sweep after TEMPO_SETTLE_S."""
  ks = np.array([s["switch_step"] for s in scen])
  is_switch = ks >= 0
  settle = int(round(TEMPO_SETTLE_S / dt))
  start = np.where(is_switch, ks, settle)
  length = np.where(is_switch, int(round(WINDOW_S / dt)), num_steps + 1 - settle)
  m = {}
  for L in np.unique(length):
    sel = length == L
    part = window_metrics(qd[sel], dt, start[sel], int(L), robot)
    for key, v in part.items():
      m.setdefault(key, np.zeros(len(scen)))[sel] = v
  steps = np.arange(q.shape[1])[None]
  first = np.where(is_switch, ks + int(round(latent_blend_s() / dt)), settle)
  late = (steps >= first[:, None]) & ~np.maximum.accumulate(fallen, axis=1)
  err = np.abs(q - seqs["played"]).mean(-1)
  m["tracking_mae"] = np.where(late.any(1), (err * late).sum(1) / np.maximum(late.sum(1), 1), np.nan)
  m["fell"] = fallen.any(1)
  # A fall in the lead-in, before the command to switch, belongs to the source dance's start, not to the switch.
  m["fell_before_switch"] = (fallen & (steps < np.where(is_switch, ks, 0)[:, None])).any(1)
  return m


def latent_blend_s() -> float:
  from dfm_jax.representation import latent_blend  # pylint: disable=import-outside-toplevel
  return latent_blend.TRANSITION_S


def _harder_summary(metrics: dict, scen: list[dict], robot: str) -> dict:
  """Per condition and scenario group: falls (count; falls_before_switch of them in the source dance's lead-in, before
  the switch was commanded), means of peak/RMS velocity and jerk of the measured joints (aibo: the head) and of
  tracking MAE."""
  kinds = np.array([s["kind"] for s in scen])
  aperiodic = np.array([s["aperiodic"] for s in scen])
  groups = {"switch": kinds == "switch", "switch_aperiodic": (kinds == "switch") & aperiodic,
            "switch_periodic": (kinds == "switch") & ~aperiodic, "tempo_ramp": kinds == "tempo_ramp",
            "tempo_step": kinds == "tempo_step"}
  group = robots.load_robot(robot).figures.transition.group
  keys = (f"velocity_peak_{group}", f"velocity_rms_{group}", f"jerk_peak_{group}", f"jerk_rms_{group}",
          "velocity_peak_all", "jerk_rms_all", "tracking_mae")
  out = {}
  for cond, m in metrics.items():
    out[cond] = {}
    for group, sel in groups.items():
      sel = sel & m["valid"]
      if not sel.any():
        continue
      out[cond][group] = {"count": int(sel.sum()), "falls": int(m["fell"][sel].sum()),
                          "falls_before_switch": int(m["fell_before_switch"][sel].sum()),
                          **{k: float(np.nanmean(m[k][sel])) for k in keys}}
  return out


def harder_main(args, pieces, names, policies, deepmimic, note) -> int:
  """The harder benchmark: see `harder_scenarios`; writes summary.json, per_scenario.csv, config.json and
  fig7_aperiodic_switch.png (a switch inside an aperiodic segment where there is one); with --sim2sim also the
  MuJoCo condition and the figure switch's GIF."""
  from dfm_jax.inference import bundle as bundle_lib  # pylint: disable=import-outside-toplevel
  from dfm_jax.learning import live_reference  # pylint: disable=import-outside-toplevel
  from dfm_jax.learning.env import DanceEnv  # pylint: disable=import-outside-toplevel
  from dfm_jax.learning.reference import build_reference_table  # pylint: disable=import-outside-toplevel
  spec = robots.load_robot(args.robot)
  missing = [n for n in names if n not in pieces.bundle.dance_names] if args.sim2sim else []
  if missing:  # Before any rollout runs or any file is written.
    cli.fail(f"{pieces.sources.get('bundle', 'the bundle')}: lacks the dances {missing}; export it with all of them "
             f"(python -m dfm_jax.experiments.export_bundle{robots.robot_flag(args.robot)} --out FILE.npz) or run "
             "without --sim2sim")
  dt = spec.ctrl_dt
  num_steps = int(round(max(LEAD_S + args.seconds_after, args.tempo_seconds) / dt))
  t0 = time.time()
  tracks = bundle_lib.dance_tracks(names, args.robot)
  live = live_reference.from_tracks(pieces.model, tracks, args.robot)
  scen = harder_scenarios(tracks, args.pairs, args.seed, num_steps, dt, spec.motion_fps)
  configs = {label: _env_overrides(args, _evaluation_config(cfg, num_steps)) for label, _, cfg in policies}
  dm_cfg = None if deepmimic is None else _env_overrides(args, _evaluation_config(deepmimic[1], num_steps))
  atomic.write_json(args.out / "config.json", {
      "robot": args.robot, "harder": True, "envs": {k: v.to_json() for k, v in configs.items()},
      "deepmimic_env": None if dm_cfg is None else dm_cfg.to_json(), "overrides": args.set, "pairs": args.pairs,
      "seed": args.seed, "seconds_after": args.seconds_after, "tempo_seconds": args.tempo_seconds,
      "lead_s": LEAD_S, "start": "settled (settled_starts)", "window_s": WINDOW_S, "aperiodic": {
          "half_window_s": APERIODIC_HALF_WINDOW_S, "lags_s": list(APERIODIC_LAGS_S),
          "floor_rad": APERIODIC_FLOOR_RAD, "threshold": APERIODIC_THRESHOLD}})
  # The table only sizes the envs and gives DeepMimic's clip phase its period; every reference here is live.
  library = motion.library_for(args.robot)
  table = build_reference_table([library.build_clip(n, 1.0, CLIP_S) for n in names], configs[policies[0][0]],
                                pieces.model)
  switch_idx = np.array([i for i, s in enumerate(scen) if s["kind"] == "switch"])
  seq_blend = live_sequences(live, scen, num_steps, dt, blend=True)
  seq_hard = jax_tree_take(live_sequences(live, [scen[i] for i in switch_idx], num_steps, dt, blend=False))
  everything = np.ones(len(scen), bool)
  only_switch = np.isin(np.arange(len(scen)), switch_idx)
  clips0 = np.zeros(len(scen), int)
  results, valid, seqs_of, preroll_falls, starts_of = {}, {}, {}, {}, {}
  many = len(policies) > 1
  cycles = np.array([len(t.qpos) / spec.motion_fps for t in tracks])
  reference_start = (seq_blend["q0"], seq_blend["qd0"])
  for label, policy, _ in policies:
    env = DanceEnv(configs[label], table)
    prefix = f"{label}:" if many else ""
    print(f"MJX: {label}, settling: each source dance from its beginning to its switches' starts", flush=True)
    starts = settled_starts(env, policy, live, scen, reference_start, dt, cycles,
                            lambda seq: (seq["q_star"], _latent_features(seq["latents"]), seq["latents"]))
    starts_of[label] = starts
    preroll_falls[label] = int(starts["preroll_fell"].sum())
    # Both conditions in one batch: the blended reference for every scenario, the hard switch for the switches.
    q_tgt = np.concatenate([seq_blend["q_star"], seq_hard["q_star"]])
    latents = np.concatenate([seq_blend["latents"], seq_hard["latents"]])
    pose = tuple(np.concatenate([starts[k], starts[k][switch_idx]]) for k in ("qpos", "qvel"))
    print(f"MJX: {label}, {len(q_tgt)} rollouts x {num_steps} steps (latent interpolation and hard switch)",
          flush=True)
    stacked = mjx_rollouts(env, policy, q_tgt, _latent_features(latents), np.zeros(len(q_tgt), int), start_pose=pose,
                           latents=latents)
    stacked[2][:, 0] |= np.concatenate([starts["preroll_fell"], starts["preroll_fell"][switch_idx]])
    n = len(scen)
    results[f"{prefix}latent_interpolation"] = tuple(x[:n] for x in stacked)
    valid[f"{prefix}latent_interpolation"], seqs_of[f"{prefix}latent_interpolation"] = everything, seq_blend
    hard = tuple(_scatter(x[n:], switch_idx, n) for x in stacked)
    results[f"{prefix}hard_switch"] = hard
    valid[f"{prefix}hard_switch"] = only_switch
    seqs_of[f"{prefix}hard_switch"] = {k: _scatter(v, switch_idx, n) for k, v in seq_hard.items()}
  if deepmimic is not None:
    dm_env = DanceEnv(dm_cfg, table)
    # The clip phase DeepMimic trained with: the frame of the 6 s clip at the dance time.
    clip_phase = lambda seq: policy_io.deepmimic_features(
        seq["played"], np.mod(seq["tau"] * spec.motion_fps, table.num_frames), table.num_frames).astype(np.float32)
    print(f"MJX: deepmimic, settling ({time.time() - t0:.0f} s so far)", flush=True)
    dm_starts = settled_starts(dm_env, deepmimic[0], live, scen, reference_start, dt, cycles,
                               lambda seq: (seq["played"], clip_phase(seq), None))
    preroll_falls["deepmimic"] = int(dm_starts["preroll_fell"].sum())
    print(f"MJX: deepmimic, {len(scen)} rollouts x {num_steps} steps ({time.time() - t0:.0f} s so far)", flush=True)
    results["deepmimic_hard_switch"] = mjx_rollouts(dm_env, deepmimic[0], seq_blend["played"], clip_phase(seq_blend),
                                                    clips0, start_pose=(dm_starts["qpos"], dm_starts["qvel"]))
    results["deepmimic_hard_switch"][2][:, 0] |= dm_starts["preroll_fell"]
    valid["deepmimic_hard_switch"], seqs_of["deepmimic_hard_switch"] = everything, seq_blend
  if args.sim2sim:
    mujoco = _mujoco_scenarios(pieces, names, scen, num_steps, starts_of[policies[0][0]], configs[policies[0][0]])
    results[MUJOCO], (mujoco_qpos, held) = mujoco[:3], mujoco[3:]
    valid[MUJOCO], seqs_of[MUJOCO] = everything, seq_blend
  metrics, rows = {}, []
  for cond, (q, qd, fallen) in results.items():
    m = _scenario_metrics(q, qd, fallen, scen, seqs_of[cond], dt, num_steps, args.robot)
    m["valid"] = valid[cond]
    metrics[cond] = m
    for i, s in enumerate(scen):
      if valid[cond][i]:
        rows.append({"condition": cond, "scenario": i, "kind": s["kind"], "dance_a": names[s["a"]],
                     "dance_b": names[s["b"]], "switch_tau_a_s": s["switch_tau_a"], "aperiodic": s["aperiodic"],
                     **{k: float(v[i]) for k, v in m.items() if k != "valid"}})
  aperiodic_switches = [i for i in switch_idx if scen[i]["aperiodic"]]
  shown = int(aperiodic_switches[0] if aperiodic_switches else switch_idx[0])
  summary = {
      "benchmark": "harder", "robot": args.robot,
      "measured_joints": list(robots.load_robot(args.robot).figures.transition.joints),
      "groups": _harder_summary(metrics, scen, args.robot),
      "num_switches": int(len(switch_idx)), "num_aperiodic_switches": len(aperiodic_switches),
      "num_tempo_sweeps": int(len(scen) - len(switch_idx)), "dances": list(names),
      "aperiodic_share_by_tag": _aperiodic_share(tracks, args.robot),
      "units": "rad/s (velocity), rad/s^3 (jerk), rad (tracking MAE against the played, time-warped pose); means "
               f"over scenarios; switch windows [t_s, t_s + {WINDOW_S} s), tempo sweeps after {TEMPO_SETTLE_S} s",
      "settling_falls": preroll_falls,  # per policy: switch scenarios whose start it fell on its way to
      "figure_scenario": shown, "tiny_untrained": pieces.tiny, "note": note, "sources": pieces.sources,
      "wall_s": time.time() - t0,
  }
  if args.sim2sim:  # Steps the exported controller held a safe pose on a fault (none: it danced throughout).
    summary["mujoco_controller_held"] = {"steps": int(held.sum()), "scenarios": int((held > 0).sum())}
  pairs = [(s["a"], s["b"], s["switch_step"]) for s in scen]
  first = f"{policies[0][0]}:" if many else ""
  shown_results = {k[len(first):] if k.startswith(first) else k: v for k, v in results.items()
                   if k.startswith(first) or k in ("deepmimic_hard_switch", MUJOCO)}
  _plot_fig7(args.out, shown_results, pairs, names, dt, args.robot, index=shown, filename="fig7_aperiodic_switch.png")
  atomic.write_csv(args.out / "per_scenario.csv", rows)
  atomic.write_json(args.out / "summary.json", summary)
  if args.sim2sim:  # After the figures are safe on disk: rendering is the step most likely to fail.
    summary.update(_switch_gif(args.out, mujoco_qpos[shown], seq_blend["q_star"][shown], names[scen[shown]["a"]],
                               names[scen[shown]["b"]], args.robot, scen[shown]["switch_step"], dt))
    atomic.write_json(args.out / "summary.json", summary)
  group = robots.load_robot(args.robot).figures.transition.group
  shown_keys = {"falls": "falls", "falls_before_switch": "falls_before_switch",
                f"velocity_peak_{group}": f"peak_{group}_velocity_rad_s",
                "tracking_mae": "tracking_mae_rad"}
  print(json.dumps({"robot": args.robot, "measured_joints": summary["measured_joints"],
                    **{c: {g: {label: v[k] for k, label in shown_keys.items()} for g, v in gs.items()}
                       for c, gs in summary["groups"].items()}}, indent=1))
  return 0


def _mujoco_scenarios(pieces, names, scen, num_steps, starts, env_config):
  """(q, qd, fallen, qpos, held) of the exported controller (the first DFM policy's bundle) over the scenarios in
  plain MuJoCo (`sim2sim.scenario_rollouts`), started from the MJX runs' start states (`settled_starts`; a scenario
  whose MJX settling fell counts as fallen from its start); the MJX side's tilt limit and scene."""
  from dfm_jax.experiments import sim2sim  # pylint: disable=import-outside-toplevel
  t0 = time.time()
  print(f"MuJoCo: {len(scen)} scenarios x {num_steps} steps through the exported controller", flush=True)
  out = sim2sim.scenario_rollouts(pieces.bundle, env_config.scene_xml, names, scen, num_steps, starts["qpos"],
                                  starts["qvel"], env_config.tilt_limit_rad)
  out[2][:, 0] |= starts["preroll_fell"]
  print(f"MuJoCo: done in {time.time() - t0:.0f} s", flush=True)
  return out


def _switch_gif(out: pathlib.Path, qpos: np.ndarray, q_star: np.ndarray, a: str, b: str, robot: str, switch_step: int,
                dt: float, fps: float = 12.5, size: tuple[int, int] = (160, 120)) -> dict:
  """{"gif": path} of the figure's switch in MuJoCo beside the reference it tracks (q* of the blended latents), from
  0.5 s before the switch to 2 s after it, or {"gif_skipped": the one line with the fix} where no GL library is
  installed."""
  from dfm_jax import viz  # pylint: disable=import-outside-toplevel
  try:
    viz.gl.ensure_headless()
  except viz.gl.RenderUnavailable as e:
    print(f"GIF skipped: {e}")
    return {"gif_skipped": str(e)}
  shown = slice(max(switch_step - int(round(0.5 / dt)), 0), switch_step + int(round(2.0 / dt)))
  frames = viz.render_rollout(qpos[shown], q_star[shown], fps=fps, size=size, source_fps=1.0 / dt, robot_name=robot,
                              labels=("MuJoCo, exported controller", f"q*: {a} -> {b}"))
  path = viz.write_gif(frames, out / f"switch_{a}_to_{b}_mujoco.gif", fps=fps)
  print(f"GIF: {path}")
  return {"gif": str(path)}


def jax_tree_take(tree: dict) -> dict:
  return {k: np.asarray(v) for k, v in tree.items()}


def _scatter(x: np.ndarray, idx: np.ndarray, n: int) -> np.ndarray:
  """[n, ...] with x's rows at idx and zeros elsewhere (conditions that run on a subset of the scenarios)."""
  out = np.zeros((n,) + x.shape[1:], x.dtype)
  out[idx] = x
  return out


def _aperiodic_share(tracks, robot: str = robots.DEFAULT_ROBOT) -> dict[str, float]:
  """Share of frames inside aperiodic segments per library tag (periodic / mixed / aperiodic): the definition's
  sanity check. Only aibo's dances carry tags; the humanoid's generated gaits repeat stride by stride, so they count
  as periodic."""
  library, fps = motion.library_for(robot), robots.load_robot(robot).motion_fps
  tag = (lambda name: library.get(name).tag) if robot == robots.DEFAULT_ROBOT else (lambda name: "periodic")
  shares: dict[str, list[float]] = {}
  for t in tracks:
    shares.setdefault(tag(t.name), []).append(float(aperiodic_frames(t.qpos, t.loop, fps).mean()))
  return {tag: float(np.mean(v)) for tag, v in sorted(shares.items())}

if __name__ == "__main__":
  sys.exit(main())
