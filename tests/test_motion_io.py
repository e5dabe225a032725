"""Motion files and CLI: npz round trip, CSV import with resampling, every bad-input case, and the commands."""

import pathlib

import numpy as np
import pytest

from dfm_jax import robot
from dfm_jax.motion import MotionError, io, library, speed_report
from dfm_jax.motion.__main__ import main


@pytest.fixture(scope="module")
def clip():
  return library.build_clip("greeting", speed=1.25)


def _write_npz(path, **fields):
  np.savez(path, **fields)
  return path


def _good_fields(clip):
  return dict(joint_names=np.array(clip.joint_names), fps=np.float64(100.0), qpos=clip.qpos, qvel=clip.qvel,
              name=np.array("x"), speed=np.float64(1.0), loop=np.bool_(False))


def test_npz_round_trip(clip, tmp_path):
  path = io.save_npz(clip, tmp_path / "c.npz")
  back = io.load_npz(path)
  assert back.name == clip.name and back.speed == clip.speed and back.loop == clip.loop and back.fps == 100.0
  np.testing.assert_array_equal(back.qpos, clip.qpos)
  np.testing.assert_array_equal(back.qvel, clip.qvel)
  assert [p.name for p in tmp_path.iterdir()] == ["c.npz"]  # no temp files left behind.
  with np.load(path, allow_pickle=False) as data:
    assert data["joint_names"].dtype.kind == "U" and data["qpos"].shape == (600, 14)


def test_npz_columns_in_another_order_are_reordered(clip, tmp_path):
  order = np.random.default_rng(0).permutation(14)
  fields = _good_fields(clip)
  fields.update(joint_names=np.array(clip.joint_names)[order], qpos=clip.qpos[:, order], qvel=clip.qvel[:, order])
  back = io.load_npz(_write_npz(tmp_path / "p.npz", **fields))
  np.testing.assert_array_equal(back.qpos, clip.qpos)


def _bad_cases(clip):
  q = clip.qpos
  nan = q.copy()
  nan[10, 3] = np.nan
  out_of_range = q.copy()
  out_of_range[5, 2] = 3.0
  names = list(clip.joint_names)
  return {
      "nan": (dict(qpos=nan), "qpos", "non-finite"),
      "missing_joint_names": (dict(joint_names=None), "joint_names", "no such field"),
      "wrong_joint_name": (dict(joint_names=np.array(names[:-1] + ["tail_pan"])), "joint_names", "tail_pan"),
      "too_few_columns": (dict(joint_names=np.array(names[:-1]), qpos=q[:, :-1], qvel=clip.qvel[:, :-1]),
                          "joint_names", "head_yaw"),
      "wrong_shape": (dict(qpos=q[:, :, None]), "qpos", "shape"),
      "qvel_shape": (dict(qvel=clip.qvel[:-5]), "qvel", "shape"),
      "too_short": (dict(qpos=q[:50], qvel=clip.qvel[:50]), "qpos", "50 frames"),
      "out_of_limits": (dict(qpos=out_of_range), "qpos", "FL_knee"),
      "unknown_fps": (dict(fps=None), "fps", "unknown"),
      "bad_fps": (dict(fps=np.float64(-3.0)), "fps", "-3.0"),
      "pickled_object": (dict(name=np.array([{"evil": 1}], dtype=object)), "name", "pickle"),
  }


@pytest.mark.parametrize("case", list(_bad_cases(library.build_clip("greeting", speed=1.25))))
def test_bad_npz_raises_naming_file_and_field(clip, tmp_path, case):
  changes, field, detail = _bad_cases(clip)[case]
  fields = _good_fields(clip)
  for k, v in changes.items():
    if v is None:
      del fields[k]
    else:
      fields[k] = v
  path = _write_npz(tmp_path / f"{case}.npz", **fields)
  with pytest.raises(MotionError) as err:
    io.load_npz(path)
  msg = str(err.value)
  assert str(path) in msg and f"'{field}'" in msg and detail in msg, msg
  assert main(["check", str(path), "--out", str(tmp_path / "fixed.npz")]) == 1
  assert not (tmp_path / "fixed.npz").exists()  # nothing half-written.


def test_missing_and_garbage_files(tmp_path):
  with pytest.raises(MotionError, match="no such file"):
    io.load_npz(tmp_path / "nope.npz")
  (tmp_path / "junk.npz").write_bytes(b"not a zip")
  with pytest.raises(MotionError, match=r"junk.npz: field 'file'"):
    io.load_npz(tmp_path / "junk.npz")


def test_save_failure_leaves_nothing(clip, tmp_path, monkeypatch):
  def boom(*args, **kwargs):
    raise OSError("disk full")

  monkeypatch.setattr(np, "savez", boom)
  with pytest.raises(OSError):
    io.save_npz(clip, tmp_path / "c.npz")
  assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("fps", [30.0, 120.0])
def test_csv_import_resamples_to_100hz(tmp_path, fps):
  dance = library.get("side_sway")  # 3 s cycle.
  n = int(3.0 * fps)
  q, _ = dance.evaluate(np.arange(n) / fps)
  path = tmp_path / "mocap.csv"
  order = np.arange(14)[::-1]  # columns in another order, in degrees.
  rows = [",".join(np.array(robot.JOINT_NAMES)[order])] + [",".join(f"{v:.6f}" for v in np.rad2deg(r[order]))
                                                           for r in q]
  path.write_text("\n".join(rows) + "\n")
  clip = io.load_csv(path, fps=fps, loop=True, degrees=True)
  assert clip.fps == 100.0 and clip.num_frames == 300 and clip.loop and clip.name == "mocap"
  ref, ref_v = dance.evaluate(np.arange(300) / 100.0)
  assert np.abs(clip.qpos - ref).max() < np.deg2rad(0.5)
  assert np.abs(clip.qvel - ref_v).max() < 0.1


def test_csv_short_loop_is_tiled_short_oneshot_rejected(tmp_path):
  q, _ = library.get("hip_wiggle").evaluate(np.arange(75) / 100.0)  # one 0.75 s cycle.
  path = tmp_path / "short.csv"
  io.save_csv(library.build_clip("hip_wiggle").replace(qpos=q, qvel=np.zeros_like(q)), path)
  tiled = io.load_csv(path, fps=100.0, loop=True)
  assert tiled.num_frames == 150 and tiled.loop
  np.testing.assert_allclose(tiled.qpos[75:], tiled.qpos[:75])
  with pytest.raises(MotionError, match=r"short.csv: field 'qpos': found 75 frames"):
    io.load_csv(path, fps=100.0, loop=False)


def test_csv_bad_inputs(tmp_path):
  path = tmp_path / "bad.csv"
  path.write_text(",".join(robot.JOINT_NAMES) + "\n" + ",".join(["0.1"] * 13 + ["abc"]) + "\n" * 2)
  with pytest.raises(MotionError, match=r"bad.csv: field 'row 2, column 'head_yaw''"):
    io.load_csv(path, fps=100.0)
  with pytest.raises(MotionError, match=r"bad.csv: field 'fps'"):
    io.load_csv(path, fps=None)


def test_speed_limit_report_and_fix_on_import(tmp_path):
  fast = library.build_clip("victory", speed=2.5)
  rep = speed_report(fast)
  assert not rep.ok and "RL_hip_pitch" in rep.describe() and rep.fit_factor == pytest.approx(1 / rep.max_ratio)
  path = io.save_npz(fast, tmp_path / "fast.npz")
  fixed = io.load_npz(path, fix_speed=True)
  assert speed_report(fixed).ok and fixed.num_frames > fast.num_frames
  assert main(["check", str(path)]) == 1
  assert main(["check", str(path), "--fix-speed", "--out", str(tmp_path / "slow.npz")]) == 0
  assert speed_report(io.load_npz(tmp_path / "slow.npz")).ok


def test_cli_list_plot_check_export(tmp_path, capsys):
  assert main(["list"]) == 0
  out = capsys.readouterr().out
  assert out.count("\n") == 35 and "rear_leg_alternate" in out and "aperiodic" in out
  png = tmp_path / "plot.png"
  assert main(["plot", "rear_leg_alternate", "--out", str(png), "--speed", "1.5"]) == 0
  assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
  good = io.save_npz(library.build_clip("bounce"), tmp_path / "bounce.npz")
  assert main(["check", str(good)]) == 0
  assert main(["export", "--out", str(tmp_path / "lib"), "--quiet"]) == 0
  files = sorted((tmp_path / "lib").iterdir())
  assert len(files) == 170 and all(f.suffix == ".npz" for f in files)
  back = io.load_npz(tmp_path / "lib" / "rear_leg_alternate_x0.75.npz")
  assert back.speed == 0.75 and back.num_frames == 600


def test_cli_module_runs(tmp_path):
  import subprocess
  import sys
  res = subprocess.run([sys.executable, "-m", "dfm_jax.motion", "check", str(tmp_path / "none.npz")],
                       capture_output=True, text=True, cwd=pathlib.Path(__file__).resolve().parents[1], timeout=60)
  assert res.returncode == 1 and "no such file" in res.stdout
