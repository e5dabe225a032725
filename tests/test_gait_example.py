"""The example set of your own (dfm_jax/motion/gait_example.py): its gaits are too fast for the servos and its
one-shots too short for a window, and `check --fix-speed --extend` through the CLI turns every clip into one that
passes its own re-check."""

import numpy as np
import pytest

from dfm_jax.motion import gait_example, io
from dfm_jax.motion.__main__ import main
from dfm_jax.motion.clip import WINDOW, check_clip, position_violations, speed_report

ONE_SHOTS = set(gait_example.ONE_SHOTS)


def test_source_is_deterministic_and_needs_fixing(tmp_path, capsys):
  assert main(["gait-example", "--out", str(tmp_path / "src")]) == 0
  assert "--fix-speed --extend mirror" in capsys.readouterr().out
  files = sorted((tmp_path / "src").glob("*.npz"))
  assert {f.stem for f in files} == {g.name for g in gait_example.GAITS} | ONE_SHOTS and len(files) == 8
  again, other = gait_example.example_set(0), gait_example.example_set(1)
  for f in files:
    raw = io.read(f)
    assert raw.fps == gait_example.FPS and raw.loop == (f.stem not in ONE_SHOTS)
    np.testing.assert_array_equal(raw.qpos, again[f.stem]["qpos"])
    assert not np.array_equal(raw.qpos, other[f.stem]["qpos"])
    ratio = speed_report(raw).max_ratio
    # Gaits at an animal's timing: 3-5x the servos. One-shots: over the limit, but short even once slowed.
    assert (1.0 < ratio < 1.5 and raw.duration_s * ratio * raw.robot.motion_fps < WINDOW if f.stem in ONE_SHOTS
            else 3.0 < ratio < 5.0), (f.stem, ratio)
  assert main(["check", str(tmp_path / "src")]) == 1 and "0 of 8 files passed" in capsys.readouterr().out


@pytest.mark.parametrize("mode", ["mirror", "hold"])
def test_check_fix_speed_extend_makes_every_clip_usable(tmp_path, capsys, mode):
  gait_example.write_example(tmp_path / "src")
  fixed = tmp_path / "fixed"
  assert main(["check", str(tmp_path / "src"), "--fix-speed", "--extend", mode, "--out-dir", str(fixed)]) == 0
  assert "8 of 8 files passed" in capsys.readouterr().out
  for f in sorted(fixed.glob("*.npz")):
    clip = io.read(f)
    assert check_clip(clip) == [], f.stem
    assert speed_report(clip).ok and not position_violations(clip.qpos, clip.robot), f.stem
    assert clip.num_frames >= WINDOW and clip.speed < 1.0, f.stem  # every clip was slowed.
    if f.stem in ONE_SHOTS:
      assert clip.loop == (mode == "mirror"), f.stem  # mirror plays it forward then back, as a loop.
  assert main(["check", str(fixed)]) == 0  # The CLI's own re-check of the written files.
