"""Retargeting: the worked example (a library dance recorded as a quadruped skeleton) comes back exactly, through the
CLI and into check; bad mappings and sources give the project's error naming the file and field."""

import json

import numpy as np
import pytest

from dfm_jax import robot
from dfm_jax.motion import MotionError, io, library, retarget
from dfm_jax.motion.__main__ import main


def test_worked_example_recovers_the_dance_and_passes_check(tmp_path, capsys):
  assert main(["retarget-example", "--out", str(tmp_path)]) == 0
  source, mapping = tmp_path / "side_sway_skeleton.npz", tmp_path / "quadruped_mapping.json"
  assert main(["retarget", str(source), "--map", str(mapping), "--out", str(tmp_path / "sway.npz")]) == 0
  clip = io.read(tmp_path / "sway.npz")
  d = library.get("side_sway")
  ref, _ = d.evaluate(np.arange(clip.num_frames) / 60.0)
  assert clip.fps == 60.0 and clip.loop and clip.num_frames == 180
  np.testing.assert_allclose(clip.qpos, ref, atol=1e-9)
  capsys.readouterr()
  assert main(["check", str(tmp_path / "sway.npz"), "--out", str(tmp_path / "sway100.npz")]) == 0
  assert io.read(tmp_path / "sway100.npz").num_frames == 300


def test_unmapped_joints_hold_home_and_limits_clamp(tmp_path):
  np.savez(tmp_path / "s.npz", fps=np.float64(50.0), elbow=np.linspace(0.0, 90.0, 60))
  mapping = {"degrees": True, "joints": {"FL_knee": {"source": "elbow", "sign": -1, "offset": 1.8,
                                                     "limits": [0.3, 1.0]}}}
  notes = []
  clip = retarget.retarget(tmp_path / "s.npz", mapping, notes=notes)
  knee = clip.qpos[:, robot.JOINT_NAMES.index("FL_knee")]
  assert knee[0] == pytest.approx(1.0) and knee[-1] == pytest.approx(0.3)  # 1.8 - 0..1.57 rad, clamped.
  np.testing.assert_allclose(clip.qpos[:, 0], robot.HOME_QPOS[0])
  assert notes and "hold their home angles" in notes[0]


@pytest.mark.parametrize("mapping, field", [
    ({"joints": {"tail": {"constant": 0.0}}}, "joints.tail"),
    ({"joints": {"FL_knee": {"source": "a", "constant": 1.0}}}, "joints.FL_knee"),
    ({"joints": {"FL_knee": {"rotation": "a", "euler": "YXZ", "axis": 5}}}, "joints.FL_knee"),
    ({"joints": {"FL_knee": {"source": "a", "sign": 2}}}, "joints.FL_knee.sign"),
    ({"joints": {"FL_knee": {"source": "a", "limits": [1, 0]}}}, "joints.FL_knee.limits"),
    ({"joints": {}, "speed": 2}, "mapping"),
])
def test_bad_mappings_name_the_field(tmp_path, mapping, field):
  path = tmp_path / "m.json"
  path.write_text(json.dumps(mapping))
  with pytest.raises(MotionError, match=f"m.json: field '{field}'"):
    retarget.load_mapping(path)


def test_bad_sources_name_the_channel(tmp_path, capsys):
  np.savez(tmp_path / "s.npz", fps=np.float64(50.0), elbow=np.zeros(60), bone=np.zeros((60, 4)))
  with pytest.raises(MotionError, match="s.npz: field 'knee'"):
    retarget.retarget(tmp_path / "s.npz", {"joints": {"FL_knee": {"source": "knee"}}})
  with pytest.raises(MotionError, match="s.npz: field 'bone': found zero or non-finite quaternions"):
    retarget.retarget(tmp_path / "s.npz", {"joints": {"FL_knee": {"rotation": "bone", "euler": "YXZ", "axis": 0}}})
  with pytest.raises(MotionError, match="FL_knee.*adjust that joint's sign, offset or limits"):
    retarget.retarget(tmp_path / "s.npz", {"joints": {"FL_knee": {"constant": 3.0}}})
  (tmp_path / "m.json").write_text("{not json")
  assert main(["retarget", str(tmp_path / "s.npz"), "--map", str(tmp_path / "m.json"), "--out",
               str(tmp_path / "o.npz")]) == 2
  assert "m.json: field 'file': found not JSON" in capsys.readouterr().err and not (tmp_path / "o.npz").exists()
