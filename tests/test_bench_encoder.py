"""bench_encoder takes the robot: the PAE's input width, the library and the committed model are the robot's; the
timed runs themselves are GPU figures (experiments/RESULTS.md, "PAE training and the encoder")."""

import pytest

from dfm_jax.experiments import bench_encoder


@pytest.mark.parametrize("robot, joints, clips, model", [("aibo", 14, 170, "committed:dfm"),
                                                         ("mit_humanoid", 18, 42, "committed:mit_humanoid/dfm")])
def test_the_benchmark_encodes_the_robots_own_clips_with_its_committed_model(robot, joints, clips, model):
  args = bench_encoder.parse_args(["--robot", robot])
  assert args.config.state_dim == joints
  library = bench_encoder._clips(args)
  assert len(library) == clips and all(c.qpos.shape[1] == joints for c in library)
  loaded, source = bench_encoder._model(args, args.config, library)
  assert source == model and int(loaded.state_mean.shape[-1]) == joints
  other = bench_encoder.parse_args(["--robot", robot, "--window", "50"])  # another architecture: an untrained one
  assert bench_encoder._model(other, other.config, library)[1] == "untrained"


def test_synthetic_dances_are_refused_for_another_robot(capsys):
  with pytest.raises(SystemExit) as e:
    bench_encoder.parse_args(["--robot", "mit_humanoid", "--synthetic-dances", "4"])
  assert e.value.code == 2 and "--synthetic-dances" in capsys.readouterr().err
