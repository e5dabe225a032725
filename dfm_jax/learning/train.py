"""PPO (`lean_ppo`) on the dance env with a run folder, checkpoints and resume.

Run folder: `config.json` (env, PPO, clips, representation), `metrics.csv`, `tb/` (TensorBoard), `checkpoints/<step>/`
(each a policy folder, see `policy.py`, whose `policy_meta.json` also holds the epoch's metrics row), `policy/` (the
last checkpoint), `summary.json`.

Resume restores the normaliser and the policy and value params of the last checkpoint but restarts the optimiser
state and the adaptive learning rate. A resumed run counts the steps of its last checkpoint as an offset, trains only
the remaining epochs (same epoch size, so the same compiled program), and ends at the same total step count as an
uninterrupted run. metrics.csv keeps the rows up to that checkpoint and rebuilds any that a kill lost (a kill after a
checkpoint, before its row was written) from the checkpoints' own records. Asked for more steps (a larger
ppo.num_timesteps, nothing else changed), a run trains on from its last checkpoint to the new total.

Divergence: an epoch with a non-finite loss, gradient or parameter ends the run with `TrainingError`; its checkpoint
is not written, so the last checkpoint and `policy/` stay the last good ones.
"""

import csv
import dataclasses
import hashlib
import json
import pathlib
import time
from typing import Any, Callable, Optional

import jax
import jax.monitoring
import numpy as np

from dfm_jax.learning import lean_ppo
from dfm_jax.learning import policy as policy_lib
from dfm_jax.learning.config import (ConfigError, DanceEnvConfig, NetworkConfig, PPOConfig, plan_epochs,
                                     reset_pool_for, resolve_physics_impl)
from dfm_jax.learning.env import DanceEnv, wrap_for_training
from dfm_jax.learning.reference import ReferenceTable

CONFIG_FILE = "config.json"
METRICS_FILE = "metrics.csv"
IMITATION_GOAL = 0.9  # DFM: the curricula start once the imitation reward passes 0.9.
ROW_KEY = "metrics"  # The checkpoint's metrics row in its policy_meta.json.


_COMPILE_EVENTS = ("/jax/core/compile/jaxpr_trace_duration", "/jax/core/compile/jaxpr_to_mlir_module_duration",
                   "/jax/core/compile/backend_compile_duration")
_compile_seconds = [0.0]  # Tracing, lowering and XLA compilation in this process so far (all threads).


def _count_compile_time(event: str, duration_s: float, **_) -> None:
  if event in _COMPILE_EVENTS:
    _compile_seconds[0] += duration_s


jax.monitoring.register_event_duration_secs_listener(_count_compile_time)


class TrainingError(RuntimeError):
  """Training cannot go on (a non-finite loss, gradient or parameter); the message names the step, the likely cause
  and the checkpoint that was kept."""


class _StopTraining(Exception):
  """Raised after a checkpoint to end the loop early (time limit, imitation goal); the run can be resumed."""


def _read_rows(path: pathlib.Path, up_to: int) -> list[dict[str, str]]:
  """metrics.csv's rows with step <= up_to; a torn or malformed row (a kill mid-write) is dropped."""
  if not path.exists():
    return []
  rows = []
  with path.open(newline="") as f:
    for row in csv.DictReader(f):
      try:
        step = float(row["step"])
      except (KeyError, TypeError, ValueError):
        continue
      if None not in row.values() and None not in row and step <= up_to:
        rows.append(row)
  return rows


def _checkpoint_rows(checkpoints: pathlib.Path, up_to: int) -> dict[int, dict[str, Any]]:
  """{step: metrics row} from the checkpoints' policy_meta.json (those that hold one), steps <= up_to."""
  rows = {}
  for folder in sorted(checkpoints.glob("[0-9]" * 12)):
    meta_path = folder / policy_lib.META_FILE
    if int(folder.name) <= up_to and meta_path.exists():
      try:
        row = json.loads(meta_path.read_text()).get(ROW_KEY)
      except (json.JSONDecodeError, AttributeError):
        continue
      if isinstance(row, dict):
        rows[int(folder.name)] = row
  return rows


def logged_name(key: str) -> str:
  """The metrics.csv / TensorBoard column of a metric: the env's reward terms are raw, before their scale and dt
  (env.py), so their columns say `raw` (`episode/reward/raw/joint_acceleration`)."""
  for prefix in ("episode/reward/", "eval/episode_reward/"):
    if key.startswith(prefix):
      return f"{prefix}raw/{key[len(prefix):]}"
  return key


class RunLogger:
  """metrics.csv + TensorBoard + progress lines with env steps/s and an ETA, both without compilation time."""

  def __init__(self, run_dir: pathlib.Path, total_steps: int, start_step: int, print_fn: Callable[[str], None]):
    from tensorboardX import SummaryWriter  # pylint: disable=import-outside-toplevel
    self._csv_path = run_dir / METRICS_FILE
    self._writer = SummaryWriter(str(run_dir / "tb"))
    self._total = total_steps
    self._print = print_fn
    self._t0 = self._t_last = time.time()
    self._start = self._step_last = start_step
    self.initial_eval: dict[str, float] = {}  # The evaluation of the starting policy (run_evals only).
    self.rows: list[dict[str, float]] = []
    # Rows of the interrupted run up to the resumed checkpoint, and those that only its checkpoints recorded.
    old = {int(float(r["step"])): r for r in _read_rows(self._csv_path, start_step)} if start_step else {}
    if start_step:
      for step, row in _checkpoint_rows(run_dir / "checkpoints", start_step).items():
        old.setdefault(step, row)
    self._old = [old[k] for k in sorted(old)]

  def row(self, step: int, metrics: dict[str, float], compile_s: float) -> dict[str, float]:
    """The epoch's metrics row; `compile_s`: the seconds of the epoch spent compiling, left out of its speed."""
    now = time.time()
    steady = max(now - self._t_last - compile_s, 1e-9)
    sps = (step - self._step_last) / steady
    self._t_last, self._step_last = now, step
    length = metrics.get("episode/length", float("nan"))
    row = {"step": step, "wall_s": now - self._t0, "env_steps_per_s": sps, "compile_s": compile_s,
           "episode_length": length, "episode_reward": metrics.get("episode/sum_reward", float("nan")),
           "imitation_per_step": metrics.get("episode/reward/joint_pos_imitation", float("nan")) / length}
    row.update({logged_name(k): float(v) for k, v in metrics.items()
                if k not in ("episode/sps", "episode/count")})
    return row

  def write(self, row: dict[str, float]) -> None:
    self.rows.append(row)
    self._write_csv()
    for k, v in row.items():
      if k != "step" and np.isfinite(v):
        self._writer.add_scalar(k, v, row["step"])
    self._writer.flush()
    sps = row["env_steps_per_s"]
    eta = (self._total - row["step"]) / sps if sps > 0 else float("inf")
    self._print(f"step {row['step']:>11,d}/{self._total:,d}  {sps:9.0f} env steps/s  reward/episode "
                f"{row['episode_reward']:8.3f}  imitation/step {row['imitation_per_step']:.3f}  "
                f"len {row['episode_length']:6.1f}  ETA {eta / 60:6.1f} min"
                + (f"  (compiled {row['compile_s']:.0f} s)" if row["compile_s"] >= 1 else ""))

  def _write_csv(self) -> None:
    rows = self._old + self.rows
    keys = list(dict.fromkeys(k for r in rows for k in r))
    tmp = self._csv_path.with_suffix(".tmp")
    with tmp.open("w", newline="") as f:
      w = csv.DictWriter(f, fieldnames=keys, restval="")
      w.writeheader()
      w.writerows(rows)
    tmp.rename(self._csv_path)

  def close(self) -> None:
    self._writer.close()


def _run_config(env_cfg: DanceEnvConfig, ppo: PPOConfig, network: NetworkConfig, clip_names: list[str],
                representation: str) -> dict:
  return {"env": env_cfg.to_json(), "ppo": ppo.to_json(), "network": network.to_json(), "clips": clip_names,
          "representation": representation}


def _prepare_run_dir(run_dir: pathlib.Path, config: dict) -> int:
  """Creates the run folder or checks that an existing one has the same config; returns the resume offset.

  The saved sections are read back through their dataclasses, so a folder saved before a field was added (which
  then holds the field's default) still resumes."""
  run_dir.mkdir(parents=True, exist_ok=True)
  path = run_dir / CONFIG_FILE
  if path.exists():
    try:
      saved = json.loads(path.read_text())
    except json.JSONDecodeError as e:
      raise ConfigError(f"{path}: not JSON ({e}); expected the run's config: use a new --out folder") from None
    for name, cls in (("env", DanceEnvConfig), ("ppo", PPOConfig), ("network", NetworkConfig)):
      if isinstance(saved.get(name), dict):
        saved[name] = cls.from_json(saved[name], f"{path}: {name}").to_json()
    if saved != config and not _only_more_steps(saved, config):
      diff = sorted(k for k in set(saved) | set(config) if saved.get(k) != config.get(k))
      raise ConfigError(f"{path}: run folder holds a different config (sections {diff} differ); expected the same "
                        "config to resume (ppo.num_timesteps alone may grow, to train on), or use a new --out folder")
  latest = policy_lib.latest_checkpoint(run_dir / "checkpoints")
  offset = latest[0] if latest else 0
  # A new folder, or more steps asked than the run has trained: the config on disk becomes this one.
  if not path.exists() or (saved != config and config["ppo"]["num_timesteps"] > offset):
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(config, indent=2, sort_keys=True))
    tmp.rename(path)
  return offset


def _only_more_steps(saved: dict, config: dict) -> bool:
  """Whether the two run configs differ in ppo.num_timesteps alone (a finished run asked to train on)."""
  if not (isinstance(saved.get("ppo"), dict) and isinstance(config.get("ppo"), dict)):
    return False
  return {**saved, "ppo": {**saved["ppo"], "num_timesteps": config["ppo"]["num_timesteps"]}} == config


def check_config(env_cfg: DanceEnvConfig, ppo: PPOConfig) -> tuple[DanceEnvConfig, str]:
  """The checks across fields and devices, before anything is written or compiled; returns the env config as
  training runs it (physics backend resolved, reset pool sized) and the line that says which physics."""
  if ppo.episode_length != env_cfg.episode_length:
    raise ConfigError(f"PPOConfig.episode_length = {ppo.episode_length} differs from DanceEnvConfig.episode_length "
                      f"= {env_cfg.episode_length}; set both (env.episode_length sets both)")
  if not env_cfg.auto_reset:
    raise ConfigError("DanceEnvConfig.auto_reset = False is for evaluation envs (train builds its own); training "
                      "needs ended envs to restart: remove env.auto_reset=false")
  lean_ppo.check_devices(ppo)
  env_cfg, physics = resolve_physics_impl(env_cfg)
  devices = jax.local_device_count()
  if env_cfg.reset_pool_refill == "iteration":
    env_cfg = reset_pool_for(env_cfg, ppo.num_envs, devices)
    if env_cfg.reset_pool_size % devices:
      raise ConfigError(f"DanceEnvConfig.reset_pool_size = {env_cfg.reset_pool_size} does not split over the "
                        f"{devices} local devices; set env.reset_pool_size to a multiple of {devices} (or 0)")
  if env_cfg.physics_impl == "warp":  # MJX-Warp sizes its batch-wide contact buffer for warp_max_envs envs.
    pool = env_cfg.reset_pool_size if env_cfg.reset_pool_refill == "iteration" else 0  # One batch of P resets.
    envs = max(ppo.num_envs, ppo.num_eval_envs if ppo.run_evals else 0, pool)
    if envs > env_cfg.warp_max_envs:
      raise ConfigError(f"DanceEnvConfig.warp_max_envs = {env_cfg.warp_max_envs} is below the {envs} envs of "
                        f"ppo.num_envs / ppo.num_eval_envs / env.reset_pool_size; set env.warp_max_envs={envs}")
    if jax.device_count() > 1:
      raise ConfigError(f"DanceEnvConfig.physics_impl = 'warp' runs on one device; found {jax.device_count()}. "
                        "Set env.physics_impl=jax, or show one GPU (CUDA_VISIBLE_DEVICES=0)")
  return env_cfg, physics


def _program_key(env_cfg: DanceEnvConfig, table: ReferenceTable, network: NetworkConfig) -> tuple[str, str, str]:
  """What the training programs depend on besides the PPO config: env, reference table contents, networks."""
  digest = hashlib.sha256()
  for field in dataclasses.fields(table):
    value = np.asarray(getattr(table, field.name))
    digest.update(f"{field.name}{value.shape}{value.dtype}".encode())
    digest.update(np.ascontiguousarray(value).tobytes())
  return json.dumps(env_cfg.to_json(), sort_keys=True), digest.hexdigest(), json.dumps(network.to_json())


def _divergence_message(error: lean_ppo.NonFiniteError, offset: int, ppo: PPOConfig, run_dir: pathlib.Path) -> str:
  latest = policy_lib.latest_checkpoint(run_dir / "checkpoints")
  kept = (f"the last good checkpoint, step {latest[0]:,d}, is kept in {latest[1]}" if latest else
          "no checkpoint was written")
  return (f"training diverged: non-finite {', '.join(error.what)} in the epoch ending at env step "
          f"{offset + error.step:,d}; {kept}, and nothing of the diverged epoch was saved. Likely cause: "
          f"ppo.learning_rate = {ppo.learning_rate:g} too high (FLD's 1e-3 is the default; "
          f"ppo.learning_rate_schedule={ppo.learning_rate_schedule}), or a reward scale (env.reward_scales.*) too "
          "large; lower it and train in a new --out folder")


def train(run_dir: pathlib.Path, env_cfg: DanceEnvConfig, ppo: PPOConfig, table: ReferenceTable,
          clip_names: list[str], representation: str = "", print_fn: Callable[[str], None] = print,
          max_epochs: Optional[int] = None, network: NetworkConfig = NetworkConfig(),
          time_limit_s: Optional[float] = None, stop_at_imitation: Optional[float] = None,
          init_params: Optional[Any] = None, live: Optional[Any] = None) -> dict[str, Any]:
  """Trains (or resumes) PPO in `run_dir`; returns and writes the summary.

  `max_epochs` stops early (tests of resume: simulates a killed run). `time_limit_s` stops after the last epoch
  that is expected to end within that many seconds of the start (a fixed device-time budget); the summary says so
  and re-running with the same folder trains the remaining epochs. `stop_at_imitation` ends training after the
  first epoch whose imitation reward per step reaches it (DFM's 0.9 gate before a curriculum). `init_params`
  (brax's [normaliser, policy, value]) start a fresh run, e.g. a curriculum from its imitation policy; a run
  folder with checkpoints resumes from them instead. `live` (live_reference.LiveReference) serves the envs where
  env_cfg.live_reference (dance switches and tempo changes in training). Raises ConfigError (before the run folder is
  made) for configs that do not fit together, TrainingError when training diverges.
  """
  env_cfg, physics = check_config(env_cfg, ppo)
  run_dir = pathlib.Path(run_dir).resolve()  # orbax writes only to absolute paths.
  offset = _prepare_run_dir(run_dir, _run_config(env_cfg, ppo, network, clip_names, representation))
  plan = plan_epochs(ppo)
  done_epochs = offset // plan.epoch_steps
  epochs = plan.num_epochs - done_epochs if max_epochs is None else min(max_epochs, plan.num_epochs - done_epochs)
  finished = finished_summary(run_dir)
  if finished is not None and finished["env_steps"] >= plan.total_steps:
    print_fn(f"run folder {run_dir} already finished: {finished['env_steps']:,d} env steps, imitation reward "
             f"{finished['imitation_reward']:.3f} per step (summary.json); nothing trained, nothing written. A larger "
             "--num-timesteps trains it on; a new --out starts another run")
    return finished
  print_fn(f"run folder: {run_dir.resolve()}")
  print_fn(physics)
  print_fn(f"conditioning {env_cfg.conditioning}, {len(clip_names)} clips, {ppo.num_envs} envs, "
           f"{plan.total_steps:,d} env steps in {plan.num_epochs} epochs of {plan.epoch_steps:,d}"
           + (f"; resuming at step {offset:,d}" if offset else ""))
  t_start = time.time()
  logger = RunLogger(run_dir, plan.total_steps, offset, print_fn)
  meta = {"conditioning": env_cfg.conditioning, "representation": representation, "clips": clip_names}

  epoch_walls: list[float] = []
  epoch_compile_s: list[float] = []  # Compilation time inside each epoch (the first compiles the programs).
  compile_at_start = _compile_seconds[0]
  stopped = ""
  if epochs > 0:
    env = DanceEnv(env_cfg, table, live)
    # The evaluator's env holds ended episodes instead of resetting them (env.HoldWhenDoneWrapper).
    eval_env = DanceEnv(env_cfg.replace(auto_reset=False), table, live) if ppo.run_evals else None

    def on_epoch(step, params, metrics):
      if step == 0:  # The evaluation before the first epoch (run_evals only).
        logger.initial_eval = metrics
        return
      epoch_walls.append(time.time())
      epoch_compile_s.append(_compile_seconds[0] - sum(epoch_compile_s) - compile_at_start)
      row = logger.row(offset + step, metrics, epoch_compile_s[-1])
      # The row goes into the checkpoint first: a kill before metrics.csv is written loses no row (RunLogger).
      policy_lib.save_policy(run_dir / "checkpoints", offset + step, params, env_cfg, env.observation_size,
                             env.action_size, ppo.normalize_observations, {**meta, ROW_KEY: row}, network)
      logger.write(row)
      reason = stop_reason(epoch_walls, t_start, epochs, row["imitation_per_step"], time_limit_s, stop_at_imitation,
                           epoch_compile_s[-1])
      if reason:
        raise _StopTraining(reason)

    restore = policy_lib.latest_checkpoint(run_dir / "checkpoints")
    remaining = ppo.replace(num_timesteps=epochs * plan.epoch_steps, num_evals=epochs + 1)
    factory = policy_lib.network_factory(network.hidden, network.init_noise_std)
    try:
      lean_ppo.train(env, wrap_for_training, factory, remaining, on_epoch, eval_env=eval_env, log=print_fn,
                     restore_params=policy_lib.load_params(restore[1]) if restore else init_params,
                     program_key=_program_key(env_cfg, table, network))
    except _StopTraining as stop:
      stopped = str(stop)
      print_fn(f"{stopped}; run the same command again to train the rest")
    except lean_ppo.NonFiniteError as error:
      logger.close()
      raise TrainingError(_divergence_message(error, offset, ppo, run_dir)) from None
  logger.close()
  timing = {"compile_s": sum(epoch_compile_s)}
  if len(epoch_walls) > 1:  # Epochs after the first, which compiles: PPO training speed without compilation.
    timing["steady_env_steps_per_s"] = plan.epoch_steps * (len(epoch_walls) - 1) / (epoch_walls[-1] - epoch_walls[0])
  return _finish(run_dir, logger, offset, t_start, env_cfg, print_fn, plan, stopped, timing)


def _eval_summary(metrics: dict[str, float]) -> dict[str, float]:
  """brax's evaluator's metrics (as it returns them, or as a metrics row names them: `logged_name`) as episode
  reward, length and imitation reward per step."""
  length = metrics.get("eval/avg_episode_length", float("nan"))
  key = "eval/episode_reward/joint_pos_imitation"
  return {"episode_reward": metrics.get("eval/episode_reward", float("nan")), "episode_length": length,
          "imitation_per_step": metrics.get(key, metrics.get(logged_name(key), float("nan"))) / length}


def stop_reason(epoch_ends: list[float], t_start: float, epochs: int, imitation: float,
                time_limit_s: Optional[float], imitation_goal: Optional[float], compile_s: float = 0.0) -> str:
  """Why training should stop after the epoch that ended at epoch_ends[-1] ("" to go on): the imitation goal was
  reached, or the next epoch, assumed as long as the last one less the `compile_s` seconds it spent compiling (the
  first epoch compiles the programs, minutes for a big env), would end past the time limit. Never after the
  planned last epoch, which ends anyway."""
  done = len(epoch_ends)
  if done >= epochs:
    return ""
  if imitation_goal is not None and imitation >= imitation_goal:
    return f"imitation reward {imitation:.3f} reached {imitation_goal}"
  last_epoch = epoch_ends[-1] - (epoch_ends[-2] if done > 1 else t_start)
  next_epoch = max(last_epoch - compile_s, 0.0)
  if time_limit_s is not None and epoch_ends[-1] + next_epoch - t_start > time_limit_s:
    return f"time limit {time_limit_s:.0f} s: stopped after {done} of {epochs} epochs"
  return ""


def _first_reaching(rows: list[dict[str, float]], goal: float) -> tuple[Optional[int], Optional[float]]:
  """(env step, wall-clock s) of the first epoch whose training imitation reward per step reached `goal`."""
  for row in rows:
    if row.get("imitation_per_step", float("nan")) >= goal:
      return int(row["step"]), float(row["wall_s"])
  return None, None


def goal_crossing(rows: list[dict[str, float]], previous: Optional[dict[str, Any]],
                  goal: float = IMITATION_GOAL) -> tuple[Optional[int], Optional[float]]:
  """(env step, s from its session's start) where training imitation first reached `goal`: an earlier session's
  crossing (from the run's previous summary.json) when a resumed run had one, else this session's rows' first."""
  if previous and previous.get("steps_to_imitation_0.9") is not None:
    return previous["steps_to_imitation_0.9"], previous.get("time_to_imitation_0.9_s")
  return _first_reaching(rows, goal)


IN_PROGRESS_SUMMARY = "summary_in_progress.json"  # A finished run's continuation, until it completes (`_finish`).


def finished_summary(run_dir: pathlib.Path) -> Optional[dict[str, Any]]:
  """The run folder's summary.json if it is complete (trained its planned steps), else None."""
  path = pathlib.Path(run_dir) / "summary.json"
  if not path.exists():
    return None
  summary = json.loads(path.read_text())
  return summary if summary.get("complete") else None


def _finish(run_dir, logger, offset, t_start, env_cfg, print_fn, plan, stopped, timing) -> dict[str, Any]:
  latest = policy_lib.latest_checkpoint(run_dir / "checkpoints")
  if latest is None:
    raise RuntimeError(f"{run_dir}: training wrote no checkpoint")
  if latest[0] == offset and (run_dir / "summary.json").exists():  # Nothing trained: the old summary stays.
    print_fn(f"no epoch trained in this session; {run_dir / 'summary.json'} left as it was")
    return json.loads((run_dir / "summary.json").read_text())
  previous = None
  if offset and (run_dir / "summary.json").exists():  # A resumed run: its earlier sessions' summary.
    try:
      previous = json.loads((run_dir / "summary.json").read_text())
    except (OSError, ValueError):  # An unreadable old summary only loses the earlier crossing.
      previous = None
  complete = latest[0] >= plan.total_steps
  # A finished run asked for more steps and stopped short again keeps its complete summary and policy: the newer,
  # incomplete figures go beside them until a session completes the larger plan.
  in_progress = not complete and bool(previous and previous.get("complete"))
  policy_dir = run_dir / "policy"
  if not in_progress:
    policy_lib.export(latest[1], policy_dir)
  wall = time.time() - t_start
  last = logger.rows[-1] if logger.rows else {}
  summary = {
      "conditioning": env_cfg.conditioning,
      "env_steps": latest[0],
      "env_steps_this_session": latest[0] - offset,
      "wall_time_s": wall,
      "env_steps_per_s": (latest[0] - offset) / wall if wall > 0 else 0.0,
      "imitation_reward": last.get("imitation_per_step", float("nan")),
      "episode_length": last.get("episode_length", float("nan")),
      "resumed_from_step": offset,
      "planned_env_steps": plan.total_steps,
      "complete": complete,
      "stopped_early": stopped,
      "policy": str(latest[1].resolve() if in_progress else policy_dir.resolve()),
      **timing,
  }
  goal_step, goal_wall = goal_crossing(logger.rows, previous, IMITATION_GOAL)
  summary["steps_to_imitation_0.9"] = goal_step  # The run's first crossing (None: not reached).
  summary["time_to_imitation_0.9_s"] = goal_wall  # Wall-clock from that session's start, compilation included.
  if logger.initial_eval:  # Deterministic evaluations before and after this session's training.
    summary["eval_before"] = _eval_summary(logger.initial_eval)
    summary["eval_after"] = _eval_summary(last)
  name = IN_PROGRESS_SUMMARY if in_progress else "summary.json"
  tmp = run_dir / f"{name}.tmp"
  tmp.write_text(json.dumps(summary, indent=2, sort_keys=True, default=float))
  tmp.rename(run_dir / name)
  if complete:
    (run_dir / IN_PROGRESS_SUMMARY).unlink(missing_ok=True)
  print_fn(f"done: {summary['env_steps']:,d} env steps in {wall:.0f} s ({summary['env_steps_per_s']:.0f}/s), "
           f"imitation/step {summary['imitation_reward']:.3f}, policy {summary['policy']}")
  if in_progress:
    print_fn(f"{run_dir / 'summary.json'} and {policy_dir} keep the complete run of {previous['env_steps']:,d} steps; "
             f"this session's figures are in {run_dir / IN_PROGRESS_SUMMARY} until the {plan.total_steps:,d} steps are "
             "trained (run the same command again)")
  return summary
