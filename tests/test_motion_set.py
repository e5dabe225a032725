"""Motion sets: a folder of mixed clips (lengths, loops, rates) as one input, and the reference table's padding and
mask for clips of different lengths."""

import jax.numpy as jnp
import numpy as np
import pytest

from dfm_jax import robot
from dfm_jax.learning import config as cfg_lib
from dfm_jax.learning import reference, tiny
from dfm_jax.motion import MotionError, check_clip, io, library, motion_set


def _user_folder(tmp_path):
  """A 1.48 s loop (.npz), a 1.93 s one-shot recorded at 60 Hz (.csv) and a 0.73 s one-shot (.npz)."""
  folder = tmp_path / "mine"
  folder.mkdir()
  sway = library.get("side_sway")
  q, v = sway.evaluate(np.arange(148) / 100.0 * (3.0 / 1.48))  # one 3 s cycle played in 1.48 s.
  io.save_npz(library.build_clip("side_sway").replace(qpos=q, qvel=v * 3.0 / 1.48, loop=True), folder / "gait.npz")
  q60, _ = library.get("greeting").evaluate(np.arange(117) / 60.0)
  (folder / "turn.csv").write_text("\n".join([",".join(robot.JOINT_NAMES)] +
                                             [",".join(f"{x:.7f}" for x in r) for r in q60]) + "\n")
  q, v = library.get("bounce").evaluate(np.arange(73) / 100.0)
  io.save_npz(library.build_clip("bounce").replace(qpos=q, qvel=v, loop=False), folder / "hop.npz")
  (folder / "README.txt").write_text("not a clip")
  return folder


def test_folder_of_mixed_clips_loads_as_one_set(tmp_path):
  folder = _user_folder(tmp_path)
  with pytest.raises(MotionError, match=r"hop.npz: field 'qpos': found 73 frames.*'hold'.*'mirror'"):
    motion_set.load_motion_set(folder, csv_fps=60.0)
  clips = motion_set.load_motion_set(folder, csv_fps=60.0, extend="hold")
  assert [c.name for c in clips] == ["gait", "hop", "turn"]
  assert [c.num_frames for c in clips] == [148, 100, 194] and [c.loop for c in clips] == [True, False, False]
  assert all(c.fps == 100.0 and check_clip(c) == [] for c in clips)
  both = motion_set.load_motion_set([folder / "gait.npz", folder / "turn.csv"], include_library=True,
                                    speeds=(1.0, 1.25), library_speeds=(1.0,), csv_fps=60.0)
  assert [c.name for c in both[:4]] == ["gait_x1", "gait_x1.25", "turn_x1", "turn_x1.25"]
  assert len(both) == 4 + len(library.dance_names()) and both[1].speed == pytest.approx(1.25, rel=0.02)
  assert "4 clips" in motion_set.describe(both[:4])


def test_bad_sets_are_refused_with_the_path(tmp_path):
  (tmp_path / "empty").mkdir()
  with pytest.raises(MotionError, match="empty: field 'folder': found no .npz or .csv files"):
    motion_set.load_motion_set(tmp_path / "empty")
  with pytest.raises(MotionError, match="nope: field 'file': found no such file or folder"):
    motion_set.load_motion_set([tmp_path / "nope"])
  io.save_npz(library.build_clip("bounce"), tmp_path / "bounce.npz")
  with pytest.raises(MotionError, match="named like library clips"):
    motion_set.load_motion_set(tmp_path / "bounce.npz", include_library=True)
  with pytest.raises(MotionError, match="csv_fps"):
    motion_set.load_motion_set(tmp_path / "bounce.npz", csv_fps=30.0)


def test_reference_table_pads_variable_lengths_and_masks_padding():
  loop, hold = tiny.synthetic_clips(2, 195)
  short_loop = tiny.SyntheticClip("short_loop", loop.qpos[:148], loop.qvel[:148], loop=True)
  short_hold = tiny.SyntheticClip("short_hold", hold.qpos[:120], hold.qvel[:120], loop=False)
  clips = [short_loop, short_hold, loop]
  table = reference.build_reference_table(clips, cfg_lib.DanceEnvConfig(conditioning="deepmimic"))
  assert table.q_ref.shape == (3, 195, 14) and list(np.asarray(table.length)) == [148, 120, 195]
  mask = np.asarray(reference.valid_mask(table))
  assert mask.sum(axis=1).tolist() == [148, 120, 195] and mask[1, 119] and not mask[1, 120]
  # Every frame, padding included, equals what frame_index reads for it, so padding never changes a reference.
  for c in range(3):
    idx = np.asarray(reference.frame_index(table, jnp.int32(c), jnp.arange(400)))
    src = [short_loop, short_hold, loop][c].qpos
    np.testing.assert_allclose(np.asarray(table.q_ref[c])[idx], src[idx], atol=1e-6)
  assert int(reference.frame_index(table, jnp.int32(0), 150)) == 2  # the 148-frame loop wraps at 148, not 195.
  assert int(reference.frame_index(table, jnp.int32(1), 150)) == 119  # the 120-frame one-shot holds frame 119.
  np.testing.assert_allclose(table.q_ref[0, 148:], short_loop.qpos[:47], atol=1e-6)  # a loop continues...
  np.testing.assert_allclose(table.q_ref[1, 120:], np.repeat(short_hold.qpos[-1:], 75, 0), atol=1e-6)  # ...a hold
  assert float(jnp.abs(table.qvel_ref[1, 120:]).max()) == 0.0  # rests.


def test_reference_table_encodes_each_clip_at_its_own_length():
  rep = tiny.standin_representation()
  loop = tiny.synthetic_clips(1, 195)[0]
  short = tiny.SyntheticClip("short", loop.qpos[:148], loop.qvel[:148], loop=True)
  table = reference.build_reference_table([short, loop], cfg_lib.DanceEnvConfig(conditioning="dfm"), model="standin",
                                          rep=rep)
  own = rep.encode_clip(None, short.qpos, True)
  np.testing.assert_allclose(table.phase[0, :148], own.phase, atol=1e-6)
  np.testing.assert_allclose(table.phase[0, 148:], own.phase[:47], atol=1e-6)
  np.testing.assert_allclose(table.q_star[0, :148], rep.reconstruct(None, own), atol=1e-6)


def test_train_dance_motions_loads_the_set_and_warns_before_compute(tmp_path, capsys):
  import argparse
  from dfm_jax import representation as rep
  from dfm_jax.experiments import train_dance
  folder = _user_folder(tmp_path)
  args = argparse.Namespace(motions=[folder], csv_fps=60.0, extend="hold", include_library=True, models_dir=None,
                            motions_share=None)
  lib = library.all_clips(speeds=(1.0,))[:3]
  clips, rows, model, name = train_dance.motion_inputs(args, lib, rep.load_committed("dfm"), "committed:dfm", "dfm")
  assert [c.name for c in clips] == ["gait", "hop", "turn"] + [c.name for c in lib] and name == "committed:dfm"
  assert rows == [0, 1, 2, 3, 4, 5]  # 3 clips beside 3: half the draws are the set's already.
  args.motions_share = 0.75
  assert train_dance.motion_inputs(args, lib, model, name, "dfm")[1] == [0, 1, 2] * 3 + [3, 4, 5]
  args.motions_share = None
  out = capsys.readouterr().out
  assert "motion set: 3 clips" in out and ("warning: the representation reconstructs" in out or "fine" in out)
  args.motions = [tmp_path / "nope"]
  with pytest.raises(SystemExit) as e:
    train_dance.motion_inputs(args, lib, model, name, "dfm")
  assert e.value.code == 2 and "nope: field 'file'" in capsys.readouterr().err
