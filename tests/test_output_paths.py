"""Outputs that cannot be written, or would overwrite something, are refused when the command line is read: a file
where a folder is wanted (or the reverse), a path under a file, an input overwritten by its own output, two inputs of
one name written to one file, a policy flag given another kind of folder."""

import argparse

import pytest

from dfm_jax import atomic
from dfm_jax.learning import policy as policy_lib
from dfm_jax.motion import gait_example, retarget
from dfm_jax.motion.__main__ import main as motion_main


def test_output_types_refuse_what_cannot_be_written(tmp_path):
  (tmp_path / "afile").write_text("x")
  assert atomic.output_folder(str(tmp_path / "new" / "run")) == tmp_path / "new" / "run"
  assert atomic.output_file(str(tmp_path / "new" / "b.npz")) == tmp_path / "new" / "b.npz"
  for check, value, says in [(atomic.output_folder, tmp_path / "afile", "a file is there, not a folder"),
                             (atomic.output_folder, tmp_path / "afile" / "run", "is a file, so nothing can be written"),
                             (atomic.output_file, tmp_path, "a folder is there, not a file"),
                             (atomic.output_file, tmp_path / "afile" / "b.npz", "is a file, so nothing can be")]:
    with pytest.raises(argparse.ArgumentTypeError, match=says):
      check(str(value))


def test_motion_commands_refuse_overwrites_and_bad_values_before_writing(tmp_path, capsys):
  source, mapping = retarget.write_example(tmp_path / "rex")
  before = source.read_bytes()
  assert motion_main(["retarget", str(source), "--map", str(mapping), "--out", str(source)]) == 2
  assert "would overwrite the input" in capsys.readouterr().err and source.read_bytes() == before
  gait_example.write_example(tmp_path / "a")
  (tmp_path / "b").mkdir()
  (tmp_path / "b" / "trot.npz").write_bytes((tmp_path / "a" / "trot.npz").read_bytes())
  argv = ["check", str(tmp_path / "a" / "trot.npz"), str(tmp_path / "b" / "trot.npz"), "--fix-speed"]
  assert motion_main([*argv, "--out-dir", str(tmp_path / "fixed")]) == 2
  assert "the same name as" in capsys.readouterr().err and not (tmp_path / "fixed").exists()
  assert motion_main([*argv[:2], "--fix-speed", "--out", str(tmp_path / "o.csv")]) == 2
  assert "expected a path ending in .npz" in capsys.readouterr().err and not (tmp_path / "o.csv").exists()
  assert motion_main(["retarget-example", "--out", str(tmp_path / "r2"), "--dance", "nosuch"]) == 2
  assert "option '--dance': found 'nosuch'" in capsys.readouterr().err and not (tmp_path / "r2").exists()
  for argv, says in [(["gait-example", "--out", str(tmp_path / "g"), "--seed", "-5"], "expected a non-negative"),
                     (["gait-example", "--out", str(source)], "a file is there, not a folder")]:
    with pytest.raises(SystemExit) as e:
      motion_main(argv)
    assert e.value.code == 2 and says in capsys.readouterr().err
  assert not (tmp_path / "g").exists()


def test_a_policy_flag_given_another_folder_says_which_to_pass(tmp_path):
  run = tmp_path / "run"
  (run / "policy").mkdir(parents=True)
  (run / "policy" / policy_lib.META_FILE).write_text("{}")
  (tmp_path / "pae").mkdir()
  (tmp_path / "pae" / "config.json").write_text("{}")
  assert policy_lib.folder_problem(run) == f"{run}: a run folder, not its policy; pass {run / 'policy'}"
  assert "a PAE model folder" in policy_lib.folder_problem(tmp_path / "pae")
  assert "no such folder" in policy_lib.folder_problem(tmp_path / "nowhere")
  assert "missing 'dance_env_config.json'" in policy_lib.folder_problem(run / "policy")
  assert policy_lib.folder_problem(policy_lib.committed_dir() / "dfm") is None
  (tmp_path / "unfinished" / "checkpoints").mkdir(parents=True)
  (tmp_path / "unfinished" / "config.json").write_text("{}")
  assert "training has not finished" in policy_lib.folder_problem(tmp_path / "unfinished")


def test_the_pieces_refuse_a_deepmimic_policy_and_a_pae_that_has_gone(tmp_path):
  import json  # pylint: disable=import-outside-toplevel
  import shutil  # pylint: disable=import-outside-toplevel
  from dfm_jax import readers  # pylint: disable=import-outside-toplevel
  from dfm_jax.experiments import pieces  # pylint: disable=import-outside-toplevel
  with pytest.raises(readers.FileFormatError, match=r"field 'conditioning': found 'deepmimic'; expected a DFM"):
    pieces.policy_and_pae(policy_lib.committed_dir() / "deepmimic", None)
  moved = shutil.copytree(policy_lib.committed_dir() / "dfm", tmp_path / "dfm")
  meta = json.loads((moved / policy_lib.META_FILE).read_text())
  (moved / policy_lib.META_FILE).write_text(json.dumps({**meta, "representation": f"path:{tmp_path / 'gone'}"}))
  with pytest.raises(readers.FileFormatError, match=r"policy_meta.json: field 'representation'.*--pae DIR"):
    pieces.policy_and_pae(moved, None)


def test_entry_points_refuse_outputs_and_policies_before_any_work(tmp_path, capsys):
  from dfm_jax.experiments import encode, evaluate, export_bundle  # pylint: disable=import-outside-toplevel
  (tmp_path / "afile").write_text("x")
  cases = [(evaluate.main, ["--out", str(tmp_path / "afile")], "argument --out"),
           (evaluate.main, ["--policy", str(tmp_path), "--out", str(tmp_path / "e")],
            "missing 'dance_env_config.json'"),
           (encode.main, ["--eval-only", "--out", str(tmp_path / "enc"), "--save-models", str(tmp_path / "afile")],
            "argument --save-models"),
           (export_bundle.main, ["--out", str(tmp_path)], "a folder is there, not a file")]
  for main, argv, says in cases:
    with pytest.raises(SystemExit) as e:
      main(argv)
    assert e.value.code == 2 and says in capsys.readouterr().err, argv
  assert sorted(p.name for p in tmp_path.iterdir()) == ["afile"]


def test_models_of_another_robot_or_for_deepmimic_are_refused_naming_the_flag(tmp_path, capsys):
  import jax  # pylint: disable=import-outside-toplevel
  from dfm_jax import representation as rep  # pylint: disable=import-outside-toplevel
  from dfm_jax.experiments import encode, train_dance  # pylint: disable=import-outside-toplevel
  model = rep.init_model(rep.PAEConfig(window=16, hidden=(8,), channels=4), jax.random.key(0))  # aibo's 14 joints
  for name in ("dfm", "fld"):
    rep.save_model(model, tmp_path / "models" / name, format="npz")
  with pytest.raises(SystemExit) as e:
    encode.main(["--eval-only", "--models-dir", str(tmp_path / "models"), "--robot", "mit_humanoid", "--out",
                 str(tmp_path / "enc")])
  err = capsys.readouterr().err
  assert e.value.code == 2 and "field 'config.state_dim': found 14; expected 18, the joints of --robot" in err, err
  with pytest.raises(SystemExit) as e:
    train_dance.main(["--conditioning", "deepmimic", "--models-dir", str(tmp_path / "models"), "--out",
                      str(tmp_path / "run")])
  assert e.value.code == 2 and "DeepMimic conditioning uses no PAE" in capsys.readouterr().err
  assert sorted(p.name for p in tmp_path.iterdir()) == ["models"]
