"""brax PPO on the dance env with a run folder, checkpoints and resume; `PPOConfig.trainer` picks brax's
`ppo.train` or `lean_ppo.train` (the same algorithm in a loop of ours).

Run folder: `config.json` (env, PPO, clips, representation), `metrics.csv`, `tb/` (TensorBoard), `checkpoints/<step>/`
(each a policy folder, see `policy.py`), `policy/` (the last checkpoint), `summary.json`.

Resume: brax's `restore_checkpoint_path` restores the normaliser and the policy and value params but restarts the
optimiser state, the adaptive learning rate and brax's step counter. So a resumed run counts the steps of its last
checkpoint as an offset, trains only the remaining epochs (same epoch size, so the same compiled program), and
writes checkpoints under offset + brax's step; it ends at the same total step count as an uninterrupted run.
"""

import csv
import json
import pathlib
import time
from typing import Any, Callable, Optional

import jax.monitoring
import numpy as np

from dfm_jax.learning import brax_jax_compat  # noqa: F401  (restores jax.device_put_replicated for ppo.train)
from dfm_jax.learning import lean_ppo
from dfm_jax.learning import policy as policy_lib
from dfm_jax.learning.config import DanceEnvConfig, NetworkConfig, PPOConfig, check_split_over_devices, plan_epochs
from dfm_jax.learning.env import DanceEnv, wrap_for_training
from dfm_jax.learning.reference import ReferenceTable

from brax.training.agents.ppo import train as ppo_train  # noqa: E402  (after the compat import)

CONFIG_FILE = "config.json"
METRICS_FILE = "metrics.csv"
IMITATION_GOAL = 0.9  # DFM: the curricula start once the imitation reward passes 0.9.


_COMPILE_EVENTS = ("/jax/core/compile/jaxpr_trace_duration", "/jax/core/compile/jaxpr_to_mlir_module_duration",
                   "/jax/core/compile/backend_compile_duration")
_compile_seconds = [0.0]  # Tracing, lowering and XLA compilation in this process so far (all threads).


def _count_compile_time(event: str, duration_s: float, **_) -> None:
  if event in _COMPILE_EVENTS:
    _compile_seconds[0] += duration_s


jax.monitoring.register_event_duration_secs_listener(_count_compile_time)


class _StopTraining(Exception):
  """Raised after a checkpoint to end brax's loop early (time limit, imitation goal); the run can be resumed."""


class RunLogger:
  """metrics.csv + TensorBoard + progress lines with wall-clock env steps/s and ETA."""

  def __init__(self, run_dir: pathlib.Path, total_steps: int, start_step: int, print_fn: Callable[[str], None]):
    from tensorboardX import SummaryWriter  # pylint: disable=import-outside-toplevel
    self._csv_path = run_dir / METRICS_FILE
    self._writer = SummaryWriter(str(run_dir / "tb"))
    self._total = total_steps
    self._print = print_fn
    self._t0 = self._t_last = time.time()
    self._start = self._step_last = start_step
    self.episode: dict[str, float] = {}
    self.initial_eval: dict[str, float] = {}  # brax's evaluation of the untrained policy (run_evals only).
    self.rows: list[dict[str, float]] = []
    self._old: list[dict[str, str]] = []  # Rows of the interrupted run up to the resumed checkpoint.
    if start_step > 0 and self._csv_path.exists():
      with self._csv_path.open() as f:
        self._old = [r for r in csv.DictReader(f) if float(r["step"]) <= start_step]

  def episode_metrics(self, metrics: dict[str, Any]) -> None:
    """From brax's EpisodeMetricsLogger: means over the last finished training episodes."""
    self.episode = {k: float(v) for k, v in metrics.items()}

  def epoch(self, step: int, metrics: dict[str, Any]) -> dict[str, float]:
    now = time.time()
    sps = (step - self._step_last) / max(now - self._t_last, 1e-9)
    self._t_last, self._step_last = now, step
    length = self.episode.get("episode/length", float("nan"))
    row = {"step": step, "wall_s": now - self._t0, "env_steps_per_s": sps,
           "episode_length": length,
           "episode_reward": self.episode.get("episode/sum_reward", float("nan")),
           "imitation_per_step": self.episode.get("episode/reward/joint_pos_imitation", float("nan")) / length}
    for k, v in {**metrics, **self.episode}.items():
      if np.ndim(v) == 0 and k not in ("episode/sps",):
        row[k] = float(v)
    self.rows.append(row)
    self._write_csv()
    for k, v in row.items():
      if k != "step" and np.isfinite(v):
        self._writer.add_scalar(k, v, step)
    self._writer.flush()
    eta = (self._total - step) / sps if sps > 0 else float("inf")
    self._print(f"step {step:>11,d}/{self._total:,d}  {sps:9.0f} env steps/s  reward/episode "
                f"{row['episode_reward']:8.3f}  imitation/step {row['imitation_per_step']:.3f}  "
                f"len {length:6.1f}  ETA {eta / 60:6.1f} min")
    return row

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
    saved = json.loads(path.read_text())
    for name, cls in (("env", DanceEnvConfig), ("ppo", PPOConfig), ("network", NetworkConfig)):
      if isinstance(saved.get(name), dict):
        saved[name] = cls.from_json(saved[name], f"{path}: {name}").to_json()
    if saved != config:
      diff = sorted(k for k in set(saved) | set(config) if saved.get(k) != config.get(k))
      raise ValueError(f"{path}: run folder holds a different config (sections {diff} differ); expected the same "
                       "config to resume, or use a new --out folder")
  else:
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(config, indent=2, sort_keys=True))
    tmp.rename(path)
  latest = policy_lib.latest_checkpoint(run_dir / "checkpoints")
  return latest[0] if latest else 0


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
  env_cfg.live_reference (dance switches and tempo changes in training).
  """
  if ppo.episode_length != env_cfg.episode_length:
    raise ValueError(f"PPOConfig.episode_length = {ppo.episode_length} differs from DanceEnvConfig.episode_length "
                     f"= {env_cfg.episode_length}; expected equal")
  if not env_cfg.auto_reset:
    raise ValueError("DanceEnvConfig.auto_reset = False is for evaluation envs (train builds its own); training "
                     "needs ended envs to restart: remove env.auto_reset=false")
  _check_devices(ppo)
  _check_warp_batch(env_cfg, ppo)
  _check_reset_pool(env_cfg, ppo)
  run_dir = pathlib.Path(run_dir).resolve()  # orbax writes only to absolute paths.
  offset = _prepare_run_dir(run_dir, _run_config(env_cfg, ppo, network, clip_names, representation))
  plan = plan_epochs(ppo)
  done_epochs = offset // plan.epoch_steps
  epochs = plan.num_epochs - done_epochs if max_epochs is None else min(max_epochs, plan.num_epochs - done_epochs)
  print_fn(f"run folder: {run_dir.resolve()}")
  print_fn(f"conditioning {env_cfg.conditioning}, {len(clip_names)} clips, {ppo.num_envs} envs, "
           f"{plan.total_steps:,d} env steps in {plan.num_epochs} epochs of {plan.epoch_steps:,d}"
           + (f"; resuming at step {offset:,d}" if offset else ""))
  t_start = time.time()
  logger = RunLogger(run_dir, plan.total_steps, offset, print_fn)
  env = DanceEnv(env_cfg, table, live)
  meta = {"conditioning": env_cfg.conditioning, "representation": representation, "clips": clip_names}

  epoch_walls: list[float] = []
  epoch_compile_s: list[float] = []  # compilation time inside each epoch (the first compiles brax's programs).
  compile_at_start = _compile_seconds[0]

  def save(step, make_policy, params):
    del make_policy
    if step > 0:
      policy_lib.save_policy(run_dir / "checkpoints", offset + step, params, env_cfg, env.observation_size,
                             ppo.normalize_observations, meta, network)

  def progress(step, metrics):
    if any(k.startswith("episode/") for k in metrics):
      logger.episode_metrics(metrics)
    elif step == 0:  # brax's evaluation before the first epoch (run_evals only).
      logger.initial_eval = {k: float(v) for k, v in metrics.items() if np.ndim(v) == 0}
    else:  # brax calls this after the epoch's checkpoint was saved, so stopping here loses nothing.
      row = logger.epoch(offset + step, metrics)
      epoch_walls.append(time.time())
      epoch_compile_s.append(_compile_seconds[0] - sum(epoch_compile_s) - compile_at_start)
      reason = stop_reason(epoch_walls, t_start, epochs, row["imitation_per_step"], time_limit_s, stop_at_imitation,
                           epoch_compile_s[-1])
      if reason:
        raise _StopTraining(reason)

  stopped = ""
  if epochs > 0:
    restore = policy_lib.latest_checkpoint(run_dir / "checkpoints")
    remaining = ppo.replace(num_timesteps=epochs * plan.epoch_steps, num_evals=epochs + 1)
    factory = policy_lib.network_factory(network.hidden, network.init_noise_std)
    # The evaluator's env is wrapped with wrap_env_fn too: without auto-reset it neither resets every env on every
    # step nor, with a reset pool, staggers the time limits that would cut its episodes short.
    eval_env = DanceEnv(env_cfg.replace(auto_reset=False), table, live)
    try:
      if ppo.trainer == "lean":
        lean_ppo.train(env, wrap_for_training, factory, remaining, progress, save, eval_env=eval_env,
                       restore_params=policy_lib.load_params(restore[1]) if restore else init_params)
      else:
        ppo_train.train(environment=env, eval_env=eval_env, wrap_env_fn=wrap_for_training, network_factory=factory,
                        log_training_metrics=True, training_metrics_steps=plan.epoch_steps,
                        progress_fn=progress, policy_params_fn=save,
                        restore_checkpoint_path=str(restore[1]) if restore else None,
                        restore_params=None if restore else init_params, **remaining.brax_kwargs())
    except _StopTraining as stop:
      stopped = str(stop)
      print_fn(f"{stopped}; run the same command again to train the rest")
  logger.close()
  timing = {"compile_s": sum(epoch_compile_s)}
  if len(epoch_walls) > 1:  # Epochs after the first, which compiles: PPO training speed without compilation.
    timing["steady_env_steps_per_s"] = plan.epoch_steps * (len(epoch_walls) - 1) / (epoch_walls[-1] - epoch_walls[0])
  return _finish(run_dir, logger, offset, t_start, env_cfg, print_fn, plan, stopped, timing)


def _check_devices(ppo: PPOConfig) -> None:
  """brax splits num_envs, and each update's batch_size, over all devices (pmap; processes too); the lean trainer
  over the local devices of its one process."""
  import jax  # pylint: disable=import-outside-toplevel
  if ppo.trainer == "lean":
    lean_ppo.check_devices(ppo)
  else:
    check_split_over_devices(ppo, jax.device_count(), "devices brax splits it over")


def _check_warp_batch(env_cfg: DanceEnvConfig, ppo: PPOConfig) -> None:
  """MJX-Warp sizes its batch-wide contact buffer for warp_max_envs envs, on one device."""
  import jax  # pylint: disable=import-outside-toplevel
  if env_cfg.physics_impl != "warp":
    return
  pool = env_cfg.reset_pool_size if env_cfg.reset_pool_refill == "iteration" else 0  # One batch of P resets.
  envs = max(ppo.num_envs, ppo.num_eval_envs if ppo.run_evals else 0, pool)
  if envs > env_cfg.warp_max_envs:
    raise ValueError(f"DanceEnvConfig.warp_max_envs = {env_cfg.warp_max_envs} is below the {envs} envs of "
                     f"ppo.num_envs / ppo.num_eval_envs / env.reset_pool_size; set env.warp_max_envs={envs}")
  if jax.device_count() > 1:
    raise ValueError(f"DanceEnvConfig.physics_impl = 'warp' runs on one device; found {jax.device_count()}. Set "
                     "env.physics_impl=jax, or show one GPU (CUDA_VISIBLE_DEVICES=0)")


def _check_reset_pool(env_cfg: DanceEnvConfig, ppo: PPOConfig) -> None:
  """A pool drawn once per iteration needs the lean trainer, which draws it, and an equal share on each device."""
  import jax  # pylint: disable=import-outside-toplevel
  if env_cfg.reset_pool_refill != "iteration":
    return
  if ppo.trainer != "lean":
    raise ValueError("DanceEnvConfig.reset_pool_refill = 'iteration' needs the lean trainer, which refills the pool "
                     f"before each unroll; found ppo.trainer={ppo.trainer!r}: add ppo.trainer=lean, or set "
                     "env.reset_pool_refill=step")
  if env_cfg.reset_pool_size % jax.local_device_count():
    raise ValueError(f"DanceEnvConfig.reset_pool_size = {env_cfg.reset_pool_size} does not split over the "
                     f"{jax.local_device_count()} local devices of the lean trainer; expected a multiple of "
                     f"{jax.local_device_count()}")


def _eval_summary(metrics: dict[str, float]) -> dict[str, float]:
  """brax evaluator metrics as episode reward, length and imitation reward per step."""
  length = metrics.get("eval/avg_episode_length", float("nan"))
  return {"episode_reward": metrics.get("eval/episode_reward", float("nan")), "episode_length": length,
          "imitation_per_step": metrics.get("eval/episode_reward/joint_pos_imitation", float("nan")) / length}


def stop_reason(epoch_ends: list[float], t_start: float, epochs: int, imitation: float,
                time_limit_s: Optional[float], imitation_goal: Optional[float], compile_s: float = 0.0) -> str:
  """Why training should stop after the epoch that ended at epoch_ends[-1] ("" to go on): the imitation goal was
  reached, or the next epoch, assumed as long as the last one less the `compile_s` seconds it spent compiling (the
  first epoch compiles brax's programs, minutes for a big env), would end past the time limit. Never after the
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


def _finish(run_dir, logger, offset, t_start, env_cfg, print_fn, plan, stopped, timing) -> dict[str, Any]:
  latest = policy_lib.latest_checkpoint(run_dir / "checkpoints")
  if latest is None:
    raise RuntimeError(f"{run_dir}: training wrote no checkpoint")
  policy_lib.export(latest[1], run_dir / "policy")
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
      "complete": latest[0] >= plan.total_steps,
      "stopped_early": stopped,
      "policy": str((run_dir / "policy").resolve()),
      **timing,
  }
  goal_step, goal_wall = _first_reaching(logger.rows, IMITATION_GOAL)
  summary["steps_to_imitation_0.9"] = goal_step  # This session's rows only (None: not reached).
  summary["time_to_imitation_0.9_s"] = goal_wall  # Wall-clock from this session's start, compilation included.
  if logger.initial_eval:  # Deterministic evaluations before and after this session's training.
    summary["eval_before"] = _eval_summary(logger.initial_eval)
    summary["eval_after"] = _eval_summary(last)
  tmp = run_dir / "summary.json.tmp"
  tmp.write_text(json.dumps(summary, indent=2, sort_keys=True, default=float))
  tmp.rename(run_dir / "summary.json")
  print_fn(f"done: {summary['env_steps']:,d} env steps in {wall:.0f} s ({summary['env_steps_per_s']:.0f}/s), "
           f"imitation/step {summary['imitation_reward']:.3f}, policy {summary['policy']}")
  return summary
