"""Rendering dance rollouts and reference clips to video, headless (EGL on a GPU, OSMesa on CPU).

    from dfm_jax import viz   # import before mujoco where you can: it picks the headless GL backend
    frames = viz.render_clip(library.build_clip("head_bob"), fps=25, size=(320, 240))
    viz.write_gif(frames, "head_bob.gif", fps=25)
    frames = viz.render_rollout(rollout_qpos, reference_qpos=q_ref)  # policy | reference side by side
"""

from dfm_jax.viz import gl

gl.select_backend()

from dfm_jax.viz.render import (Camera, SceneRenderer, frame_indices, full_qpos, home_root,  # noqa: E402
                                render_clip, render_rollout)
from dfm_jax.viz.video import check_frames, read_gif, show_gif, write_gif  # noqa: E402

__all__ = ["Camera", "SceneRenderer", "check_frames", "frame_indices", "full_qpos", "gl", "home_root", "read_gif",
           "render_clip", "render_rollout", "show_gif", "write_gif"]
