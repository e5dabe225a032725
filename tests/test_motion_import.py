"""Importing a user's motion: the check command over many files, its fixes and their re-check, the short-clip
rule, refused flags, and a fuzz of corrupt or hostile files that must end in a clean MotionError, nothing written."""

import re
import zipfile

import numpy as np
import pytest
from numpy.lib import format as npy_format

from dfm_jax import robot
from dfm_jax.motion import MotionError, check_clip, io, library, processing, speed_report
from dfm_jax.motion.__main__ import main
from dfm_jax.motion.clip import oscillation_report


def _fields(clip, **changes):
  fields = dict(joint_names=np.array(clip.joint_names), fps=np.float64(clip.fps), qpos=clip.qpos, qvel=clip.qvel,
                name=np.array(clip.name), speed=np.float64(clip.speed), loop=np.bool_(clip.loop))
  fields.update(changes)
  return {k: v for k, v in fields.items() if v is not None}


def _csv_text(qpos):
  return "\n".join([",".join(robot.JOINT_NAMES)] + [",".join(f"{v:.6f}" for v in r) for r in qpos]) + "\n"


def _member_data_offset(raw, path, member):
  """Where an (uncompressed) member's bytes start: after its local header, whose name and extra lengths are at
  bytes 26..30 of it."""
  with zipfile.ZipFile(path) as zf:
    start = zf.getinfo(member).header_offset
  name_len, extra_len = (int.from_bytes(raw[start + k:start + k + 2], "little") for k in (26, 28))
  return start + 30 + name_len + extra_len


def _flip_member_byte(path, member):
  """Flips one data byte inside a member so that only its CRC-32 tells."""
  raw = bytearray(path.read_bytes())
  raw[_member_data_offset(raw, path, member) + 200] ^= 0xFF
  path.write_bytes(bytes(raw))


def _destroy_header(path, member):
  raw = bytearray(path.read_bytes())
  at = _member_data_offset(raw, path, member)
  raw[at:at + 16] = b"\x00garbage-header!"
  path.write_bytes(bytes(raw))


def _write_zip(path, members):
  """An .npz written by hand: {name: bytes or a callable writing into the open member}."""
  with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as zf:
    for name, data in members.items():
      with zf.open(name, "w", force_zip64=True) as f:
        data(f) if callable(data) else f.write(data)
  return path


def _npy(arr):
  import io as stdio
  buf = stdio.BytesIO()
  np.save(buf, arr)
  return buf.getvalue()


def _fuzz_cases(tmp_path, clip):
  """(kind, path, extra check flags, substring the message must hold); each file is built here."""
  q = clip.qpos
  cases = []

  def npz(kind, **changes):
    path = tmp_path / f"{kind}.npz"
    np.savez(path, **_fields(clip, **changes))
    return path

  p = npz("crc")
  _flip_member_byte(p, "qpos.npy")
  cases.append(("crc", p, [], "corrupt member"))
  p = npz("npy_header")
  _destroy_header(p, "qpos.npy")
  cases.append(("npy_header", p, [], "valid .npy header"))
  p = tmp_path / "truncated.npz"
  raw = npz("whole").read_bytes()
  p.write_bytes(raw[:len(raw) // 2])
  cases.append(("truncated", p, [], "unreadable"))
  cases.append(("fps_tiny", npz("fps_tiny", fps=np.float64(1e-5)), [], "between 1 and 1000"))
  cases.append(("fps_long", npz("fps_long", fps=np.float64(0.5)), [], "between 1 and 1000"))
  cases.append(("fps_string", npz("fps_string", fps=np.array("100")), [], "a number"))
  cases.append(("loop_string", npz("loop_string", loop=np.array("False")), [], "strings are not read as booleans"))
  zigzag = q.copy()
  zigzag[300:360, 4] = np.clip(zigzag[300:360, 4] + 0.3 * (-1.0) ** np.arange(60), robot.JOINT_LOWER[4],
                               robot.JOINT_UPPER[4])
  cases.append(("zigzag", npz("zigzag", qpos=zigzag, qvel=None), ["--fix-speed"], "frame-rate oscillation"))
  cases.append(("pickle", npz("pickle", qpos=np.array([{"evil": 1}], dtype=object)), [], "pickle"))
  cases.append(("qvel_strings", npz("qvel_strings", qvel=np.full(q.shape, "x")), [], "float array"))
  cases.append(("names_numeric", npz("names_numeric", joint_names=np.arange(14)), [], "string array"))
  p = tmp_path / "single.npz"
  with open(p, "wb") as f:
    np.save(f, q)
  cases.append(("single_npy", p, [], "not an archive"))
  header = {"descr": "<f8", "fortran_order": False, "shape": (10**9, 14)}
  p = _write_zip(tmp_path / "huge_header.npz", {
      "joint_names.npy": _npy(np.array(robot.JOINT_NAMES)), "fps.npy": _npy(np.float64(100.0)),
      "qpos.npy": lambda f: (npy_format.write_array_header_1_0(f, header), f.write(b"\0" * 64))})
  cases.append(("huge_header", p, [], "header declaring shape"))

  def zeros(f):
    chunk = b"\0" * 2**20
    f.write(npy_format.magic(1, 0))
    for _ in range(io.MAX_MEMBER_BYTES // 2**20 + 2):
      f.write(chunk)

  p = _write_zip(tmp_path / "zip_bomb.npz", {"joint_names.npy": _npy(np.array(robot.JOINT_NAMES)),
                                              "fps.npy": _npy(np.float64(100.0)), "qpos.npy": zeros})
  cases.append(("zip_bomb", p, [], "bytes uncompressed"))
  p = tmp_path / "latin1.csv"
  p.write_bytes(_csv_text(q[:120]).replace("head_yaw", "head_yäw").encode("latin-1"))
  cases.append(("non_utf8_csv", p, ["--fps", "100"], "not UTF-8"))
  p = tmp_path / "long_cell.csv"
  p.write_text(_csv_text(q[:120]).replace("\n", "\n" + "1" * 140_000 + "\n", 1))
  cases.append(("long_cell_csv", p, ["--fps", "100"], "malformed CSV record"))
  p = tmp_path / "nan.csv"
  nan = q[:120].copy()
  nan[5, 3] = np.nan
  p.write_text(_csv_text(nan))
  cases.append(("nan_csv", p, ["--fps", "100"], "non-finite"))
  p = tmp_path / "ragged.csv"
  p.write_text(_csv_text(q[:120]) + "0.1,0.2\n")
  cases.append(("ragged_csv", p, ["--fps", "100"], "cells"))
  p = tmp_path / "empty.csv"
  p.write_text("")
  cases.append(("empty_csv", p, ["--fps", "100"], "non-empty rows"))
  p = tmp_path / "slow_csv.csv"
  p.write_text(_csv_text(q[:120]))
  cases.append(("csv_fps_tiny", p, ["--fps", "1e-5"], "between 1 and 1000"))
  return cases


def test_fuzz_readers_give_a_clean_error_and_write_nothing(tmp_path, capsys):
  clip = library.build_clip("greeting")
  cases = _fuzz_cases(tmp_path, clip)
  assert len({kind for kind, *_ in cases}) >= 12
  for kind, path, flags, detail in cases:
    fps = float(flags[flags.index("--fps") + 1]) if "--fps" in flags else None
    with pytest.raises(MotionError) as err:
      io.load(path, fps=fps, fix_speed=True)
    assert str(path) in str(err.value) and detail in str(err.value), (kind, str(err.value))
    out = tmp_path / f"{kind}_out.npz"
    capsys.readouterr()
    assert main(["check", str(path), "--out", str(out)] + flags) == 1, kind
    text = capsys.readouterr().out
    assert str(path) in text and "Traceback" not in text and not out.exists(), (kind, text)
    assert not list(tmp_path.glob(f".{kind}_out*")), kind  # no temp file left either.


def test_check_many_files_one_line_each_and_exit_code(tmp_path, capsys):
  good = [io.save_npz(library.build_clip(n), tmp_path / f"{n}.npz") for n in ("bounce", "greeting")]
  bad = io.save_npz(library.build_clip("victory", speed=2.5), tmp_path / "fast.npz")
  assert main(["check", *map(str, good)]) == 0
  assert main(["check", *map(str, good), str(bad)]) == 1
  lines = capsys.readouterr().out.splitlines()
  status = [line for line in lines if not line.startswith(" ")]
  assert [s.split(": ")[1] for s in status[-4:-1]] == ["OK", "OK", "FAIL"] and status[-1] == "2 of 3 files passed"


def test_check_takes_folders_and_never_overwrites_its_input(tmp_path, capsys):
  for n in ("bounce", "greeting"):
    io.save_npz(library.build_clip(n), tmp_path / f"{n}.npz")
  assert main(["check", str(tmp_path)]) == 0
  assert capsys.readouterr().out.splitlines()[-1] == "2 of 2 files passed"
  assert main(["check", str(tmp_path), "--out-dir", str(tmp_path)]) == 2
  assert "would overwrite the input" in capsys.readouterr().err
  assert main(["check", str(tmp_path), "--out-dir", str(tmp_path / "fixed")]) == 0
  assert sorted(p.name for p in (tmp_path / "fixed").iterdir()) == ["bounce.npz", "greeting.npz"]


def test_fix_speed_prints_the_factor_it_applies_and_the_output_passes_its_own_recheck(tmp_path, capsys):
  fast = library.build_clip("victory", speed=4.0)
  # A user's 60 Hz export whose qvel came from another differencing scheme: replaced, with a note.
  src = fast.replace(fps=60.0, qvel=fast.qvel * 1.4)
  path = tmp_path / "fast60.npz"
  np.savez(path, **_fields(src))
  out = tmp_path / "fixed.npz"
  assert main(["check", str(path), "--fix-speed", "--out", str(out)]) == 0
  text = capsys.readouterr().out
  assert "note:" in text and "replaced by central differences" in text
  printed = [float(f) for f in re.findall(r"speed factor ([0-9.]+)", text)]
  assert len(printed) == 1, text  # one factor, the one applied.
  printed = printed[0]
  fixed = io.read(out)
  assert fixed.speed / src.speed == pytest.approx(printed, abs=5e-4)
  assert check_clip(fixed) == [] and speed_report(fixed).ok
  assert main(["check", str(out)]) == 0


def test_without_out_a_rejected_clip_is_never_ok_and_nothing_is_written(tmp_path, capsys):
  path = io.save_npz(library.build_clip("victory", speed=2.5), tmp_path / "fast.npz")
  assert main(["check", str(path), "--fix-speed"]) == 1
  text = capsys.readouterr().out
  assert ": FAIL:" in text and ": OK" not in text and "fixable: " in text and "--out" in text
  assert sorted(p.name for p in tmp_path.iterdir()) == ["fast.npz"]


def test_flags_that_do_not_apply_are_refused(tmp_path, capsys):
  npz = io.save_npz(library.build_clip("bounce"), tmp_path / "b.npz")
  csv = io.save_csv(library.build_clip("bounce"), tmp_path / "b.csv")
  for argv, words in ((["check", str(npz), "--fps", "30"], ["b.npz", "'--fps'", "own frame rate"]),
                      (["check", str(npz), "--degrees"], ["b.npz", "'--degrees'", "radians"]),
                      (["check", str(csv)], ["b.csv", "'--fps'", "not given"]),
                      (["check", str(npz), str(csv), "--fps", "100"], ["b.npz", "'--fps'"]),
                      (["check", str(npz), str(npz), "--out", str(tmp_path / "x.npz")], ["--out-dir"]),
                      (["check", str(npz), "--out", str(tmp_path)], [str(tmp_path), "existing directory"])):
    assert main(argv) == 2, argv
    err = capsys.readouterr().err
    assert err.startswith("error: ") and all(w in err for w in words), (argv, err)
  with pytest.raises(MotionError, match="b.npz: field 'fps'"):
    io.load(npz, fps=30.0)
  with pytest.raises(MotionError, match=f"{tmp_path}: field .out.: found an existing directory"):
    io.save_npz(library.build_clip("bounce"), tmp_path)


def _short(name="hip_wiggle", frames=75, loop=False):
  q, v = library.get(name).evaluate(np.arange(frames) / 100.0)
  return library.build_clip(name).replace(qpos=q, qvel=v, loop=loop, name="short")


def test_short_clip_rule_names_every_option_and_each_option_works(tmp_path, capsys):
  clip = _short()
  with pytest.raises(MotionError) as err:
    processing.prepare(clip)
  assert all(w in str(err.value) for w in ("75 frames", "'hold'", "'mirror'", "'tile'", "--extend", "--loop"))
  held = processing.prepare(clip, extend_mode="hold")
  assert held.num_frames == 100 and not held.loop and check_clip(held) == []
  np.testing.assert_allclose(held.qpos[:12], np.repeat(clip.qpos[:1], 12, 0))
  np.testing.assert_allclose(held.qpos[12:87], clip.qpos)
  mirrored = processing.prepare(clip, extend_mode="mirror")
  assert mirrored.loop and mirrored.num_frames >= 100 and check_clip(mirrored) == []
  np.testing.assert_allclose(mirrored.qpos[75:148], clip.qpos[-2:0:-1][:73])
  with pytest.raises(MotionError, match="'tile' for a clip with loop=False"):
    processing.prepare(clip, extend_mode="tile")
  # --loop works for .npz too: the stored loop=False is overridden, and the loop is tiled.
  path = io.save_npz(clip, tmp_path / "short.npz")
  assert main(["check", str(path), "--out", str(tmp_path / "o.npz")]) == 1
  assert "--extend hold" in capsys.readouterr().out and not (tmp_path / "o.npz").exists()
  assert main(["check", str(path), "--loop", "--out", str(tmp_path / "o.npz")]) == 0
  looped = io.read(tmp_path / "o.npz")
  assert looped.loop and looped.num_frames == 150
  assert main(["check", str(path), "--extend", "mirror", "--out", str(tmp_path / "m.npz")]) == 0
  assert main(["check", str(tmp_path / "m.npz")]) == 0


def test_loop_flag_and_stored_booleans(tmp_path):
  clip = library.build_clip("bounce")
  p = tmp_path / "int_loop.npz"
  np.savez(p, **_fields(clip, loop=np.int64(1)))
  assert io.read(p).loop is True
  assert io.read(p, loop=False).loop is False
  csv = io.save_csv(clip, tmp_path / "c.csv")
  assert io.read(csv, fps=100.0, loop=True).loop


def test_speed_check_sees_frame_to_frame_zigzag_and_names_frames():
  clip = library.build_clip("bounce")
  q = clip.qpos.copy()
  q[100:140, 7] = np.clip(q[100:140, 7] + 0.3 * (-1.0) ** np.arange(40), robot.JOINT_LOWER[7], robot.JOINT_UPPER[7])
  zig = clip.replace(qpos=q, qvel=clip.qvel)  # central differences of a zigzag are ~0; its steps are not.
  rep = speed_report(zig)
  assert not rep.ok and rep.worst_joint == robot.JOINT_NAMES[7] and rep.peak_speed[7] > 40
  problems = check_clip(zig)
  osc = [p for p in problems if "oscillation" in p]
  assert osc and robot.JOINT_NAMES[7] in osc[0] and "between frames 10" in osc[0]
  with pytest.raises(MotionError, match="frame-rate oscillation"):
    processing.prepare(zig, fix_speed=True)
  assert all(oscillation_report(c) is None for c in library.all_clips())  # no false alarm on designed motion.


def test_implausible_slow_down_is_refused():
  clip = library.build_clip("bounce")
  with pytest.raises(MotionError, match="degrees read as radians"):
    processing.fit_speed(clip.replace(qpos=np.clip(clip.qpos * 1, robot.JOINT_LOWER, robot.JOINT_UPPER),
                                      qvel=clip.qvel * 200))
