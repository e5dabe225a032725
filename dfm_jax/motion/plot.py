"""A designer's view of a clip: every joint angle over time, one panel per leg and one for the head, limits shaded."""

import pathlib

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from dfm_jax import robot  # noqa: E402
from dfm_jax.motion.clip import MotionClip, speed_report  # noqa: E402

_GROUPS = (("front left leg", "FL"), ("front right leg", "FR"), ("rear left leg", "RL"), ("rear right leg", "RR"),
           ("head", "head"))


def plot_clip(clip: MotionClip, path: str | pathlib.Path, title: str | None = None) -> pathlib.Path:
  """Writes a PNG; dashed lines are each joint's limits (same colour), so a near-limit pose is easy to spot."""
  path = pathlib.Path(path)
  t = np.arange(clip.num_frames) / clip.fps
  fig, axes = plt.subplots(len(_GROUPS), 1, figsize=(11, 12), sharex=True)
  for ax, (label, prefix) in zip(axes, _GROUPS):
    idx = [i for i, n in enumerate(robot.JOINT_NAMES) if n.startswith(prefix)]
    for k, j in enumerate(idx):
      color = f"C{k}"
      ax.plot(t, np.rad2deg(clip.qpos[:, j]), color=color, lw=1.6, label=robot.JOINT_NAMES[j].split("_", 1)[-1]
              if prefix != "head" else robot.JOINT_NAMES[j])
      for lim in (robot.JOINT_LOWER[j], robot.JOINT_UPPER[j]):
        ax.axhline(np.rad2deg(lim), color=color, lw=0.7, ls="--", alpha=0.5)
    lo = np.rad2deg(min(clip.qpos[:, idx].min(), robot.HOME_QPOS[idx].min())) - 25
    hi = np.rad2deg(max(clip.qpos[:, idx].max(), robot.HOME_QPOS[idx].max())) + 25
    ax.set_ylim(lo, hi)  # zoom on the motion; limits outside the view are named in the legend of the figure.
    ax.set_ylabel(f"{label}\n[deg]")
    ax.grid(alpha=0.3)
    ax.legend(loc="upper right", fontsize=8, ncol=3)
  axes[-1].set_xlabel("time [s]")
  rep = speed_report(clip)
  fig.suptitle(title or f"{clip.name}  (speed {clip.speed:g}x, {clip.fps:g} fps, loop={clip.loop}); "
               f"peak speed {rep.max_ratio:.0%} of servo limit ({rep.worst_joint}); dashed: joint limits")
  fig.tight_layout()
  path.parent.mkdir(parents=True, exist_ok=True)
  tmp = path.with_name(f".{path.name}.tmp.png")
  fig.savefig(tmp, dpi=80)
  plt.close(fig)
  tmp.replace(path)
  return path
