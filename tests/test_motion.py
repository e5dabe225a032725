"""Motion design: clip type, authoring splines, the 34-dance library and speed augmentation."""

import numpy as np
import pytest

from dfm_jax import robot
from dfm_jax.motion import SPEEDS, MotionClip, MotionError, authoring, library, processing, speed_report
from dfm_jax.motion.authoring import Dance, Key, KeyTrack, keys
from dfm_jax.motion.clip import finite_difference_velocity


@pytest.fixture(scope="module")
def clips():
  return library.all_clips()


def test_library_has_170_valid_clips_within_limits(clips):
  assert len(library.dance_names()) == 34 == len(set(library.dance_names()))
  assert len(clips) == 170
  for clip in clips:
    assert clip.qpos.shape == clip.qvel.shape == (600, 14)
    assert clip.fps == 100.0 and clip.joint_names == robot.JOINT_NAMES and clip.speed in SPEEDS
    assert (clip.qpos >= robot.JOINT_LOWER).all() and (clip.qpos <= robot.JOINT_UPPER).all(), clip.name
    assert speed_report(clip).ok, (clip.name, clip.speed, speed_report(clip).describe())


def test_dances_are_distinct_and_move(clips):
  one_x = [c for c in clips if c.speed == 1.0]
  x = np.stack([c.qpos for c in one_x])
  rms = np.sqrt(((x[:, None] - x[None]) ** 2).mean(axis=(2, 3)))
  np.fill_diagonal(rms, np.inf)
  assert rms.min() > 0.05  # rad RMS between any two dances' 6 s at 1x.
  for c in one_x:
    assert np.ptp(c.qpos, axis=0).max() > np.deg2rad(10), c.name


def test_tags_cover_periodic_and_not():
  tags = [library.periodicity(n) for n in library.dance_names()]
  assert {"periodic", "mixed", "aperiodic"} == set(tags)
  assert sum(t == "periodic" for t in tags) >= 8 and sum(t != "periodic" for t in tags) >= 8
  assert library.is_periodic("rear_leg_alternate") and not library.is_periodic("greeting")


def test_rear_leg_dance_keeps_forelegs_still():
  clip = library.build_clip("rear_leg_alternate")
  front = [robot.JOINT_NAMES.index(f"{leg}_{j}") for leg in ("FL", "FR") for j in robot.LEG_JOINTS]
  rear_knees = [robot.JOINT_NAMES.index(f"{leg}_knee") for leg in ("RL", "RR")]
  assert np.ptp(clip.qpos[:, front], axis=0).max() < 1e-9
  lifted = clip.qpos[:, rear_knees] - robot.HOME_QPOS[rear_knees] > np.deg2rad(20)
  assert lifted.any(axis=0).all() and not lifted.all(axis=1).any()  # each lifts, never both at once.


_DIAGONAL = (3, 2, 1, 0)  # FL<->RR, FR<->RL in robot.LEGS order.


def _paw_positions(qpos: np.ndarray) -> np.ndarray:
  """[T, 4, 3] paw positions (m) in the body frame from planar legs with 0.07 m links.

  A kinematic proxy (ERS-7 hip offsets x +-0.065, y +-0.0625; robot.py sign conventions), not the MJCF.
  """
  link, out = 0.07, []
  for leg in robot.LEGS:
    pitch, roll, knee = (qpos[:, robot.JOINT_NAMES.index(f"{leg}_{j}")] for j in robot.LEG_JOINTS)
    shank = pitch + knee if leg[0] == "F" else pitch - knee
    x = (0.065 if leg[0] == "F" else -0.065) + link * (np.sin(pitch) + np.sin(shank))
    down = link * (np.cos(pitch) + np.cos(shank))
    side = 1.0 if leg[1] == "L" else -1.0
    out.append(np.stack([x, side * (0.0625 + down * np.sin(roll)), -down * np.cos(roll)], axis=-1))
  return np.stack(out, axis=1)


def _paw_heights_above_others(qpos: np.ndarray) -> np.ndarray:
  """[T, 4] height (m) of each paw above the plane through the other three."""
  paws = _paw_positions(qpos)
  heights = []
  for i in range(4):
    others = paws[:, [k for k in range(4) if k != i]]
    normal = np.cross(others[:, 1] - others[:, 0], others[:, 2] - others[:, 0])
    normal *= np.sign(normal[:, 2:3])
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    heights.append(((paws[:, i] - others[:, 0]) * normal).sum(axis=1))
  return np.stack(heights, axis=1)


def _tripod_margin(xy: np.ndarray) -> float:
  """Signed distance (m) of the body centre (0, 0) to the nearest edge of a support triangle [3, 2]; > 0 inside."""
  margin = np.inf
  for a in range(3):
    e0, e1, other = xy[a], xy[(a + 1) % 3], xy[(a + 2) % 3]
    n = np.array([e0[1] - e1[1], e1[0] - e0[0]]) / np.linalg.norm(e1 - e0)
    n = n if np.dot(other - e0, n) > 0 else -n
    margin = min(margin, float(np.dot(-e0, n)))
  return margin


def _balance_margin(qpos: np.ndarray) -> np.ndarray:
  """[T] when the paws are not coplanar (one lifted > 1.5 cm), the best static margin of the two tripods it can
  rest on (a twist lifts either a paw or its diagonal partner); inf when all four stand."""
  paws, heights = _paw_positions(qpos), _paw_heights_above_others(qpos)
  out = np.full(qpos.shape[0], np.inf)
  for t in np.flatnonzero(heights.max(axis=1) > 0.015):
    i = int(np.argmax(heights[t]))
    out[t] = max(_tripod_margin(paws[t, [k for k in range(4) if k != up], :2]) for up in (i, _DIAGONAL[i]))
  return out


def test_every_dance_can_stand_on_three_paws(clips):
  # The robot must rest on the other three paws whenever one is lifted, with its centre inside the tripod
  # (centre of mass taken at the body centre; 3 mm margin).
  for c in clips[2::5]:  # the 1x clips (the other speeds visit the same poses).
    assert _balance_margin(c.qpos).min() > 0.003, c.name


def test_lift_proxy_sees_the_rear_lift():
  h = _paw_heights_above_others(library.build_clip("rear_leg_alternate").qpos)
  assert h[:, 2].max() > 0.025 and h[:, 3].max() > 0.025


def test_qvel_matches_finite_differences(clips):
  for c in clips[::7]:
    # A central difference is the mean velocity over [t - dt, t + dt], so it can differ from the exact qvel(t)
    # by at most about the velocity change over that window (the splines are C1, not C2).
    fd = finite_difference_velocity(c.qpos, c.fps, loop=False)[1:-1]
    dv = np.abs(np.diff(c.qvel, axis=0))
    bound = np.maximum(dv[:-1], dv[1:]) + 1e-3
    assert (np.abs(c.qvel[1:-1] - fd) <= bound).all(), (c.name, c.speed)
    assert np.abs(c.qvel[1:-1] - fd).mean() < 0.01


def test_speed_augmentation_resamples_the_timeline():
  base = library.build_clip("head_bob", speed=1.0, duration_s=12.0)
  fast = library.build_clip("head_bob", speed=2.0)
  np.testing.assert_allclose(fast.qpos, base.qpos[::2], atol=1e-12)
  np.testing.assert_allclose(fast.qvel, 2.0 * base.qvel[::2], atol=1e-12)
  unseen = library.build_clip("greeting", speed=1.1)
  assert unseen.num_frames == 600 and unseen.speed == 1.1
  ref = library.build_clip("greeting", speed=1.0, duration_s=7.0)
  np.testing.assert_allclose(unseen.qpos[::10], processing.sample(ref, np.arange(0, 600, 10) * 0.011)[0], atol=2e-4)


def test_loop_flag_means_seamless():
  clip = library.build_clip("head_bob")  # cycle 1.5 s: 4 whole cycles in 6 s.
  assert clip.loop
  nxt, _ = library.get("head_bob").evaluate(np.array([6.0]))
  np.testing.assert_allclose(nxt[0], clip.qpos[0], atol=1e-12)
  assert not library.build_clip("greeting").loop


def test_all_clips_is_cached():
  library.build_clip.cache_clear()
  first = library.all_clips()
  assert len(first) == 170 and library.all_clips()[0] is first[0]


def test_spline_hits_keys_exactly_and_never_overshoots():
  track = KeyTrack(keys((0.0, {"FL_knee": 0}), (0.5, {"FL_knee": 20}, "smooth"), (1.0, {"FL_knee": 30}, "smooth"),
                        (1.6, {"FL_knee": -10}, "accent", 0.2), (2.3, {"FL_knee": 5}, "ease")), 3.0)
  j = robot.JOINT_NAMES.index("FL_knee")
  q, _ = track.evaluate(np.array([0.0, 0.5, 1.0, 1.6, 1.7, 1.8, 2.3, 3.0]))
  np.testing.assert_allclose(np.rad2deg(q[:, j]), [0, 20, 30, -10, -10, -10, 5, 0], atol=1e-12)
  t = np.linspace(0, 3, 3001)
  q, dq = track.evaluate(t)
  assert np.rad2deg(q[:, j]).max() <= 30 + 1e-9 and np.rad2deg(q[:, j]).min() >= -10 - 1e-9
  np.testing.assert_allclose(dq[1:-1, j], np.gradient(q[:, j], t)[1:-1], atol=2e-2)  # C1: no velocity jumps.


def test_accent_is_fast_then_settles():
  track = KeyTrack(keys((0.0, {}, "ease", 0.5), (1.5, {"head_yaw": 40}, "accent", 0.5)), 3.0)
  t = np.linspace(0.5, 1.5, 1001)
  _, dq = track.evaluate(t)
  peak_t = t[np.argmax(np.abs(dq[:, -1]))]
  assert 0.7 < peak_t < 0.8  # a quarter of the way through the 1 s move.


def test_mirror_twice_is_identity_and_uses_robot_map():
  clip = library.build_clip("paw_wave_left")
  twice = authoring.mirror_clip(authoring.mirror_clip(clip))
  np.testing.assert_array_equal(twice.qpos, clip.qpos)
  right = library.build_clip("paw_wave_right")
  np.testing.assert_allclose(authoring.mirror_clip(clip).qpos, right.qpos, atol=1e-12)
  np.testing.assert_array_equal(authoring.mirror_qpos(clip.qpos), clip.qpos[:, robot.MIRROR_PERMUTATION]
                                * robot.MIRROR_SIGN)
  assert authoring.mirror_pose({"FL_knee": 10, "head_yaw": 20}) == {"FR_knee": 10, "head_yaw": -20}


def test_layers_add():
  body = KeyTrack(keys((0.0, {"RL_knee": 10}), (1.0, {"RL_knee": 30})), 2.0, "body")
  head = KeyTrack(keys((0.0, {"head_yaw": 10}), (0.5, {"head_yaw": -10})), 1.0, "head")
  dance = Dance("t", "periodic", "test", authoring.layer(body, head))
  t = np.linspace(0, 2, 51)
  q, dq = dance.evaluate(t)
  (qb, dqb), (qh, dqh) = body.evaluate(t), head.evaluate(t)
  np.testing.assert_allclose(q, robot.HOME_QPOS + qb + qh)
  np.testing.assert_allclose(dq, dqb + dqh)
  with pytest.raises(MotionError, match="divisor"):
    Dance("bad", "periodic", "", (body, KeyTrack(keys((0.0, {})), 0.7)))


def test_authoring_rejects_bad_keys():
  with pytest.raises(MotionError, match="unknown joint"):
    KeyTrack(keys((0.0, {"tail": 1})), 1.0)
  with pytest.raises(MotionError, match="strictly later"):
    KeyTrack((Key(0.0, {}, hold=0.5), Key(0.4, {})), 1.0)
  with pytest.raises(MotionError, match="ease"):
    KeyTrack(keys((0.0, {}, "bouncy")), 1.0)


def test_clip_validation():
  q = np.tile(robot.HOME_QPOS, (10, 1))
  ok = MotionClip("x", robot.JOINT_NAMES, 100.0, q, np.zeros_like(q))
  assert ok.num_frames == 10 and ok.duration_s == pytest.approx(0.1)
  with pytest.raises(ValueError):
    ok.qpos[0, 0] = 1.0  # read-only.
  bad = q.copy()
  bad[3, 2] = 5.0
  with pytest.raises(MotionError, match="qpos.*FL_knee"):
    MotionClip("x", robot.JOINT_NAMES, 100.0, bad, np.zeros_like(q))
  with pytest.raises(MotionError, match="joint_names"):
    MotionClip("x", robot.JOINT_NAMES[::-1], 100.0, q, np.zeros_like(q))
  with pytest.raises(MotionError, match="qvel"):
    MotionClip("x", robot.JOINT_NAMES, 100.0, q, np.zeros((9, 14)))
  with pytest.raises(MotionError, match="fps"):
    MotionClip("x", robot.JOINT_NAMES, 0.0, q, np.zeros_like(q))


def test_speed_report_and_fit():
  clip = library.build_clip("victory", speed=2.5)
  rep = speed_report(clip)
  assert not rep.ok and rep.fit_factor < 1 and "speed factor" in rep.describe()
  fixed = processing.fit_speed(clip)
  assert speed_report(fixed).ok and speed_report(fixed).max_ratio > 0.95
  assert fixed.speed == pytest.approx(2.5 * rep.fit_factor, rel=0.01)
  assert fixed.speed < 2.5 and fixed.num_frames > clip.num_frames


def test_resample_and_tile():
  clip = library.build_clip("head_bob")  # loop, 600 frames.
  down = processing.resample(clip, 30.0)
  assert down.num_frames == 180 and down.loop
  up = processing.resample(down, 100.0)
  assert up.num_frames == 600
  assert np.abs(up.qpos - clip.qpos).max() < np.deg2rad(0.5)
  short = clip.replace(qpos=clip.qpos[:150], qvel=clip.qvel[:150])  # exactly one 1.5 s cycle.
  tiled = processing.tile(short, 400)
  assert tiled.num_frames == 450
  np.testing.assert_allclose(tiled.qpos, clip.qpos[:450], atol=1e-12)
  with pytest.raises(MotionError, match="loop=False"):
    processing.tile(short.replace(loop=False, qpos=short.qpos[:50], qvel=short.qvel[:50]), 100)
