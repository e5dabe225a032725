"""bench_peer: the epoch arithmetic from wall-clock and the stand-in mesh for Playground's missing menagerie assets.
The entry point itself runs on the GPU machine (experiments/results/peer_bench/README.md)."""

import json

import mujoco
import pytest

from dfm_jax.experiments import bench_peer


def test_epoch_figures_from_wall_clock():
  # Epochs end at 10, 12 and 14 s, 100 env steps each; the evaluator took 1, 0.5 and 0.5 s of them.
  f = bench_peer.epoch_figures([10.0, 12.0, 14.0], [100, 200, 300], [1.0, 0.5, 0.5])
  assert f["end_to_end_env_steps_per_s"] == pytest.approx(300 / 14)
  assert f["steady_with_evals_env_steps_per_s"] == pytest.approx(200 / 4)
  assert f["training_env_steps_per_s"] == pytest.approx(200 / 3)
  assert f["startup_s"] == pytest.approx(8.0)
  assert f["eval_s_per_epoch"] == pytest.approx(0.5)


def test_stand_in_mesh_is_a_closed_box():
  xml = ('<mujoco><asset><mesh name="m" file="part.stl"/></asset>'
         '<worldbody><body><freejoint/><geom type="mesh" mesh="m"/></body></worldbody></mujoco>')
  m = mujoco.MjModel.from_xml_string(xml, {"part.stl": bench_peer._box_stl(0.02)})  # pylint: disable=protected-access
  assert m.nmesh == 1
  assert m.body_mass[1] == pytest.approx(1000 * 0.04 ** 3, rel=1e-4)  # default density, a 4 cm cube.


def test_our_side_takes_the_robot(monkeypatch, tmp_path, capsys):
  seen = []
  monkeypatch.setattr(bench_peer, "bench_dance", lambda impl, *a: seen.append(a[-1]) or {"impl": impl})
  assert bench_peer.main(["--out", str(tmp_path / "p"), "--tasks", "dance", "--backends", "jax", "--robot",
                          "mit_humanoid"]) == 0
  assert seen == ["mit_humanoid"]
  assert json.loads((tmp_path / "p" / "summary.json").read_text())["robot"] == "mit_humanoid"
  with pytest.raises(SystemExit) as e:
    bench_peer.main(["--out", str(tmp_path / "q"), "--robot", "mit_humanoid", "--tiny"])
  assert e.value.code == 2 and "--tiny" in capsys.readouterr().err and not (tmp_path / "q").exists()


def test_peer_tasks_run_playground_envs_or_are_skipped_naming_the_install(monkeypatch, tmp_path):
  ran = []
  monkeypatch.setattr(bench_peer, "bench_dance", lambda impl, *a: ran.append(("dance", impl)) or {"impl": impl})
  monkeypatch.setattr(bench_peer, "bench_peer", lambda task, impl, *a: ran.append((task, impl)) or {"impl": impl})
  monkeypatch.setattr(bench_peer, "have", lambda module: module != "warp")
  argv = ["--tasks", "go1", "berkeley", "dance", "--backends", "jax", "warp"]
  assert bench_peer.main(["--out", str(tmp_path / "p"), *argv]) == 0
  assert ran == [("go1", "jax"), ("berkeley", "jax"), ("dance", "jax")]
  summary = json.loads((tmp_path / "p" / "summary.json").read_text())
  assert [r["task"] for r in summary["runs"]] == ["go1", "berkeley", "dance"]
  assert summary["skipped"] == ["warp: the warp module does not import"]
  assert bench_peer.PEERS["berkeley"][0] == "BerkeleyHumanoidJoystickFlatTerrain"

  ran.clear()
  monkeypatch.setattr(bench_peer, "have", lambda module: module not in ("warp", "mujoco_playground"))
  assert bench_peer.main(["--out", str(tmp_path / "q"), *argv]) == 0
  assert ran == [("dance", "jax")]
  skipped = json.loads((tmp_path / "q" / "summary.json").read_text())["skipped"]
  assert [s.split(":")[0] for s in skipped] == ["warp", "go1", "berkeley"]
  assert all("pip install playground==0.2.0" in s for s in skipped[1:])
