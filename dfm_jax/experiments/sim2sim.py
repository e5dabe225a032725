"""Sim-to-sim check: the exported controller drives the robot in plain MuJoCo (CPU, closed loop at 100 Hz; aibo: 4
physics steps of 2.5 ms, the MIT Humanoid: 2 of 5 ms) and should reach the tracking error of the same policy in MJX.

    python -m dfm_jax.experiments.sim2sim --out runs/sim2sim          # committed PAE, policy and bundle
    python -m dfm_jax.experiments.sim2sim --out runs/sim2sim-tiny --tiny --seconds 1 --dances head_bob
    python -m dfm_jax.experiments.sim2sim --out runs/sim2sim --set runtime.gravity_filter.time_constant_s=0.25
    python -m dfm_jax.experiments.sim2sim --robot mit_humanoid --bundle runs/h.npz --out runs/sim2sim-h

`--robot` picks the robot (default aibo) and with it the committed PAE, policy and bundle (another robot's bundle:
dfm_jax/inference/controllers/<robot>/dfm_dance.npz, from `export_bundle --robot <robot>`), the scene, the timing,
the default dances and the figure's joints; a --policy, --pae or --bundle of another robot is refused.
MuJoCo side: `runtime.DanceController` from the bundle, fed only from the model's sensors (joint positions and
velocities, the foot contact switches, the imu accelerometer and gyro), pinned to one CPU core (the step time is
the latency figure). MJX side: `DanceEnv` (noise off) with the brax policy and the env's precomputed reference.
Both start from the env's reset state at frame 0. Tracking error: mean |q - q_ref| (rad) over joints and steps
before a fall, q_ref the designed clip (the paper's Table IV measure). Tolerance (dfm_jax choice):
|MAE_mujoco - MAE_mjx| <= 0.01 rad + 20 % of MAE_mjx; MJX's contact model and the filtered gravity differ.
Outputs: summary.json (mujoco_mae_rad, mjx_mae_rad, control_step_ms, ...), per_dance.csv, tracking.png and
config.json (the controller's RuntimeConfig and the MJX env config). `--set runtime.FIELD=VALUE` changes the
controller's RuntimeConfig, which starts as the robot's (`RuntimeConfig.for_robot`: its robot.json's gravity
filter); the env config is the policy's own (changing it would break the MJX/MuJoCo parity).
"""

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):  # One core for the runtime's numpy.
  os.environ.setdefault(_var, "1")

from dfm_jax import xla_flags  # noqa: E402  before jax: XLA reads XLA_FLAGS once
xla_flags.set_defaults()

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import json  # noqa: E402
import pathlib  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from dfm_jax import atomic, motion, overrides, readers, robots  # noqa: E402
from dfm_jax.experiments import cli  # noqa: E402
from dfm_jax.experiments import pieces as pieces_lib  # noqa: E402
from dfm_jax.inference import runtime  # noqa: E402

TOLERANCE_ABS_RAD = 0.01
TOLERANCE_REL = 0.2


def parse_args(argv=None) -> argparse.Namespace:
  p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
  cli.add_out(p, "sim2sim")
  p.add_argument("--robot", default=robots.DEFAULT_ROBOT, choices=sorted(motion.LIBRARIES),
                 help="robots/<name>/: the robot, its committed PAE, policy and bundle, its dances")
  p.add_argument("--tiny", action="store_true", help="untrained tiny PAE + random policy (pipeline check only)")
  p.add_argument("--pae", type=pathlib.Path, default=None,
                 help="PAE model folder (default: the one the --policy was trained with, as its metadata records)")
  p.add_argument("--policy", type=pathlib.Path, default=None, help="policy folder (default: the robot's committed dfm)")
  p.add_argument("--bundle", type=pathlib.Path, default=None, help="controller bundle (default: the robot's committed)")
  p.add_argument("--dances", nargs="+", default=None,
                 help="dances of the bundle (default: robot.json's figures.sim2sim_dances)")
  p.add_argument("--speed", type=float, default=1.0)
  p.add_argument("--seconds", type=float, default=5.0, help="per dance (<= 5 s: the env's 6 s clips)")
  p.add_argument("--cpu", type=int, default=None, help="core to pin the MuJoCo loop to (default: the first allowed)")
  p.add_argument("--set", nargs="+", default=[], metavar="SECTION.FIELD=VALUE",
                 help="override any field of the controller's RuntimeConfig, e.g. runtime.speed_range=0.4,1.6 "
                      "runtime.gravity_filter.time_constant_s=0.25 (section: runtime)")
  args = p.parse_args(argv)
  try:
    base = runtime.RuntimeConfig.for_robot(robots.load_robot(args.robot))  # The robot's gravity filter, then --set.
    args.runtime_config = overrides.apply_all({"runtime": base}, args.set)["runtime"]
  except ValueError as e:
    p.error(str(e))
  if not args.tiny:
    problem = pieces_lib.robot_mismatch(args.robot, args.policy, args.pae)
    if problem:
      p.error(problem)
  args.dances = list(args.dances or motion.figure_dances(args.robot, "sim2sim_dances"))
  return args


def mjx_rollout(pieces, dances, speed: float, steps: int):
  """(env, table, q [D, steps, J], done [D, steps], reset states) of the policy in MJX, one env per dance."""
  from dfm_jax.learning import rollout as rollout_lib  # pylint: disable=import-outside-toplevel
  from dfm_jax.learning.env import DanceEnv  # pylint: disable=import-outside-toplevel
  from dfm_jax.learning.reference import build_reference_table  # pylint: disable=import-outside-toplevel
  cfg = pieces.env_config.replace(noise_level=0.0, episode_length=max(steps, 1))
  library = motion.library_for(cfg.robot)
  clips = [library.build_clip(name, speed, 6.0) for name in dances]
  table = build_reference_table(clips, cfg, pieces.model)
  env = DanceEnv(cfg, table)
  first, rest = rollout_lib.rollout(env, pieces.policy, np.arange(len(dances)), steps, record=_mjx_record)
  return env, table, rest["q"], rest["done"] > 0.5, first["qpos"], first["qvel"]


def _mjx_record(env, state) -> dict:
  """Joint positions, done, and the full qpos and qvel that a MuJoCo reset takes, of an MJX state."""
  data = state.pipeline_state
  return {"q": env.joint_state(data)[0], "done": state.done, "qpos": data.qpos, "qvel": data.qvel}


class MujocoRobot:
  """Plain-MuJoCo robot of `spec` (default aibo) reading the sensors a real one has: the scene's contact sensors
  `<foot>_contact` and `fall_<geom>` (robots.py), the MJCF's imu_accel and imu_gyro at the spec's imu site."""

  def __init__(self, scene_xml: str, spec: robots.RobotSpec | None = None):
    import mujoco  # pylint: disable=import-outside-toplevel
    self.mujoco = mujoco
    self.spec = spec = spec or robots.load_robot()
    self.model = mujoco.MjModel.from_xml_path(str(scene_xml))
    self.model.opt.timestep = spec.sim_dt
    self.data = mujoco.MjData(self.model)
    m = self.model

    need = lambda kind, name: robots.model_id(m, kind, name, scene_xml, spec.name)

    jid = [need(mujoco.mjtObj.mjOBJ_JOINT, n) for n in spec.joint_names]
    self.qadr = np.array([m.jnt_qposadr[j] for j in jid])
    self.dadr = np.array([m.jnt_dofadr[j] for j in jid])
    self.act = np.array([need(mujoco.mjtObj.mjOBJ_ACTUATOR, n) for n in spec.joint_names])
    sensor = lambda n: int(m.sensor_adr[need(mujoco.mjtObj.mjOBJ_SENSOR, n)])
    self.contact = np.array([sensor(f"{f}_contact") for f in spec.feet])
    self.fall = np.array([sensor(f"fall_{g}") for g in spec.fall_geoms])
    self.accel, self.gyro = sensor("imu_accel"), sensor("imu_gyro")
    self.imu_site = need(mujoco.mjtObj.mjOBJ_SITE, spec.imu_site)
    self.feet = np.array([need(mujoco.mjtObj.mjOBJ_GEOM, f) for f in spec.feet])
    self.home_key = need(mujoco.mjtObj.mjOBJ_KEY, "home")

  def reset(self, qpos: np.ndarray, qvel: np.ndarray) -> None:
    self.mujoco.mj_resetData(self.model, self.data)
    self.data.qpos[:], self.data.qvel[:] = qpos, qvel
    self.data.ctrl[self.act] = qpos[self.qadr]
    self.mujoco.mj_forward(self.model, self.data)

  def place(self, q: np.ndarray, qd: np.ndarray) -> None:
    """The home root pose with joints (q, qd), lowered so the lowest foot rests on the floor, as DanceEnv's resets
    place the robot (a start mid-dance, where no MJX reset state is at hand); a whole state (q [nq], qd [nv]), such
    as an MJX rollout recorded, is taken as it is."""
    if len(q) == self.model.nq:
      self.reset(q, qd)
      return
    mj, m, d = self.mujoco, self.model, self.data
    mj.mj_resetDataKeyframe(m, d, self.home_key)
    d.qvel[:] = 0.0
    d.qpos[self.qadr], d.qvel[self.dadr] = q, qd
    mj.mj_kinematics(m, d)
    d.qpos[2] -= np.min(d.geom_xpos[self.feet, 2]) - np.max(m.geom_size[self.feet, 0])
    d.ctrl[self.act] = q
    mj.mj_forward(m, d)

  def read(self) -> runtime.SensorReading:
    d = self.data
    return runtime.SensorReading(q=d.qpos[self.qadr].copy(), qd=d.qvel[self.dadr].copy(),
                                 foot_contact=(d.sensordata[self.contact] > 0.5).astype(np.float32),
                                 accel=d.sensordata[self.accel:self.accel + 3].copy(),
                                 gyro=d.sensordata[self.gyro:self.gyro + 3].copy(), imu_stamp=float(d.time))

  def step(self, targets: np.ndarray, substeps: int | None = None) -> None:
    self.data.ctrl[self.act] = targets
    for _ in range(substeps or self.spec.n_substeps):
      self.mujoco.mj_step(self.model, self.data)

  def fallen(self, tilt_limit: float) -> bool:
    up = self.data.site_xmat[self.imu_site].reshape(3, 3)[2, 2]
    return bool(np.any(self.data.sensordata[self.fall] > 0.5) or np.arccos(np.clip(up, -1, 1)) > tilt_limit)


def mujoco_rollout(bundle, scene_xml, dance, speed, steps, qpos0, qvel0, tilt_limit,
                   config: runtime.RuntimeConfig | None = None):
  """(q [steps, J], fallen [steps], step_ms [steps], gravity error [steps]) of the controller in MuJoCo (the
  bundle's robot; config None: `RuntimeConfig.for_robot` of it)."""
  sim = MujocoRobot(scene_xml, bundle.spec)
  sim.reset(qpos0, qvel0)
  controller = runtime.DanceController(bundle, config)
  controller.play(dance, speed=speed)
  qs, falls, ms, g_err = [], [], [], []
  for _ in range(steps):
    targets = controller.step(sim.read())
    ms.append(controller.status.step_ms)
    sim.step(targets)
    qs.append(sim.data.qpos[sim.qadr].copy())
    falls.append(sim.fallen(tilt_limit))
    true_g = -sim.data.site_xmat[sim.imu_site].reshape(3, 3)[2, :]
    g_err.append(float(np.arccos(np.clip(np.dot(true_g, controller.gravity.gravity), -1, 1))))
  return np.array(qs), np.array(falls), np.array(ms), np.array(g_err)


def scenario_commands(controller: runtime.DanceController, names, scenario: dict, k: int) -> None:
  """The commands of control step k >= 1 of a harder scenario (`transitions.harder_scenarios`), in the runtime's
  order, which `transitions.live_sequences` follows on the MJX side: A at its dance time tau0 and speeds[1] at step
  1, then speeds[k], then B from its beginning where k is the switch step. A refused command raises ValueError."""
  if k == 1:
    result = controller.play(names[scenario["a"]], speed=float(scenario["speeds"][1]), start_s=float(scenario["tau0"]))
  else:
    result = controller.set_speed(float(scenario["speeds"][k]))
    if result.accepted and k == scenario["switch_step"]:
      result = controller.play(names[scenario["b"]])
  if not result.accepted:
    raise ValueError(f"scenario {names[scenario['a']]} -> {names[scenario['b']]}, step {k}: the controller refused "
                     f"the command: {result.message}")


def scenario_rollouts(bundle, scene_xml, names, scenarios: list[dict], num_steps: int, q0: np.ndarray,
                      qd0: np.ndarray, tilt_limit: float, config: runtime.RuntimeConfig | None = None,
                      progress_every: int = 50) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
  """The exported controller in MuJoCo over `transitions`' harder scenarios (dicts with a, b, tau0, switch_step and
  speeds [num_steps + 1]; a and b index `names`; commands as `scenario_commands`): (q, qd [P, num_steps + 1, J],
  fallen [P, num_steps + 1], the full qpos [P, num_steps + 1, nq] for videos, and held [P], the steps the
  controller spent neither dancing nor in a transition, i.e. held on a fault), index k control step k and index 0
  the start pose (q0, qd0 [P, J], placed on the floor, or whole states [P, nq] and [P, nv]: `MujocoRobot.place`)."""
  sim = MujocoRobot(scene_xml, bundle.spec)
  shape = (len(scenarios), num_steps + 1)
  q, qd = np.zeros(shape + (bundle.spec.num_joints,)), np.zeros(shape + (bundle.spec.num_joints,))
  fallen = np.zeros(shape, bool)
  qpos = np.zeros(shape + (sim.model.nq,), np.float32)
  held = np.zeros(len(scenarios), int)
  t0 = time.time()
  for i, s in enumerate(scenarios):
    sim.place(q0[i], qd0[i])
    controller = runtime.DanceController(bundle, config)
    q[i, 0], qd[i, 0], qpos[i, 0] = sim.data.qpos[sim.qadr], sim.data.qvel[sim.dadr], sim.data.qpos
    for k in range(1, num_steps + 1):
      scenario_commands(controller, names, s, k)
      sim.step(controller.step(sim.read()))
      held[i] += controller.status.mode not in ("dancing", "transition")
      q[i, k], qd[i, k], qpos[i, k] = sim.data.qpos[sim.qadr], sim.data.qvel[sim.dadr], sim.data.qpos
      fallen[i, k] = sim.fallen(tilt_limit)
    if progress_every and ((i + 1) % progress_every == 0 or i + 1 == len(scenarios)):
      print(f"  MuJoCo: {i + 1}/{len(scenarios)} scenarios ({time.time() - t0:.0f} s)", flush=True)
  return q, qd, fallen, qpos, held


def tracking_mae(q: np.ndarray, q_ref: np.ndarray, fallen: np.ndarray) -> float:
  """Mean |q - q_ref| over joints and the steps before the first fall (all steps if none)."""
  first = int(np.argmax(fallen)) if fallen.any() else len(fallen)
  first = max(first, 1)
  return float(np.mean(np.abs(q[:first] - q_ref[:first])))


def _pin_to_one_core(cpu) -> tuple[int, set]:
  """Pins this process to one core; returns (core, the previous affinity to restore)."""
  allowed = set(os.sched_getaffinity(0))
  core = min(allowed) if cpu is None else cpu
  os.sched_setaffinity(0, {core})
  return core, allowed


def _mujoco_all(args, pieces, env, table, dances, steps, q_mjx, done_mjx, qpos0, qvel0):
  frames = np.arange(1, steps + 1)  # start frame 0: control step k tracks frame k (as DanceEnv.step)
  rows, all_ms = [], []
  for i, name in enumerate(dances):
    loop = bool(np.asarray(table.loop[i]))
    idx = np.mod(frames, table.num_frames) if loop else np.minimum(frames, table.num_frames - 1)
    q_ref = np.asarray(table.q_ref[i])[idx]
    q_mj, fall_mj, ms, g_err = mujoco_rollout(pieces.bundle, env.config.scene_xml, name, args.speed, steps,
                                              qpos0[i], qvel0[i], env.config.tilt_limit_rad, args.runtime_config)
    all_ms.append(ms[1:])  # the first call builds lazily-initialised numpy state
    rows.append({"dance": name, "mujoco_mae_rad": tracking_mae(q_mj, q_ref, fall_mj),
                 "mjx_mae_rad": tracking_mae(q_mjx[i], q_ref, done_mjx[i]),
                 "mujoco_fell": bool(fall_mj.any()), "mjx_fell": bool(done_mjx[i].any()),
                 "gravity_error_rad_mean": float(g_err.mean()), "step_ms_median": float(np.median(ms[1:]))})
    if i == 0:
      _plot(args.out / "tracking.png", name, q_ref, q_mj, q_mjx[i], pieces.bundle.spec)
  return rows, all_ms


def main(argv=None) -> int:
  args = parse_args(argv)
  try:
    pieces = pieces_lib.load(args.tiny, args.pae, args.policy, args.bundle, dances=tuple(args.dances),
                             robot=args.robot)
  except (FileNotFoundError, readers.FileFormatError, motion.MotionError) as e:
    print(f"error: {e}", file=sys.stderr)
    return 2
  dances = args.dances
  unknown = [d for d in dances if d not in pieces.bundle.dance_names]
  if unknown:
    print(f"error: --dances {unknown} not in the bundle; expected some of {pieces.bundle.dance_names}",
          file=sys.stderr)
    return 2
  steps = int(round(min(args.seconds, 5.0) / pieces.bundle.spec.ctrl_dt))
  args.out.mkdir(parents=True, exist_ok=True)
  t0 = time.time()
  env, table, q_mjx, done_mjx, qpos0, qvel0 = mjx_rollout(pieces, dances, args.speed, steps)
  print(f"MJX rollout: {len(dances)} dances x {steps} steps in {time.time() - t0:.1f} s")
  atomic.write_json(args.out / "config.json", {"runtime": dataclasses.asdict(args.runtime_config),
                                               "env": env.config.to_json(), "overrides": args.set})
  core, allowed = _pin_to_one_core(args.cpu)
  try:
    rows, all_ms = _mujoco_all(args, pieces, env, table, dances, steps, q_mjx, done_mjx, qpos0, qvel0)
  finally:
    os.sched_setaffinity(0, allowed)
  ms = np.concatenate(all_ms)
  mujoco_mae = float(np.mean([r["mujoco_mae_rad"] for r in rows]))
  mjx_mae = float(np.mean([r["mjx_mae_rad"] for r in rows]))
  tol = TOLERANCE_ABS_RAD + TOLERANCE_REL * mjx_mae
  summary = {
      "mujoco_mae_rad": mujoco_mae, "mjx_mae_rad": mjx_mae, "abs_difference_rad": abs(mujoco_mae - mjx_mae),
      "tolerance_rad": tol, "within_tolerance": abs(mujoco_mae - mjx_mae) <= tol,
      "tolerance_rule": f"|mujoco - mjx| <= {TOLERANCE_ABS_RAD} rad + {TOLERANCE_REL} * mjx",
      "control_step_ms": {"median": float(np.median(ms)), "p99": float(np.percentile(ms, 99)),
                          "max": float(ms.max()), "samples": int(ms.size), "cpu_core": core},
      "falls": {"mujoco": sum(r["mujoco_fell"] for r in rows), "mjx": sum(r["mjx_fell"] for r in rows)},
      "dances": dances, "speed": args.speed, "steps_per_dance": steps, "tiny_untrained": pieces.tiny,
      "sources": pieces.sources, "robot": args.robot,
  }
  _write(args.out, summary, rows)
  print(json.dumps({k: summary[k] for k in ("mujoco_mae_rad", "mjx_mae_rad", "within_tolerance",
                                             "control_step_ms")}, indent=1))
  return 0


def _plot(path, name, q_ref, q_mj, q_mjx, spec: robots.RobotSpec):
  t = np.arange(1, q_ref.shape[0] + 1) * spec.ctrl_dt
  joints = spec.figures.sim2sim_joints
  fig, axes = plt.subplots(len(joints), 1, figsize=(8, 2.5 * len(joints)), sharex=True, squeeze=False)
  axes = axes[:, 0]
  for ax, joint in zip(axes, joints):
    j = spec.joint_index(joint)
    ax.plot(t, q_ref[:, j], "k", label="reference")
    ax.plot(t, q_mj[:, j], label="MuJoCo + exported controller")
    ax.plot(t, q_mjx[:, j], "--", label="MJX + brax policy")
    ax.set_ylabel(f"{joint} [rad]")
  for ax in axes:  # A legend on every panel: each reads on its own.
    ax.legend(fontsize=8)
  axes[0].set_title(f"sim-to-sim: {name}")
  axes[-1].set_xlabel("time [s]")
  fig.tight_layout()
  fig.savefig(path, dpi=120)
  plt.close(fig)


def _write(out: pathlib.Path, summary: dict, rows: list[dict]) -> None:
  atomic.write_csv(out / "per_dance.csv", rows)
  atomic.write_json(out / "summary.json", summary)


if __name__ == "__main__":
  sys.exit(main())
