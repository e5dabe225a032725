"""PAE/FLD training: Eq. 3 loss, a jitted optax step (data-parallel over the local devices), validation, and
resumable orbax checkpoints."""

import dataclasses
import functools
import json
import math
import pathlib
import time
from typing import Any, Sequence

import flax.struct
import jax
import jax.numpy as jnp
import numpy as np
import optax
import orbax.checkpoint as ocp
import tqdm
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from dfm_jax import atomic, readers
from dfm_jax.representation import data, pae
from dfm_jax.representation.types import PAEConfig, PAEModel

# Config fields that may change between a checkpoint and its resumption (they do not alter the trajectory of steps
# already taken): more iterations continue a finished run.
_RESUMABLE_FIELDS = ("iterations", "val_every", "checkpoint_every")
# Steps between loss read-backs for the progress bar (each read-back waits for the device).
_LOG_EVERY = 25
# Bits of a step's `nonfinite` metric.
_BAD_LOSS, _BAD_GRAD, _BAD_PARAMS = 1, 2, 4


class TrainingDivergedError(ValueError):
  """A step produced a non-finite loss, gradient or parameter; training stopped before saving anything from it."""


@flax.struct.dataclass
class TrainState:
  step: jax.Array  # () int32, optimiser steps taken.
  params: Any
  batch_stats: Any
  opt_state: Any


@dataclasses.dataclass
class TrainResult:
  model: PAEModel
  final_step: int
  resumed_from: int | None  # Step of the checkpoint the run continued from, None for a fresh start.
  history: list[dict]  # {'step', 'loss', 'val_mae_rad', 'val_last_frame_mae_rad'} at each validation.
  timing: dict | None  # {'iterations_per_s', 'windows_per_s', 'steps_timed', 'device', 'num_devices'}, compile
  # excluded; None if untimed.


def make_optimizer(config: PAEConfig) -> optax.GradientTransformation:
  """FLD's torch.optim.Adam(lr, weight_decay): L2 added to the gradient *before* Adam's scaling (coupled).

  Chosen over AdamW because Table I's lr/weight decay are FLD's values for this optimiser; AdamW's decoupled
  decay (lr·wd = 5e-8 per step) would be a different and far weaker regulariser. No schedule, as in FLD.
  """
  return optax.chain(optax.add_decayed_weights(config.weight_decay), optax.adam(config.learning_rate))


def init_train_state(config: PAEConfig) -> TrainState:
  variables = pae.init_variables(config, jax.random.key(config.seed))
  return TrainState(step=jnp.zeros((), jnp.int32), params=variables["params"],
                    batch_stats=variables["batch_stats"], opt_state=make_optimizer(config).init(variables["params"]))


def forecast_steps_for(config: PAEConfig, key: jax.Array) -> jax.Array:
  """The i of Eq. 3 this step evaluates: all 0..N, or `forecast_sample_steps` of them drawn without replacement."""
  everything = jnp.arange(config.forecast_steps + 1)
  if config.forecast_sample_steps == 0:
    return everything
  return jax.random.choice(key, everything, (config.forecast_sample_steps,), replace=False)


def forecast_loss(params, batch_stats, config: PAEConfig, frames: jax.Array, state_std: jax.Array,
                  steps: jax.Array, key_noise: jax.Array | None, train: bool = True):
  """Eq. 3, L = Σ_i MSE(ŝ'_{t+i}, s_{t+i}), with the error in rad (z-scored error · std, as FLD's code).

  Args:
    frames: [B, H + N, d] z-scored; window i is frames[:, i:i + H].
    steps: [S] forecast offsets i; with S < N + 1 the sum is rescaled by (N + 1)/S (unbiased).
    key_noise: input-noise key (None: no noise).
  Returns:
    (loss, (new_batch_stats, per-step MSE [S])).
  """
  window = config.window
  x0 = frames[:, :window]
  if key_noise is not None and config.noise > 0:
    x0 = x0 + config.noise * jax.random.normal(key_noise, x0.shape)
  module = pae.PeriodicAutoencoder(config)
  variables = {"params": params, "batch_stats": batch_stats}
  if train:
    (pred, _), updates = module.apply(variables, x0, steps, True, method=module.forecast, mutable=["batch_stats"])
    new_stats = updates["batch_stats"]
  else:
    pred, _ = module.apply(variables, x0, steps, False, method=module.forecast)
    new_stats = batch_stats
  target_idx = steps[:, None] + jnp.arange(window)[None, :]  # [S, H]
  target = jnp.moveaxis(frames[:, target_idx], 1, 0)  # [S, B, H, d]
  per_step = jnp.mean(jnp.square((pred - target) * state_std), axis=(1, 2, 3))
  loss = jnp.sum(per_step) * (config.forecast_steps + 1) / steps.shape[0]
  return loss, (new_stats, per_step)


def batch_sharding(config: PAEConfig) -> NamedSharding | None:
  """How a training batch is split: along its batch axis over a 1-D mesh ('data') of the local devices.

  None on one device, so that case compiles exactly the single-device program. Everything else (params, optimiser
  state, clip bank) is replicated, so jit's partitioner gives each device batch_size / n windows and all-reduces the
  gradients; BatchNorm statistics remain those of the whole batch, hence the same numerics on any device count.
  """
  devices = jax.local_devices()
  if len(devices) == 1:
    return None
  if config.batch_size % len(devices):
    multiple = max(len(devices), len(devices) * round(config.batch_size / len(devices)))
    raise ValueError(f"PAEConfig.batch_size={config.batch_size} is not divisible by the {len(devices)} local devices "
                     f"that training batches are split over; set batch_size to a multiple of {len(devices)} "
                     f"(e.g. {multiple}) or expose fewer devices (CUDA_VISIBLE_DEVICES)")
  return NamedSharding(Mesh(np.array(devices), ("data",)), PartitionSpec("data"))


def _replicated(sharding: NamedSharding) -> NamedSharding:
  return NamedSharding(sharding.mesh, PartitionSpec())


def _step_config(config: PAEConfig) -> PAEConfig:
  """The fields a step depends on; the rest are reset so runs of different length share one compilation."""
  return config.replace(iterations=1, val_every=1, checkpoint_every=1, val_windows=1, val_fraction=0.0, seed=0)


@functools.partial(jax.jit, static_argnames=("config", "sharding"))
def _train_step(state: TrainState, bank: data.WindowBank, state_std: jax.Array, seed: jax.Array,
                config: PAEConfig, sharding: NamedSharding | None) -> tuple[TrainState, dict]:
  key = jax.random.fold_in(jax.random.key(seed), state.step)  # Data depend only on (seed, step): resumable.
  key_data, key_steps, key_noise = jax.random.split(key, 3)
  frames = data.sample_windows(bank, key_data, config.batch_size, config.window, config.forecast_steps)
  if sharding is not None:
    frames = jax.lax.with_sharding_constraint(frames, sharding)
  steps = forecast_steps_for(config, key_steps)
  grad_fn = jax.value_and_grad(forecast_loss, has_aux=True)
  (loss, (batch_stats, _)), grads = grad_fn(state.params, state.batch_stats, config, frames, state_std, steps,
                                            key_noise)
  updates, opt_state = make_optimizer(config).update(grads, state.opt_state, state.params)
  params = optax.apply_updates(state.params, updates)
  new_state = TrainState(step=state.step + 1, params=params, batch_stats=batch_stats, opt_state=opt_state)
  if sharding is not None:  # Keep the state replicated, as it came in.
    new_state = jax.lax.with_sharding_constraint(new_state, _replicated(sharding))
  grad_norm = optax.tree.norm(grads)
  params_finite = jnp.all(jnp.stack([jnp.all(jnp.isfinite(x)) for x in jax.tree.leaves((params, batch_stats))]))
  nonfinite = (jnp.where(jnp.isfinite(loss), 0, _BAD_LOSS) + jnp.where(jnp.isfinite(grad_norm), 0, _BAD_GRAD)
               + jnp.where(params_finite, 0, _BAD_PARAMS))
  return new_state, {"loss": loss, "grad_norm": grad_norm, "nonfinite": nonfinite}


def train_step(state: TrainState, bank: data.WindowBank, state_std: jax.Array, config: PAEConfig,
               sharding: NamedSharding | None = None) -> tuple[TrainState, dict]:
  """One jitted optimiser step on `batch_size` windows drawn from fold_in(key(seed), step).

  Args:
    sharding: `batch_sharding(config)` to split the batch over several devices (state, bank and std replicated on
      its mesh, as `train` places them); None: one device.
  """
  return _train_step(state, bank, jnp.asarray(state_std), jnp.asarray(config.seed, jnp.uint32),
                     _step_config(config), sharding)


@jax.jit
def _window_errors(model: PAEModel, windows: jax.Array) -> tuple[jax.Array, jax.Array]:
  err = jnp.abs(pae.decode(model, pae.encode(model, windows)) - windows)
  return jnp.sum(jnp.mean(err, axis=(1, 2))), jnp.sum(jnp.mean(err[:, -1], axis=1))


def reconstruction_mae(model: PAEModel, windows: np.ndarray, chunk: int = 1024) -> tuple[float, float]:
  """(MAE over whole windows, MAE of the last frame) in rad of decode(encode(w)) on windows [V, H, d] rad."""
  if windows.shape[0] == 0:
    return math.nan, math.nan
  totals, model = np.zeros(2), model.network_only()
  for start in range(0, windows.shape[0], chunk):
    totals += np.asarray(_window_errors(model, jnp.asarray(windows[start:start + chunk])))
  return tuple(float(v) for v in totals / windows.shape[0])


def model_from_state(config: PAEConfig, state: TrainState, mean, std) -> PAEModel:
  return PAEModel(config=config, variables={"params": state.params, "batch_stats": state.batch_stats},
                  state_mean=jnp.asarray(mean), state_std=jnp.asarray(std))


# --- Checkpoints -----------------------------------------------------------------------------------------------


def _manager(workdir: pathlib.Path) -> ocp.CheckpointManager:
  # Synchronous saves: a kill right after `save` returns still leaves a complete checkpoint.
  options = ocp.CheckpointManagerOptions(max_to_keep=2, enable_async_checkpointing=False)
  return ocp.CheckpointManager(workdir.absolute() / "checkpoints", options=options)


def _save(manager: ocp.CheckpointManager, state: TrainState, mean, std, config: PAEConfig) -> None:
  tree = {"state": state, "state_mean": np.asarray(mean), "state_std": np.asarray(std)}
  manager.save(int(state.step), args=ocp.args.Composite(state=ocp.args.StandardSave(tree),
                                                        config=ocp.args.JsonSave(config.to_json())))


def _check_same_config(saved: dict, config: PAEConfig, where: pathlib.Path) -> None:
  now = config.to_json()
  saved_cfg = PAEConfig.from_json(saved, str(where)).to_json()
  diff = {k: (saved_cfg[k], now[k]) for k in now if k not in _RESUMABLE_FIELDS and saved_cfg[k] != now[k]}
  if diff:
    raise ValueError(f"{where}: checkpoint was written with a different PAEConfig (field: saved vs now) {diff}; "
                     "use a new --out/workdir or the same settings")


def _restore(manager: ocp.CheckpointManager, template: TrainState, config: PAEConfig, mean, std):
  step = manager.latest_step()
  where = manager.directory / str(step)
  def restore(item: str, args):
    try:
      return manager.restore(step, args=ocp.args.Composite(**{item: args}))[item]
    except Exception as e:  # pylint: disable=broad-except  # orbax raises many types for a damaged checkpoint.
      raise readers.fail(where, item, f"an unreadable checkpoint ({type(e).__name__}: {e})",
                         f"a checkpoint written by training (delete {where} to resume from the one before)") from None
  _check_same_config(restore("config", ocp.args.JsonRestore()), config, where)
  tree = {"state": template, "state_mean": np.asarray(mean), "state_std": np.asarray(std)}
  abstract = jax.tree.map(ocp.utils.to_shape_dtype_struct, tree)
  restored = restore("state", ocp.args.StandardRestore(abstract))
  if not np.allclose(restored["state_mean"], mean, atol=1e-5) or not np.allclose(restored["state_std"], std,
                                                                                  atol=1e-5):
    raise ValueError(f"{where}: normalisation statistics differ from those of the clips given now; "
                     "the clip library changed since this checkpoint, start a new workdir")
  return restored["state"], step


# --- Loop ------------------------------------------------------------------------------------------------------


def train(config: PAEConfig, clips: Sequence[data.ClipLike], workdir: str | pathlib.Path | None = None, *,
          max_steps: int | None = None, progress: bool = True, desc: str = "PAE",
          init: PAEModel | None = None) -> TrainResult:
  """Trains a PAE on windows of `clips`; with `workdir`, checkpoints every `checkpoint_every` steps and resumes.

  Args:
    max_steps: stop before this step without a final checkpoint, as a kill would (for tests of resumption).
    init: fine-tune from this model's weights (same architecture as config); its state normalisation is kept,
      since its weights were trained for it.
  """
  sharding = batch_sharding(config)  # Checked first: a batch size that does not split fails before any work.
  mean, std = data.state_statistics(clips, config)
  if init is not None:
    mean, std = np.asarray(init.state_mean, np.float32), np.asarray(init.state_std, np.float32)
  bank = data.build_bank(clips, config, mean, std)
  val_windows = data.validation_windows(clips, config)
  state = init_train_state(config)
  if init is not None:
    state = state.replace(params=init.variables["params"], batch_stats=init.variables["batch_stats"])
  manager, resumed_from, history = None, None, []
  if workdir is not None:
    workdir = pathlib.Path(workdir)
    manager = _manager(workdir)
    if manager.latest_step() is not None:
      state, resumed_from = _restore(manager, state, config, mean, std)
  step_std = std
  if sharding is not None:  # Placed once, so steps do not copy them to every device again.
    state, bank, step_std = jax.device_put((state, bank, std), _replicated(sharding))
  start = int(state.step)
  if workdir is not None:
    history = [h for h in _read_history(workdir) if h["step"] <= start]  # Drop entries of steps redone now.
    if (workdir / "history.jsonl").exists():
      atomic.write(workdir / "history.jsonl", "".join(json.dumps(h) + "\n" for h in history))
  stop = config.iterations if max_steps is None else min(config.iterations, max_steps)
  bar = tqdm.tqdm(total=config.iterations, initial=start, desc=desc, disable=not progress, dynamic_ncols=True)
  timer_start, timed_from = None, None
  first_bad = jnp.zeros(2, jnp.int32)  # (step, nonfinite bits) of the first bad step; kept on device, no sync.
  for step in range(start, stop):
    state, metrics = train_step(state, bank, step_std, config, sharding)
    done = step + 1
    first_bad = _track_nonfinite(first_bad, metrics["nonfinite"], done)
    if timer_start is None:  # Time from the end of the first (compiling) step.
      jax.block_until_ready(state)
      timer_start, timed_from = time.perf_counter(), done
    validate = val_windows.shape[0] and (done % config.val_every == 0 or done == config.iterations)
    save = manager is not None and (done % config.checkpoint_every == 0 or done == config.iterations)
    if done % _LOG_EVERY == 0 or done == stop or validate or save:  # Read back anyway: nothing NaN goes on.
      _check_finite(first_bad, config, manager, desc, bar)
    if done % _LOG_EVERY == 0 or done == stop:
      bar.set_postfix(loss=f"{float(metrics['loss']):.4g}")
    if validate:
      model = model_from_state(config, state, mean, std)
      val_mae, val_last = reconstruction_mae(model, val_windows)
      entry = {"step": done, "loss": float(metrics["loss"]), "val_mae_rad": val_mae, "val_last_frame_mae_rad": val_last}
      history.append(entry)
      if workdir is not None:
        _append_history(workdir, entry)
      bar.write(f"{desc} step {done}: loss {entry['loss']:.4g}, val MAE {val_mae:.4f} rad (last frame {val_last:.4f})")
    if save:
      _save(manager, state, mean, std, config)
    bar.update(1)
  jax.block_until_ready(state)
  _check_finite(first_bad, config, manager, desc, bar)
  bar.close()
  timing = _timing(config, timer_start, timed_from, int(state.step))
  if workdir is not None:
    timing = _store_timing(workdir, timing)
  return TrainResult(model=model_from_state(config, state, mean, std), final_step=int(state.step),
                     resumed_from=resumed_from, history=history, timing=timing)


@jax.jit
def _track_nonfinite(first_bad: jax.Array, nonfinite: jax.Array, step: int) -> jax.Array:
  return jnp.where((first_bad[0] == 0) & (nonfinite != 0), jnp.stack([jnp.int32(step), nonfinite]), first_bad)


def _check_finite(first_bad: jax.Array, config: PAEConfig, manager: ocp.CheckpointManager | None, desc: str,
                  bar: tqdm.tqdm) -> None:
  """Raises TrainingDivergedError naming the first bad step; the checkpoints on disk are all from before it."""
  step, bits = (int(v) for v in np.asarray(first_bad))
  if step == 0:
    return
  bar.close()
  what = [name for bit, name in ((_BAD_LOSS, "loss"), (_BAD_GRAD, "gradient"), (_BAD_PARAMS, "parameters"))
          if bits & bit]
  kept = manager.latest_step() if manager is not None else None
  keep = (f"the last good checkpoint (step {kept}) is kept in {manager.directory}" if kept is not None else
          "no checkpoint was written before it" if manager is not None else "no workdir, so nothing was saved")
  cause = (f"learning_rate {config.learning_rate:g} is far above Table I's 1e-4" if config.learning_rate > 1e-2 else
           f"extreme or non-finite motion data, or learning_rate {config.learning_rate:g} too high for this data")
  raise TrainingDivergedError(
      f"{desc} training diverged: non-finite {' and '.join(what)} at step {step}; likely cause: {cause}; {keep}, "
      "and no model was saved. Lower the learning rate and use a new --out (a resume needs the same settings)")


def _timing(config: PAEConfig, timer_start, timed_from, final_step: int) -> dict | None:
  steps = final_step - timed_from if timed_from is not None else 0
  if steps <= 0:
    return None
  rate = steps / (time.perf_counter() - timer_start)
  return {"iterations_per_s": rate, "windows_per_s": rate * config.batch_size, "steps_timed": steps,
          "device": jax.devices()[0].device_kind, "num_devices": jax.local_device_count()}


def _store_timing(workdir: pathlib.Path, timing: dict | None) -> dict | None:
  """Keeps the measurement of the last run that timed steps, so a finished run reports its speed when rerun."""
  path = workdir / "timing.json"
  if timing is None:
    return readers.read_json(path) if path.exists() else None
  atomic.write(path, json.dumps(timing, indent=2))
  return timing


def _read_history(workdir: pathlib.Path) -> list[dict]:
  """The validation rows; a torn last line (a kill during an append) is dropped, any other bad line is an error."""
  path = workdir / "history.jsonl"
  if not path.exists():
    return []
  lines = path.read_bytes().split(b"\n")
  rows = []
  for number, line in enumerate(lines, 1):
    if not line.strip():
      continue
    try:
      row = json.loads(line)
      if not isinstance(row, dict) or not isinstance(row.get("step"), int):
        raise ValueError("not a row with an integer 'step'")
    except (ValueError, UnicodeDecodeError) as e:
      if number == len(lines):  # Not newline-terminated: the append was cut off; the step is redone.
        break
      raise readers.fail(path, f"line {number}", f"{line[:80]!r} ({e})",
                         "one JSON object per line as training appends them (delete the damaged line)") from None
    rows.append(row)
  return rows


def _append_history(workdir: pathlib.Path, entry: dict) -> None:
  workdir.mkdir(parents=True, exist_ok=True)
  with open(workdir / "history.jsonl", "a") as f:
    f.write(json.dumps(entry) + "\n")


