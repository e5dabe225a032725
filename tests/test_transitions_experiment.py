"""Transition experiment: metrics on known signals, references on hand-checked cases, a tiny end-to-end run."""

import json
import pathlib

import numpy as np
import pytest

from dfm_jax import robot
from dfm_jax.experiments import transitions as tr


def test_window_metrics_on_known_polynomial():
  """q = c t^3 on every joint: velocity 3 c t^2, jerk 6 c exactly (central differences are exact here)."""
  dt, c = 0.01, 2.0
  t = np.arange(300) * dt
  qd = np.broadcast_to((3 * c * t**2)[None, :, None], (2, 300, 14)).copy()
  qd[1, :, tr.measured_indices()[1]] *= -2.0  # pair 1: head yaw twice as fast, negative
  start = np.array([100, 150])
  m = tr.window_metrics(qd, dt, start, 50)
  np.testing.assert_allclose(m["jerk_peak_all"], [6 * c, 12 * c], rtol=1e-6)
  np.testing.assert_allclose(m["jerk_rms_head_pitch"], [6 * c, 6 * c], rtol=1e-6)
  # Peak velocity: the window's last step (t = 1.49 s and 1.99 s).
  np.testing.assert_allclose(m["velocity_peak_head_pitch"], 3 * c * np.array([1.49, 1.99]) ** 2, rtol=1e-9)
  np.testing.assert_allclose(m["velocity_peak_head"][1], 2 * 3 * c * 1.99**2, rtol=1e-9)
  ts = t[100:150]
  np.testing.assert_allclose(m["velocity_rms_head_yaw"][0], np.sqrt(np.mean((3 * c * ts**2) ** 2)), rtol=1e-9)


def test_reference_sequences_blend_and_switch():
  """Hard switch jumps to B's latents at t_s; interpolation starts at A's and reaches B's after 50 steps."""
  from dfm_jax.experiments import untrained
  from dfm_jax.learning.config import DanceEnvConfig
  from dfm_jax.learning.reference import build_reference_table
  from dfm_jax.motion import library
  model = untrained.tiny_pae()
  names = ("head_bob", "bounce")
  table = build_reference_table([library.build_clip(n, 1.0, 6.0) for n in names], DanceEnvConfig(), model)
  refs = tr.reference_sequences(model, table, [(0, 1, 120)], 200, robot.CTRL_DT)
  lat_i, lat_h = refs["latent_interpolation/latents"][0], refs["hard_switch/latents"][0]
  b0 = np.stack([np.asarray(getattr(table, f))[1, 0] for f in ("phase", "frequency", "amplitude", "offset")])
  np.testing.assert_allclose(lat_h[120], b0, atol=1e-6)
  np.testing.assert_allclose(lat_i[119], lat_h[119], atol=1e-6)  # before the switch: both A
  np.testing.assert_allclose(refs["alpha"][0, [119, 120, 169]], [0.0, 0.02, 1.0], atol=1e-6)
  np.testing.assert_allclose(lat_i[170:], lat_h[170:], atol=1e-5)  # after the blend: both B
  np.testing.assert_allclose(refs["q_ref"][0, 125], np.asarray(table.q_ref)[1, 5])


@pytest.mark.slow
def test_tiny_experiment_runs(tmp_path):
  rc = tr.main(["--out", str(tmp_path), "--tiny", "--pairs", "2", "--switch-range", "0.3", "0.4",
                "--seconds-after", "0.5"])
  assert rc == 0
  s = json.loads((tmp_path / "summary.json").read_text())
  for cond in ("latent_interpolation", "hard_switch", "deepmimic_hard_switch"):
    assert np.isfinite(s["peak_head_velocity"][cond]) and s["falls"][cond] in (0, 1, 2)
  assert "hard_switch_raw_q_ref" in s["reference_level"] and s["tiny_untrained"]
  assert (tmp_path / "fig7_transition.png").stat().st_size > 0
  assert (tmp_path / "per_pair.csv").read_text().count("\n") == 1 + 3 * 2


def test_missing_models_say_so(capsys, tmp_path):
  missing = tmp_path / "nothing_here"
  assert tr.main(["--out", str(tmp_path / "out"), "--pae", str(missing), "--policy", str(missing)]) == 2
  err = capsys.readouterr().err
  assert str(missing) in err and "python -m" in err
  assert not (tmp_path / "out").exists()


def test_aperiodic_frames_flag_a_one_off_accent_only():
  """A looping 10 s track: a 1 Hz sway everywhere (periodic), plus a one-off kick of one leg (4 joints) at 5 s."""
  t = np.arange(1000) / robot.MOTION_FPS
  q = np.broadcast_to(robot.HOME_QPOS, (1000, 14)) + 0.2 * np.sin(2 * np.pi * t)[:, None]
  assert not tr.aperiodic_frames(q, loop=True).any()
  kicked = q.copy()
  kicked[:, 4:8] += 0.8 * np.exp(-0.5 * ((t - 5.0) / 0.1) ** 2)[:, None]
  flags = tr.aperiodic_frames(kicked, loop=True)
  assert flags[500] and not flags[100] and not flags[900]


def test_harder_scenarios_cover_every_dance_and_sweep_tempo():
  from types import SimpleNamespace
  t = np.arange(300) / robot.MOTION_FPS
  tracks = [SimpleNamespace(name=f"d{i}", qpos=robot.HOME_QPOS + 0.1 * np.sin(2 * np.pi * (i + 1) * t)[:, None]
                            * np.ones(14), qvel=np.zeros((300, 14)), loop=True) for i in range(4)]
  scen = tr.harder_scenarios(tracks, 12, 0, 400, robot.CTRL_DT)
  switches = [s for s in scen if s["kind"] == "switch"]
  assert len(switches) == 12 and all(s["a"] != s["b"] for s in switches)
  assert sorted({s["a"] for s in switches}) == sorted({s["b"] for s in switches}) == [0, 1, 2, 3]
  u = sorted(s["switch_tau_a"] for s in switches if s["a"] == 0)  # three strata over the 3 s cycle
  assert [int(x) for x in u] == [0, 1, 2]
  ramp = next(s for s in scen if s["kind"] == "tempo_ramp")["speeds"]
  assert ramp[0] == ramp[-1] == 0.5 and ramp.max() == 1.5
  steps = next(s for s in scen if s["kind"] == "tempo_step")["speeds"]
  assert set(np.round(steps, 6)) == {0.5, 1.0, 1.5}
  assert len(scen) == 12 + 2 * 4


@pytest.mark.slow
def test_tiny_harder_benchmark_runs(tmp_path):
  rc = tr.main(["--out", str(tmp_path), "--tiny", "--harder", "--pairs", "6", "--seconds-after", "0.5",
                "--tempo-seconds", "1.0", "--sim2sim"])
  assert rc == 0
  s = json.loads((tmp_path / "summary.json").read_text())
  groups = s["groups"]
  for cond in ("latent_interpolation", "hard_switch", "deepmimic_hard_switch", tr.MUJOCO):
    g = groups[cond]["switch"]
    assert g["count"] == 6 and 0 <= g["falls_before_switch"] <= g["falls"] <= 6 and np.isfinite(g["velocity_peak_head"])
  for cond in ("latent_interpolation", "deepmimic_hard_switch", tr.MUJOCO):
    assert groups[cond]["tempo_ramp"]["count"] == groups[cond]["tempo_step"]["count"] == 3
  assert "tempo_ramp" not in groups["hard_switch"] and s["num_switches"] == 6
  assert (tmp_path / "fig7_aperiodic_switch.png").stat().st_size > 0
  assert (tmp_path / "per_scenario.csv").read_text().count("\n") == 1 + 12 + 6 + 12 + 12
  # The figure's switch in MuJoCo as a GIF, or the one line that says how to get it.
  assert ("gif" in s and pathlib.Path(s["gif"]).stat().st_size > 0) or "apt-get install -y lib" in s["gif_skipped"]
  assert s["mujoco_controller_held"]["steps"] >= 0
  # Every switch starts from its policy's own settled state: falls on the way there are counted per policy.
  assert sorted(s["settling_falls"]) == ["deepmimic", "dfm"] and all(0 <= v <= 6 for v in s["settling_falls"].values())
  assert json.loads((tmp_path / "config.json").read_text())["start"].startswith("settled")


def test_falls_before_the_switch_are_told_apart():
  """A fall in the source's lead-in (before the switch step) counts as a fall and as one before the switch; a fall
  after the switch, or in a tempo sweep, only as a fall."""
  n, j = 12, 14
  scen = [{"kind": "switch", "switch_step": 5}, {"kind": "switch", "switch_step": 5}, {"kind": "tempo_ramp",
                                                                                      "switch_step": -1}]
  fallen = np.zeros((3, n), bool)
  fallen[0, 3:] = fallen[1, 7:] = fallen[2, 2:] = True
  seqs = {"played": np.zeros((3, n, j))}
  m = tr._scenario_metrics(np.zeros((3, n, j)), np.zeros((3, n, j)), fallen, scen, seqs, 0.01, n - 1, "aibo")
  assert list(m["fell"]) == [True, True, True] and list(m["fell_before_switch"]) == [True, False, False]


def test_sim2sim_flag_needs_the_harder_benchmark_and_a_bundle(tmp_path, capsys):
  for extra, says in ((["--sim2sim"], "--sim2sim: with --harder only"),
                      (["--bundle", "b.npz"], "--bundle: only with --sim2sim"),
                      (["--harder", "--sim2sim", "--tiny", "--bundle", "b.npz"], "--bundle: only with --sim2sim"),
                      (["--harder", "--sim2sim", "--robot", "mit_humanoid"], "no committed bundle"),
                      (["--harder", "--sim2sim", "--policy", str(tmp_path)], "pass --bundle")):
    with pytest.raises(SystemExit):
      tr.parse_args(["--out", str(tmp_path / "o"), *extra])
    assert says in capsys.readouterr().err, extra


def test_the_runtime_started_mid_dance_follows_the_harder_benchmarks_reference():
  """The exported controller's q* under the harder scenarios (a start mid-dance, the switch, tempo steps) is the
  live reference's that the MJX side tracks: the MuJoCo condition measures the same reference."""
  from dfm_jax.experiments import sim2sim, untrained
  from dfm_jax.inference import runtime
  from dfm_jax.learning import live_reference
  bundle, model, _ = untrained.tiny_bundle()
  names = bundle.dance_names
  dt, num_steps = robot.CTRL_DT, 130
  live = live_reference.from_tracks(model, bundle.dances)
  scen = tr.harder_scenarios(bundle.dances, 6, 0, num_steps, dt)
  inside = max((s for s in scen if s["kind"] == "switch"), key=lambda s: s["tau0"])  # A started well into its dance
  scen = [inside, next(s for s in scen if s["kind"] == "tempo_step")]
  assert inside["tau0"] > 0.5
  seqs = tr.live_sequences(live, scen, num_steps, dt, blend=True)
  spec = bundle.spec
  home = np.asarray(bundle.header["home_qpos"], np.float32)
  # Readings that move a little, as a live robot's do (bit-identical ones for 1 s are a dead sensor to the runtime).
  reading = lambda k: runtime.SensorReading(home + 1e-4 * (k % 5), np.zeros(spec.num_joints), np.ones(len(spec.feet)),
                                            np.array([0.0, 0.0, 9.81]), np.zeros(3))
  for i, s in enumerate(scen):
    controller = runtime.DanceController(bundle)
    for k in range(1, num_steps + 1):
      sim2sim.scenario_commands(controller, names, s, k)  # What sim2sim.scenario_rollouts sends at step k.
      controller.step(reading(k))
      assert controller.status.mode in ("dancing", "transition"), controller.status
      np.testing.assert_allclose(controller.q_star, seqs["q_star"][i, k], atol=2e-4, err_msg=f"scenario {i}, k {k}")
      assert controller.status.tau == pytest.approx(float(seqs["tau"][i, k]), abs=1e-4)
  with pytest.raises(ValueError, match="refused the command"):
    sim2sim.scenario_commands(runtime.DanceController(bundle), names, {**scen[0], "tau0": float("inf")}, 1)


def test_reference_sequences_of_a_motion_set_play_each_clip_at_its_own_length():
  """A user's 148-frame loop wraps at 148 and a 120-frame one-shot holds its last frame, not the table's 195."""
  from dfm_jax.experiments import untrained
  from dfm_jax.learning import tiny
  from dfm_jax.learning.config import DanceEnvConfig
  from dfm_jax.learning.reference import build_reference_table
  loop, hold, full = tiny.synthetic_clips(3, 195)
  clips = [tiny.SyntheticClip("short_loop", loop.qpos[:148], loop.qvel[:148], loop=True),
           tiny.SyntheticClip("short_hold", hold.qpos[:120], hold.qvel[:120], loop=False), full]
  model = untrained.tiny_pae()
  table = build_reference_table(clips, DanceEnvConfig(), model)
  refs = tr.reference_sequences(model, table, [(0, 1, 280)], 300, robot.CTRL_DT)
  # Step 250 is past the table's 195 frames: A's own loop gives frame 250 - 148 = 102 (a wrap at 195 would give 55).
  np.testing.assert_allclose(refs["q_ref"][0, 250], clips[0].qpos[102], atol=1e-6)
  np.testing.assert_allclose(refs["q_ref"][0, 300], clips[1].qpos[20], atol=1e-6)  # B from its start at the switch.
  assert refs["frame"][0, 250] == 102 and refs["frame"][0, 300] == 20
  refs = tr.reference_sequences(model, table, [(2, 1, 10)], 300, robot.CTRL_DT)
  np.testing.assert_allclose(refs["q_ref"][0, 300], clips[1].qpos[119], atol=1e-6)  # B (frame 290) holds its last.
  assert refs["frame"][0, 300] == 119


def test_motions_flag_refuses_what_it_cannot_do(tmp_path, capsys):
  from dfm_jax.motion import io, library
  for extra in (["--harder"], ["--tiny"]):
    with pytest.raises(SystemExit):
      tr.parse_args(["--out", str(tmp_path / "o"), "--motions", str(tmp_path), *extra])
    assert "--motions: with the plain switch benchmark only" in capsys.readouterr().err
  with pytest.raises(SystemExit):
    tr.parse_args(["--out", str(tmp_path / "o"), "--extend", "hold"])
  assert "only with --motions" in capsys.readouterr().err
  io.save_npz(library.build_clip("bounce"), tmp_path / "bounce.npz")
  with pytest.raises(SystemExit):
    tr.main(["--out", str(tmp_path / "o"), "--motions", str(tmp_path / "bounce.npz")])
  assert "a switch needs two" in capsys.readouterr().err and not (tmp_path / "o").exists()


def test_settling_reaches_each_start_from_the_dances_beginning():
  """A switch scenario starts where its source dance, played from its beginning, is at the scenario's start (one
  cycle on for a start before the beginning); a tempo sweep starts at the beginning."""
  scen = [{"a": 0, "tau0": 1.25, "switch_step": 100}, {"a": 1, "tau0": -0.5, "switch_step": 100},
          {"a": 1, "tau0": 0.0, "switch_step": 100}, {"a": 0, "tau0": 0.0, "switch_step": -1}]
  np.testing.assert_array_equal(tr.settling_steps(scen, np.array([3.0, 2.0]), 0.01), [125, 150, 0, 0])
