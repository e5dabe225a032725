"""Headless rendering (OSMesa on CPU): frame shapes, non-blank images, the ghost overlay, GIF round trip."""

import os

os.environ.setdefault("MUJOCO_GL", "osmesa")  # Only effective if mujoco is not imported yet; viz handles the rest.

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from dfm_jax import robot  # noqa: E402
from dfm_jax.viz import gl  # noqa: E402

if not gl.osmesa_available() and gl.default_backend() == "osmesa":
  pytest.skip("OSMesa is not installed (apt-get install -y libosmesa6); headless CPU rendering is impossible",
              allow_module_level=True)

from dfm_jax import viz  # noqa: E402
from dfm_jax.motion import library  # noqa: E402

SIZE = (64, 48)  # width, height: tiny, so the test costs well under a second of rendering.


@pytest.fixture(scope="module")
def clip():
  return library.build_clip("paw_wave_left", speed=1.0, duration_s=1.0)


def test_full_qpos_holds_the_trunk_at_home(clip):
  full = viz.full_qpos(clip.qpos)
  assert full.shape == (clip.num_frames, 21)
  np.testing.assert_allclose(full[:, 7:], clip.qpos)
  np.testing.assert_allclose(full[:, :7], np.broadcast_to(viz.home_root(), (clip.num_frames, 7)))
  assert 0.1 < viz.home_root()[2] < 0.2  # standing height (scene.xml keyframe 'home': 0.130 m).


def test_bad_input_names_the_argument():
  with pytest.raises(ValueError, match="qpos_traj.*\\[T, 21\\]"):
    viz.render_rollout(np.zeros((5, 13)))
  with pytest.raises(ValueError, match="reference_qpos: 4 steps"):
    viz.render_rollout(np.zeros((5, 14)) + robot.HOME_QPOS, np.zeros((4, 14)))
  with pytest.raises(ValueError, match="NaN"):
    viz.full_qpos(np.full((3, 14), np.nan))


def test_frame_indices_subsample_the_control_rate():
  np.testing.assert_array_equal(viz.frame_indices(10, 100.0, 25.0), [0, 4, 8])
  np.testing.assert_array_equal(viz.frame_indices(3, 100.0, 100.0), [0, 1, 2])
  with pytest.raises(ValueError, match="fps"):
    viz.frame_indices(10, 100.0, 200.0)


def test_kinematic_clip_frames_are_not_blank_and_move(clip):
  frames = viz.render_clip(clip, fps=10, size=SIZE, label=None)  # 1 s at 10 fps: 10 frames.
  assert frames.shape == (10, SIZE[1], SIZE[0], 3) and frames.dtype == np.uint8
  assert all(f.std() > 5.0 for f in frames)  # floor, sky and robot: never a flat colour.
  assert np.abs(frames[0].astype(int) - frames[5].astype(int)).mean() > 0.5  # the paw wave changes the picture.


def test_side_by_side_and_overlay(clip):
  ref = np.asarray(clip.qpos[:20])
  sim = viz.full_qpos(ref)
  sim[:, 7:] = robot.HOME_QPOS  # a "policy" that just stands: differs from the reference.
  side = viz.render_rollout(sim, ref, fps=50, size=SIZE)
  assert side.shape == (10, SIZE[1], 2 * SIZE[0], 3)
  overlay = viz.render_rollout(sim, ref, fps=50, size=SIZE, layout="overlay", labels=None)
  plain = viz.render_rollout(sim, None, fps=50, size=SIZE, labels=None)
  assert overlay.shape == plain.shape == (10, SIZE[1], SIZE[0], 3)
  # The ghost is orange: the overlay has more red-over-blue pixels than the grey robot alone.
  warm = lambda f: np.mean(f[..., 0].astype(int) - f[..., 2].astype(int) > 40)
  assert warm(overlay) > warm(plain) + 0.005


def test_gif_round_trip(tmp_path, clip):
  frames = viz.render_rollout(clip.qpos[50:75], fps=20, size=SIZE, labels=None)  # moving: Pillow merges repeats.
  path = viz.write_gif(frames, tmp_path / "clip.gif", fps=20)
  back, fps = viz.read_gif(path)
  assert back.shape == frames.shape and fps == pytest.approx(20.0)
  assert np.abs(back.astype(int) - frames.astype(int)).mean() < 8.0  # GIF palette quantisation only.
  assert not list(tmp_path.glob(".*.tmp"))
  with pytest.raises(ValueError, match="uint8"):
    viz.write_gif(frames.astype(np.float32), tmp_path / "bad.gif")


def test_the_humanoid_renders_walking_along_its_path():
  """Another robot's scene: a gait's full qpos (pelvis path + 18 joints) drawn in robots/mit_humanoid/scene.xml."""
  from dfm_jax import robots  # pylint: disable=import-outside-toplevel
  from dfm_jax.motion import humanoid_gaits  # pylint: disable=import-outside-toplevel
  gait = humanoid_gaits.generate(robots.load_robot("mit_humanoid"), humanoid_gaits.gaits()[3], strides=1)
  full = gait.full_qpos()
  assert full.shape == (gait.num_frames, 7 + 18)
  np.testing.assert_allclose(np.linalg.norm(full[:, 3:7], axis=1), 1.0, atol=1e-9)  # unit quaternions
  frames = viz.render_rollout(full, None, fps=10, size=SIZE, labels=None, robot_name="mit_humanoid")
  assert frames.shape[1:] == (SIZE[1], SIZE[0], 3) and frames.shape[0] >= 2 and frames.std() > 5
  assert np.abs(frames[0].astype(int) - frames[-1].astype(int)).mean() > 0.5  # it moved
  with pytest.raises(ValueError, match="mit_humanoid's joint_names"):
    viz.full_qpos(np.zeros((3, 14)), robot_name="mit_humanoid")
