"""Evaluation of a curriculum policy (issue #5; the paper's Figs. 8-10 in simulation): a sweep of constant commands
while dancing, each clip from frame 0 for the whole clip with noise off, against an imitation-only policy on the
same clips.

- Locomotion: `yaw_rate_rmse` (rad/s) between commanded and trunk yaw rate, after 1 s of settling;
  `imitation_mae_rad` over all the robot's joints (turning needs the legs, so none is exempt; per group in
  `by_group`).
- Gaze (robots with head joints): `head_angle_rmse_rad` between commanded and achieved head pitch/yaw in the heading
  frame (what the reward sees); `imitation_mae_rad` over the other joints (the head is commanded).
The imitation-only policy's figures under the same commands say how much of the tracking the curriculum learned.
Figures: a command schedule on the robot's figure dance (robot.json's `figures.dance`; aibo: a rear-leg lift; Fig. 8 /
Fig. 10 style) and commanded-vs-achieved sweeps; per-group MAE over its `figures.joint_groups`.
"""

import pathlib
from typing import Any

import numpy as np

from dfm_jax import atomic, motion, robots
from dfm_jax.learning import env as env_lib
from dfm_jax.learning import policy as policy_lib
from dfm_jax.learning import reference
from dfm_jax.learning import rollout as rollout_lib

SETTLE_S = 1.0


def sweep_commands(task: str, env_cfg: Any) -> np.ndarray:
  """[K, 3] constant commands (yaw rate, head pitch, head yaw) inside the training ranges."""
  if task == "locomotion":
    m = env_cfg.yaw_rate_cmd_max
    return np.array([[f * m, 0.0, 0.0] for f in (-1.0, -0.5, 0.0, 0.5, 1.0)], np.float32)
  pitches = [p for p in (-0.5, 0.0, 0.3) if env_cfg.head_pitch_cmd_min <= p <= env_cfg.head_pitch_cmd_max]
  yaws = (-0.8 * env_cfg.head_yaw_cmd_max, 0.0, 0.8 * env_cfg.head_yaw_cmd_max)
  return np.array([[0.0, p, y] for p in pitches for y in yaws], np.float32)


def schedule(task: str, num_steps: int) -> np.ndarray:
  """[T, 3] piecewise-constant command for the figure: locomotion 0, +0.5, -0.5, 0 rad/s; gaze pitch 0.0, 0.3,
  -0.5 rad with yaw 0 (the paper's Fig. 9/10 commands)."""
  levels = ([[0, 0, 0], [0.5, 0, 0], [-0.5, 0, 0], [0, 0, 0]] if task == "locomotion"
            else [[0, 0.0, 0], [0, 0.3, 0], [0, -0.5, 0]])
  seg = -(-num_steps // len(levels))
  return np.repeat(np.asarray(levels, np.float32), seg, axis=0)[:num_steps]


def _eval_clips(clips: list, num: int | None, plot_dance: str) -> list[int]:
  """Indices: the plot dance at every speed first, then clips spread over the rest; all for tiny runs."""
  num = num or 10
  first = [i for i, c in enumerate(clips) if c.name == plot_dance]
  rest = [i for i in range(len(clips)) if i not in first]
  spread = [rest[int(j)] for j in np.linspace(0, len(rest) - 1, max(num - len(first), 0))] if rest else []
  return (first + list(dict.fromkeys(spread)))[:num] if len(clips) > num else list(range(len(clips)))


def rollout(folder: pathlib.Path, clips: list, model, rep, clip_idx: np.ndarray, commands: np.ndarray) -> dict:
  """Deterministic rollouts of policy `folder`: env b plays clip clip_idx[b] from frame 0 under commands[b] [T, 3].

  Returns q [B, T+1, J], qpos [B, T+1, 7 + J] (trunk and joints, for videos), yaw_rate [B, T], head [B, T, 2]
  (heading frame) and fell [B]."""
  policy, env_cfg, _ = policy_lib.load_policy(folder)
  num_steps = commands.shape[1]
  env_cfg = env_cfg.replace(noise_level=0.0, episode_length=num_steps, command_resample_mean_s=float("inf"))
  table = reference.build_reference_table(clips, env_cfg, model=model, rep=rep)
  env = env_lib.DanceEnv(env_cfg, table)
  first, steps = rollout_lib.rollout(env, policy, clip_idx, num_steps, commands=commands, record=_record)
  qpos = np.concatenate([first["qpos"][:, None], steps["qpos"]], axis=1)
  return {"q": qpos[..., 7:], "qpos": qpos, "yaw_rate": steps["yaw_rate"], "head": steps["head"],
          "fell": steps["done"].any(axis=1), "task": env_cfg.task}


def _record(env: env_lib.DanceEnv, state) -> dict[str, Any]:
  """qpos, the trunk's yaw rate, the head's orientation in the heading frame and done of a state."""
  data = state.pipeline_state
  return {"qpos": data.qpos, "yaw_rate": env.yaw_rate(data), "head": env.head_orientation(data), "done": state.done}


def _metrics(task: str, r: dict, q_ref: np.ndarray, commands: np.ndarray, settle: int,
             spec: robots.RobotSpec) -> dict[str, Any]:
  if task == "locomotion":
    err = r["yaw_rate"][:, settle:] - commands[:, settle:, 0]
  else:
    err = r["head"][:, settle:] - commands[:, settle:, 1:]
  mae = np.abs(q_ref - r["q"])  # [B, T+1, J]
  head = {spec.joint_index(n) for n in spec.head_joints} if task == "gaze" else set()
  joints = [j for j in range(spec.num_joints) if j not in head]
  groups = {g: [spec.joint_index(n) for n in names] for g, names in spec.figures.joint_groups}
  return {"tracking_rmse": float(np.sqrt(np.mean(np.square(err)))),
          "imitation_mae_rad": float(mae[..., joints].mean()),
          "by_group": {g: float(mae[..., j].mean()) for g, j in groups.items()},
          "falls": int(r["fell"].sum())}


def evaluate(task: str, policy: pathlib.Path, baseline: pathlib.Path | None, out: pathlib.Path,
             num_clips: int | None = None, inputs: tuple | None = None, gif_seconds: float = 4.0,
             gif_size: tuple[int, int] = (240, 180)) -> dict[str, Any]:
  """Sweep + schedule rollouts of `policy` and the imitation-only `baseline`; writes sweep.csv, figures, a GIF of the
  policy under the command schedule beside its reference (`gif_seconds` 0: none) and returns the headline metrics
  (also in out/metrics.json). `inputs` = (clips, PAE model, representation API) the policies were trained on; by
  default rebuilt from the policy's metadata (library clips, committed PAE)."""
  from dfm_jax.experiments import curriculum  # pylint: disable=import-outside-toplevel
  out.mkdir(parents=True, exist_ok=True)
  _, cur_cfg, meta = policy_lib.load_policy(policy)
  if cur_cfg.task != task:
    raise ValueError(f"{policy}: a '{cur_cfg.task}' policy (dance_env_config.json task); expected a {task} policy")
  clips, model, rep = inputs or curriculum.inputs_for(meta, cur_cfg.conditioning, robot=cur_cfg.robot)[:3]
  spec = cur_cfg.spec
  num_steps = clips[0].qpos.shape[0] - 1
  settle = min(int(SETTLE_S / cur_cfg.ctrl_dt), num_steps // 2)
  cmds = sweep_commands(task, cur_cfg)
  plot_dance = motion.figure_dance(spec)
  chosen = _eval_clips(clips, num_clips, plot_dance)
  plot_clip = next((i for i in chosen if clips[i].name == plot_dance and clips[i].speed == 1.0), chosen[0])
  clip_idx = np.array([i for i in chosen for _ in cmds] + [plot_clip])
  commands = np.concatenate([np.repeat(np.tile(cmds, (len(chosen), 1))[:, None], num_steps, axis=1),
                             schedule(task, num_steps)[None]], axis=0)
  q_ref = np.stack([clips[i].qpos for i in clip_idx])
  sweep = slice(0, len(clip_idx) - 1)
  results, metrics = {}, {}
  for name, folder in (("curriculum", policy), ("imitation_only", baseline)):
    if folder is None or not (pathlib.Path(folder) / policy_lib.META_FILE).exists():
      continue
    r = rollout(folder, clips, model, rep, clip_idx, commands)
    results[name] = r
    metrics[name] = _metrics(task, {k: v[sweep] for k, v in r.items() if k not in ("task", "qpos")}, q_ref[sweep],
                             commands[sweep], settle, spec)
  rows = []
  for k, (i, cmd) in enumerate(zip(clip_idx[sweep], commands[sweep, 0])):
    for name, r in results.items():
      achieved = (r["yaw_rate"][k, settle:].mean(), 0.0, 0.0) if task == "locomotion" else (
          0.0, *r["head"][k, settle:].mean(axis=0))
      rows.append({"policy": name, "clip": f"{clips[i].name}@{clips[i].speed:g}", "cmd_yaw_rate": float(cmd[0]),
                   "cmd_head_pitch": float(cmd[1]), "cmd_head_yaw": float(cmd[2]),
                   "achieved_yaw_rate": float(achieved[0]), "achieved_head_pitch": float(achieved[1]),
                   "achieved_head_yaw": float(achieved[2]),
                   "imitation_mae_rad": float(np.abs(q_ref[k] - r["q"][k]).mean()), "fell": bool(r["fell"][k])})
  atomic.write_csv(out / "sweep.csv", rows)
  key = curriculum.SUMMARY_KEY[task]
  headline = {key: metrics["curriculum"]["tracking_rmse"], "imitation_mae_rad": metrics["curriculum"][
      "imitation_mae_rad"], "policies": metrics, "num_clips": len(chosen), "commands": cmds.tolist(),
      "settle_s": settle * cur_cfg.ctrl_dt}
  atomic.write_json(out / "metrics.json", headline)
  _plot(task, out, results, rows, commands[-1], q_ref[-1], cur_cfg.ctrl_dt,
        f"{clips[plot_clip].name}@{clips[plot_clip].speed:g}", spec)
  if gif_seconds > 0:
    headline.update(_video(task, out, results["curriculum"]["qpos"][-1], q_ref[-1], clips[plot_clip].name,
                           cur_cfg.ctrl_dt, gif_seconds, gif_size, spec.name))
    atomic.write_json(out / "metrics.json", headline)
  for name, m in metrics.items():
    unit = "rad/s" if task == "locomotion" else "rad"  # yaw rate, or head angle (SUMMARY_KEY).
    print(f"{name:>15}: {key} {m['tracking_rmse']:.3f} {unit}, imitation MAE {m['imitation_mae_rad']:.4f} rad, "
          f"falls {m['falls']}")
  return headline


def _video(task, out, qpos, q_ref, dance, dt, seconds, size, robot_name) -> dict[str, Any]:
  """{'gif': path} of the policy under the command schedule (left) beside its reference (right), or {'gif_skipped':
  the one line with the fix} without a GL library."""
  from dfm_jax import viz  # pylint: disable=import-outside-toplevel  # rendering loads GL: only here.
  try:
    viz.gl.ensure_headless()
  except viz.gl.RenderUnavailable as e:
    return {"gif_skipped": str(e)}
  steps = max(2, min(len(qpos), int(round(seconds / dt))))
  fps = min(25.0, 1.0 / dt)
  frames = viz.render_rollout(qpos[:steps], q_ref[:steps], fps=fps, size=size,
                              labels=(f"{task} policy, scheduled command", f"reference {dance}"),
                              robot_name=robot_name)
  path = viz.write_gif(frames, out / f"{task}_{dance}.gif", fps=fps)
  print(f"video: {path}")
  return {"gif": str(path)}


def _plot(task, out, results, rows, command, q_ref, dt, dance, spec) -> None:
  import matplotlib  # pylint: disable=import-outside-toplevel
  matplotlib.use("Agg")
  import matplotlib.pyplot as plt  # pylint: disable=import-outside-toplevel
  t = np.arange(len(command)) * dt
  colors = {"curriculum": "C1", "imitation_only": "C2"}
  if task == "locomotion":
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(11, 3.5))
    ax.plot(t, command[:, 0], "k--", label="command")
    for name, r in results.items():
      ax.plot(t, r["yaw_rate"][-1], color=colors[name], label=name, lw=0.8)
    ax.set(xlabel="s", ylabel="yaw rate (rad/s)", title=f"yaw rate while dancing {dance} (Fig. 8 style)")
    _sweep_axis(bx, rows, "cmd_yaw_rate", "achieved_yaw_rate", colors, "yaw rate (rad/s)")
    name = "fig8_yaw_rate.png"
  else:
    fig = plt.figure(figsize=(11, 9))
    joints = spec.figures.gaze_joints
    grid = fig.add_gridspec(max(len(joints), 3) + 1, 2, width_ratios=[2, 1])  # The sweeps take 4 rows.
    left = [fig.add_subplot(grid[row, 0]) for row in range(len(joints) + 1)]
    pitch_ax, yaw_ax = fig.add_subplot(grid[0:2, 1]), fig.add_subplot(grid[2:4, 1])  # Tall: labels don't collide.
    shades = {0.0: "#fff3b0", 0.3: "#ffc9c9", -0.5: "#c9d8ff"}  # Fig. 10: yellow 0.0, red 0.3, blue -0.5.
    for ax in left:
      for level, color in shades.items():
        on = np.isclose(command[:, 1], level)
        if on.any():
          ax.axvspan(t[on].min(), t[on].max(), color=color, lw=0)
    left[0].plot(t, command[:, 1], "k--", label="command")
    for name, r in results.items():
      left[0].plot(t, r["head"][-1, :, 0], color=colors[name], label=name, lw=0.8)
    left[0].set(ylabel="head pitch (rad)", title=f"gaze while dancing {dance} (Fig. 10 style)")
    for row, joint in enumerate(joints, start=1):
      j = spec.joint_index(joint)
      left[row].plot(t, q_ref[1:, j], "k:", label="reference", lw=0.8)
      for name, r in results.items():
        left[row].plot(t, r["q"][-1, 1:, j], color=colors[name], label=name, lw=0.8)
      left[row].set(ylabel=f"{joint} (rad)")
    left[-1].set_xlabel("s")
    _sweep_axis(pitch_ax, rows, "cmd_head_pitch", "achieved_head_pitch", colors, "head pitch (rad)")
    _sweep_axis(yaw_ax, rows, "cmd_head_yaw", "achieved_head_yaw", colors, "head yaw (rad)")
    name = "fig10_gaze.png"
  for ax in fig.axes:  # Every panel with labelled curves gets its legend.
    if ax.get_legend_handles_labels()[0]:
      ax.legend(fontsize=7)
  fig.tight_layout()
  fig.savefig(out / name, dpi=100)
  plt.close(fig)


def _sweep_axis(ax, rows, cmd_key, got_key, colors, label) -> None:
  """Commanded vs achieved (mean after settling), one dot per clip and command, with the identity line."""
  lo = min(r[cmd_key] for r in rows)
  hi = max(r[cmd_key] for r in rows)
  ax.plot([lo, hi], [lo, hi], "k--", lw=0.8, label="ideal")
  for name, color in colors.items():
    pts = [(r[cmd_key], r[got_key]) for r in rows if r["policy"] == name]
    if pts:
      x, y = np.array(pts).T
      ax.scatter(x + (0.01 if name == "imitation_only" else 0.0), y, s=10, color=color, label=name)
  ax.set(xlabel=f"commanded {label}", ylabel=f"achieved {label}", title="sweep (mean after 1 s)")
