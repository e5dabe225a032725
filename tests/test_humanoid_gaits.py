"""The humanoid's generated locomotion library: count, shapes, limits, no foot sliding (MuJoCo FK), periodicity."""

import mujoco
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from dfm_jax import robots
from dfm_jax.motion import humanoid_gaits
from dfm_jax.motion.clip import MotionClip, MotionError, check_clip

# A stance foot may move this much in the world over its stance (m): the IK is closed-form, so only round-off.
_SLIDE_TOL_M = 1e-3


@pytest.fixture(scope="module")
def spec() -> robots.RobotSpec:
  return robots.load_robot("mit_humanoid")


@pytest.fixture(scope="module")
def clips(spec) -> list[humanoid_gaits.GaitClip]:
  return humanoid_gaits.library(spec)


@pytest.fixture(scope="module")
def model(spec) -> mujoco.MjModel:
  return mujoco.MjModel.from_xml_path(str(spec.scene))


def _by_name(clips, name):
  return next(c for c in clips if c.name == name)


def test_count_names_and_shapes(spec, clips):
  assert len(clips) >= 40
  assert len({c.name for c in clips}) == len(clips)
  kinds = {c.name.split("_")[0] for c in clips}
  assert {"walk", "jog", "run", "backward", "side", "turn", "diagonal"} <= kinds
  for c in clips:
    assert c.joint_names == spec.joint_names and c.fps == spec.motion_fps == 100.0
    assert c.qpos.shape == c.qvel.shape == (c.num_frames, spec.num_joints)
    assert c.root_pos.shape == (c.num_frames, 3) and c.root_yaw.shape == (c.num_frames,)
    assert c.foot_contact.shape == (c.num_frames, 2) and c.foot_contact.dtype == bool
    assert c.num_frames >= 150 and np.all(np.isfinite(c.qpos)) and np.all(np.isfinite(c.qvel))


def test_speeds_cover_walk_to_run(clips):
  forward = sorted(c.gait.vx for c in clips if c.gait.yaw_rate == 0 and c.gait.vy == 0)
  assert forward[0] <= -0.6 and forward[-1] >= 2.0
  assert any(c.gait.duty < 0.5 for c in clips)  # running gaits have a flight phase...
  for c in clips:
    if c.gait.duty < 0.5:
      assert np.any(~c.foot_contact.any(1)), c.name  # ...where both feet are up.
    else:
      assert np.all(c.foot_contact.any(1)), c.name  # walks always have a foot down.


def test_within_joint_and_speed_limits(spec, clips):
  for c in clips:
    assert np.all(c.qpos >= spec.joint_lower) and np.all(c.qpos <= spec.joint_upper), c.name
    assert np.all(np.abs(c.qvel) <= spec.joint_speed_limit), c.name


def test_qvel_matches_qpos_and_gaits_loop(clips):
  for c in clips:
    n, dt = c.frames_per_stride, 1.0 / c.fps
    assert c.num_frames % n == 0
    np.testing.assert_allclose(c.qpos[n:], c.qpos[:-n], atol=1e-9, err_msg=c.name)  # stride after stride.
    wrapped = np.concatenate([c.qpos[-1:], c.qpos, c.qpos[:1]])
    np.testing.assert_allclose(c.qvel, (wrapped[2:] - wrapped[:-2]) / (2 * dt), atol=1e-9)
    step = np.abs(np.diff(c.qpos, axis=0)).max(0)
    assert np.all(np.abs(c.qpos[0] - c.qpos[-1]) <= 1.5 * step + 1e-9), c.name  # no jump at the loop.


def _kinematics(model, clip, frame, data):
  data.qpos[:3] = clip.root_pos[frame]
  data.qpos[3:7] = Rotation.from_euler("z", clip.root_yaw[frame]).as_quat(scalar_first=True)
  data.qpos[7:] = clip.qpos[frame]
  mujoco.mj_forward(model, data)


def test_stance_feet_do_not_slide_and_nothing_else_touches(spec, model, clips):
  """MuJoCo forward kinematics of the clip with its trunk path: a foot that is down stays put, on the floor."""
  data = mujoco.MjData(model)
  feet = [model.geom(f).id for f in spec.feet]
  for c in clips:
    pos = np.zeros((c.num_frames, 2, 3))
    level = np.zeros((c.num_frames, 2))
    for frame in range(c.num_frames):
      _kinematics(model, c, frame, data)
      pos[frame] = data.geom_xpos[feet]
      level[frame] = data.geom_xmat[feet].reshape(2, 3, 3)[:, 2, 2]  # z of the capsule axis (its local z).
      counts = [data.sensor(i).data[0] for i in range(model.nsensor)
                if model.sensor(i).name.startswith(("fall_", "selfcol_"))]
      assert not any(counts), (c.name, frame)
    np.testing.assert_allclose(level, 0.0, atol=1e-9, err_msg=c.name)  # soles stay level.
    assert np.all(pos[..., 2] >= humanoid_gaits.FOOT_RADIUS - 1e-6), c.name  # never into the floor.
    for k in range(2):
      down = c.foot_contact[:, k]
      np.testing.assert_allclose(pos[down, k, 2], humanoid_gaits.FOOT_RADIUS, atol=1e-6, err_msg=c.name)
      starts = np.flatnonzero(down & ~np.roll(down, 1))
      for start in starts:  # each stance: from touchdown to lift-off (frames in a row, wrapping at the end).
        stance = [start]
        while down[(stance[-1] + 1) % c.num_frames] and len(stance) < c.num_frames:
          stance.append((stance[-1] + 1) % c.num_frames)
        stance = [f for f in stance if f >= start]  # the wrapped part belongs to a new stride's foothold.
        slide = np.abs(pos[stance, k, :2] - pos[stance[0], k, :2]).max()
        assert slide < _SLIDE_TOL_M, (c.name, spec.feet[k], start, slide)


def test_arms_swing_against_their_legs(spec, clips):
  for c in clips:
    if abs(c.gait.vx) < 0.3:
      continue
    for side in ("left", "right"):
      leg = c.qpos[:, spec.joint_index(f"{side}_hip_pitch")]
      arm = c.qpos[:, spec.joint_index(f"{side}_shoulder_pitch")]
      assert np.corrcoef(leg, arm)[0, 1] < -0.6, (c.name, side)


@pytest.mark.parametrize("left, right", [("side_left_0.2", "side_right_0.2"), ("turn_left_0.8", "turn_right_0.8"),
                                         ("walk_0.4_turn_left_0.4", "walk_0.4_turn_right_0.4")])
def test_left_and_right_gaits_are_mirror_images(spec, clips, left, right):
  a, b = _by_name(clips, left), _by_name(clips, right)
  half = a.frames_per_stride // 2  # the mirror swaps the legs, and the right leg steps half a stride later.
  np.testing.assert_allclose(spec.mirror(a.qpos), np.roll(b.qpos, -half, axis=0), atol=1e-9)


def test_infeasible_gait_is_refused(spec):
  with pytest.raises(humanoid_gaits.GaitError, match="gait 'sprint'.*out of reach"):
    humanoid_gaits.generate(spec, humanoid_gaits.Gait("sprint", vx=5.0, period=0.6, duty=0.4))
  with pytest.raises(humanoid_gaits.GaitError, match="speed limit"):
    humanoid_gaits.generate(spec, humanoid_gaits.Gait("flail", vx=0.4, period=0.2, duty=0.5, step_height=0.2))
  with pytest.raises(humanoid_gaits.GaitError, match="expected 'mit_humanoid'"):
    humanoid_gaits.generate(robots.load_robot("aibo"), humanoid_gaits.Gait("walk"))


def test_gaits_are_motion_clips_checked_against_the_humanoid(spec):
  clip = humanoid_gaits.build_clip("walk_0.6", duration_s=None)
  assert isinstance(clip, MotionClip) and clip.robot is spec and clip.loop
  assert check_clip(clip) == []  # the humanoid's fps, speed limits and a seamless loop.
  long = humanoid_gaits.build_clip("walk_0.6")  # 6 s, as the dance library's clips: the gait goes on unchanged.
  assert long.num_frames == 600 and not long.loop and check_clip(long) == []
  np.testing.assert_allclose(long.qpos[:clip.num_frames], clip.qpos, atol=1e-12)
  np.testing.assert_allclose(long.qpos[clip.num_frames:2 * clip.num_frames], clip.qpos, atol=1e-12)
  assert humanoid_gaits.clips_from_labels(["walk_0.6@1", "jog_1.2@1.25"])[1].speed == pytest.approx(1.25, abs=0.01)
  assert len(humanoid_gaits.all_clips()) == len(humanoid_gaits.gaits())
  with pytest.raises(MotionError, match="expected the 14 aibo joints"):  # aibo is the default robot.
    MotionClip(clip.name, clip.joint_names, clip.fps, clip.qpos, clip.qvel)
  bad = clip.qpos.copy()
  bad[5, spec.joint_index("left_knee")] = -0.2
  with pytest.raises(MotionError, match=r"left_knee = -0.200 rad at frame 5.*robots/mit_humanoid/robot.json"):
    clip.replace(qpos=bad)
  with pytest.raises(MotionError, match="expected one of"):
    humanoid_gaits.build_clip("moonwalk")
