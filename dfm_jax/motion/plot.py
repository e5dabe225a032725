"""A designer's view of a clip: every joint angle over time, one panel per limb (aibo: each leg and the head; other
robots: each side), limits dashed."""

import pathlib

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from dfm_jax.motion.clip import MotionClip, speed_report  # noqa: E402

_GROUPS = (("front left leg", "FL"), ("front right leg", "FR"), ("rear left leg", "RL"), ("rear right leg", "RR"),
           ("head", "head"))  # aibo's panels, by joint-name prefix.


def _groups(names) -> tuple[tuple[str, str], ...]:
  """(panel label, joint-name prefix) pairs: aibo's panels for aibo's joints, else one per first name part."""
  if all(any(n.startswith(prefix) for _, prefix in _GROUPS) for n in names):
    return _GROUPS
  return tuple((p.replace("_", " "), p) for p in dict.fromkeys(n.split("_", 1)[0] for n in names))


def plot_clip(clip: MotionClip, path: str | pathlib.Path, title: str | None = None) -> pathlib.Path:
  """Writes a PNG; dashed lines are each joint's limits (same colour), so a near-limit pose is easy to spot."""
  path = pathlib.Path(path)
  t = np.arange(clip.num_frames) / clip.fps
  spec = clip.robot
  names, groups = spec.joint_names, _groups(spec.joint_names)
  fig, axes = plt.subplots(len(groups), 1, figsize=(11, 2.4 * len(groups)), sharex=True, squeeze=False)
  axes = axes[:, 0]
  for ax, (label, prefix) in zip(axes, groups):
    idx = [i for i, n in enumerate(names) if n.startswith(prefix)]
    for k, j in enumerate(idx):
      color = f"C{k}"
      ax.plot(t, np.rad2deg(clip.qpos[:, j]), color=color, lw=1.6, label=names[j].split("_", 1)[-1]
              if prefix != "head" else names[j])
      for lim in (spec.joint_lower[j], spec.joint_upper[j]):
        ax.axhline(np.rad2deg(lim), color=color, lw=0.7, ls="--", alpha=0.5)
    lo = np.rad2deg(min(clip.qpos[:, idx].min(), spec.home_qpos[idx].min())) - 25
    hi = np.rad2deg(max(clip.qpos[:, idx].max(), spec.home_qpos[idx].max())) + 25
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
