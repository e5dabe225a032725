"""PPO as brax 0.14.2 implements it, in a loop of our own built from brax's pieces, that keeps the whole epoch on the
device.

Why not brax's `ppo.train`: it hands each iteration's episode metrics to the host (a `jax.debug.callback` inside its
training scan, which the progress lines and the 0.9 gate read) and runs through `pmap` even on one device. On one
H100 its iteration took 612 ms where its parts add up to 475 ms (experiments/HISTORY.md, "The two trainers"). Here
the episode metrics are summed on the device and come back once per epoch, and an epoch is one jitted function of
explicit state (`TrainingState`) and of the env's reference table (`make_training_fns`).

The algorithm is brax 0.14.2's (`agents/ppo/train.py`, `training_step`), with the same pieces and order: the
unroll (`acting.generate_unroll`, batch_size * num_minibatches / num_envs unrolls of unroll_length steps), then
num_updates_per_batch shuffled passes of num_minibatches steps on `ppo_losses.compute_ppo_loss`, Adam after global
norm clipping, the adaptive-KL learning rate per minibatch, and the observation normaliser updated after the passes
(adaptive KL) or before them (otherwise). Policy params are brax's [normaliser, policy, value], so checkpoints and
`policy.py` are brax's format (`ppo.checkpoint`).

On several local devices the epoch runs under `shard_map`: each device steps its share of the envs and shuffles its
own minibatches, and gradients, the adaptive-KL statistic and the normaliser are averaged across devices, as brax's
pmap does. On one device it is the plain jitted epoch, with no collectives.

Episode metrics are averaged over every episode that ended during the epoch (brax's logger: the last 100), which
lags by half an epoch. After each epoch the losses, gradient norms and parameters must be finite (`NonFiniteError`
otherwise, before the epoch's parameters reach the caller).
"""

import functools
import time
from typing import Any, Callable, NamedTuple, Optional

import jax
import jax.numpy as jnp
import numpy as np
import optax
from brax.training import acting, gradients
from brax.training.acme import running_statistics, specs
from brax.training.agents.ppo import losses as ppo_losses
from brax.training.agents.ppo import networks as ppo_networks
from brax.training.agents.ppo import optimizer as ppo_optimizer
from jax.sharding import NamedSharding, PartitionSpec

from dfm_jax.learning.config import ConfigError, PPOConfig, check_split_over_devices, plan_epochs

STATE_EXTRAS = ("truncation", "episode_metrics", "episode_done")  # What the loss and the metrics read of each state.
DEVICE_AXIS = "envs"  # The mesh axis that splits the envs over local devices.


def _mean_over_devices(x, axis_name: Optional[str]):
  return x if axis_name is None else jax.lax.pmean(x, axis_name)


class NonFiniteError(RuntimeError):
  """An epoch produced a non-finite loss, gradient or parameter; `step` is the env step it ended at."""

  def __init__(self, step: int, what: list[str]):
    super().__init__(f"non-finite {', '.join(what)} in the epoch ending at env step {step:,d}")
    self.step, self.what = step, what


class TrainingState(NamedTuple):
  """Everything an epoch reads and writes."""
  params: ppo_losses.PPONetworkParams
  normalizer: running_statistics.RunningStatisticsState
  opt_state: optax.OptState
  env_state: Any  # the wrapped, batched env's state
  key: jax.Array


def make_optimizer(ppo: PPOConfig) -> optax.GradientTransformation:
  """Adam after global-norm clipping. The learning rate is a hyperparameter in the optimiser state (adaptive KL
  rewrites it), also without adaptive KL, so that runs that differ only in it share one compiled program."""
  adam = optax.inject_hyperparams(optax.adam)(learning_rate=ppo.learning_rate)
  return optax.chain(optax.clip_by_global_norm(ppo.max_grad_norm), adam)


def make_networks(observation_size: int, action_size: int, ppo: PPOConfig,
                  network_factory: Callable[..., ppo_networks.PPONetworks]) -> ppo_networks.PPONetworks:
  """Actor and critic from `network_factory`, reading observations through the running normaliser (as brax's)."""
  normalize = running_statistics.normalize if ppo.normalize_observations else (lambda x, _: x)
  return network_factory(observation_size, action_size, preprocess_observations_fn=normalize)


def fresh_normalizer(observation_size: int) -> running_statistics.RunningStatisticsState:
  """brax's fresh running statistics, with `std_eps` a float32 array rather than brax's Python float.

  Why: after an epoch, std_eps reaches brax's evaluator as a float32 array. A Python float is weakly typed, so the
  evaluator saw other input types before training than after, and traced and compiled its program twice in every
  fresh session."""
  normalizer = running_statistics.init_state(specs.Array((observation_size,), jnp.dtype("float32")))
  return normalizer.replace(std_eps=jnp.float32(normalizer.std_eps))


def init_state(reset: Callable, nets: ppo_networks.PPONetworks, optimizer: optax.GradientTransformation,
               ppo: PPOConfig, key: jax.Array, params: Optional[list[Any]] = None) -> TrainingState:
  """Fresh envs (reset(keys) -> batched env state) and, without `params` (brax's [normaliser, policy, value]), fresh
  networks and normaliser."""
  key_env, key_policy, key_value, key = jax.random.split(key, 4)
  env_state = reset(jax.random.split(key_env, ppo.num_envs))
  if params is None:
    normalizer = fresh_normalizer(env_state.obs.shape[-1])
    net_params = ppo_losses.PPONetworkParams(policy=nets.policy_network.init(key_policy),
                                             value=nets.value_network.init(key_value))
  else:
    normalizer, policy, value = params
    net_params = ppo_losses.PPONetworkParams(policy=policy, value=value)
  return TrainingState(net_params, normalizer, optimizer.init(net_params), env_state, key)


def at_network_precision(fn: Callable, ppo: PPOConfig) -> Callable:
  """fn traced at `ppo.network_precision`: its matmuls (the networks') get it, the env's physics keeps its own."""
  def wrapped(*args):
    with jax.default_matmul_precision(ppo.network_precision):
      return fn(*args)
  return wrapped


def reset_pool_refill(env) -> Callable:
  """The env's `refill_reset_pool` (env.FullResetWrapper: its pool drawn once per iteration with
  `env.reset_pool_refill=iteration`, a no-op otherwise), or the identity for an env without one."""
  return getattr(env, "refill_reset_pool", lambda state: state)


def make_unroll_fn(env, nets: ppo_networks.PPONetworks, ppo: PPOConfig) -> Callable:
  """unroll(env_state, normaliser, policy params, key) -> (env_state, transitions): batch_size * num_minibatches /
  num_envs unrolls of unroll_length steps, laid out as brax lays them: (batch_size * num_minibatches, unroll_length).
  The env's reset pool refill (`reset_pool_refill`) runs first, once per iteration."""
  num_unrolls = ppo.batch_size * ppo.num_minibatches // ppo.num_envs
  make_policy = ppo_networks.make_inference_fn(nets)
  refill = reset_pool_refill(env)

  def unroll(env_state, normalizer, policy_params, key):
    policy = at_network_precision(make_policy((normalizer, policy_params)), ppo)
    env_state = refill(env_state)

    def one(carry, _):
      state, key = carry
      key, key_next = jax.random.split(key)
      state, data = acting.generate_unroll(env, state, policy, key, ppo.unroll_length, extra_fields=STATE_EXTRAS)
      return (state, key_next), data
    (env_state, _), data = jax.lax.scan(one, (env_state, key), (), length=num_unrolls)
    data = jax.tree.map(lambda x: jnp.swapaxes(x, 1, 2), data)
    return env_state, jax.tree.map(lambda x: x.reshape((-1,) + x.shape[2:]), data)
  return unroll


def make_sgd_fn(nets: ppo_networks.PPONetworks, optimizer: optax.GradientTransformation, ppo: PPOConfig,
                axis_name: Optional[str] = None) -> Callable:
  """sgd(opt_state, params, normaliser, transitions, key) -> (opt_state, params, normaliser, loss metrics):
  num_updates_per_batch shuffled passes of num_minibatches gradient steps, and the normaliser update. Under
  `axis_name` (shard_map) each device holds its share of the transitions, and the devices average their gradients,
  KL and normaliser statistics, so their parameters stay equal."""
  adaptive_kl = ppo.learning_rate_schedule == "ADAPTIVE_KL"
  loss = functools.partial(ppo_losses.compute_ppo_loss, ppo_network=nets, entropy_cost=ppo.entropy_cost,
                           discounting=ppo.discounting, reward_scaling=ppo.reward_scaling, gae_lambda=ppo.gae_lambda,
                           clipping_epsilon=ppo.clipping_epsilon, vf_coefficient=ppo.vf_loss_coefficient)
  loss_and_grad = at_network_precision(gradients.loss_and_pgrad(loss, pmap_axis_name=axis_name, has_aux=True), ppo)

  def minibatch_step(normalizer, carry, batch):
    opt_state, params, key = carry
    key, key_loss = jax.random.split(key)
    (_, metrics), grads = loss_and_grad(params, normalizer, batch, key_loss)
    metrics["grad_norm"] = optax.global_norm(grads)  # Read by the finite-value check, after the epoch.
    if adaptive_kl:
      kl_mean = _mean_over_devices(metrics["kl_mean"], axis_name)
      opt_state, metrics["learning_rate"] = ppo_optimizer.adaptive_kl_learning_rate(opt_state, kl_mean, ppo.desired_kl)
    updates, opt_state = optimizer.update(grads, opt_state)
    return (opt_state, optax.apply_updates(params, updates), key), metrics

  def sgd_pass(normalizer, data, carry, _):
    opt_state, params, key = carry
    key, key_perm, key_grad = jax.random.split(key, 3)
    shuffled = jax.tree.map(
        lambda x: jax.random.permutation(key_perm, x).reshape((ppo.num_minibatches, -1) + x.shape[1:]), data)
    (opt_state, params, _), metrics = jax.lax.scan(functools.partial(minibatch_step, normalizer),
                                                   (opt_state, params, key_grad), shuffled)
    return (opt_state, params, key), metrics

  def sgd(opt_state, params, normalizer, data, key):
    if not adaptive_kl:  # brax: before the passes, except under adaptive KL (whose KL needs the old normaliser).
      normalizer = running_statistics.update(normalizer, data.observation, pmap_axis_name=axis_name)
    (opt_state, params, _), metrics = jax.lax.scan(functools.partial(sgd_pass, normalizer, data),
                                                   (opt_state, params, key), (), length=ppo.num_updates_per_batch)
    if adaptive_kl:
      normalizer = running_statistics.update(normalizer, data.observation, pmap_axis_name=axis_name)
    return opt_state, params, normalizer, metrics
  return sgd


def make_epoch_fn(env, nets: ppo_networks.PPONetworks, optimizer: optax.GradientTransformation, ppo: PPOConfig,
                  iterations: int, axis_name: Optional[str] = None
                  ) -> Callable[[TrainingState], tuple[TrainingState, dict, dict]]:
  """epoch(state) -> (state, mean loss metrics, episode metrics): `iterations` PPO iterations (not jitted: train
  jits it with the state donated). Under `axis_name` (shard_map) env_state holds this device's envs, the rest is
  replicated, and the metrics returned are over all devices."""
  unroll = make_unroll_fn(env, nets, ppo)
  sgd = make_sgd_fn(nets, optimizer, ppo, axis_name)

  def iteration(state: TrainingState, _):
    key, key_unroll, key_sgd = jax.random.split(state.key, 3)  # state.key is replicated; each device draws its own:
    if axis_name is not None:
      device = jax.lax.axis_index(axis_name)
      key_unroll, key_sgd = jax.random.fold_in(key_unroll, device), jax.random.fold_in(key_sgd, device)
    env_state, data = unroll(state.env_state, state.normalizer, state.params.policy, key_unroll)
    opt_state, params, normalizer, metrics = sgd(state.opt_state, state.params, state.normalizer, data, key_sgd)
    extras = data.extras["state_extras"]
    done = extras["episode_done"]
    ended = {name: jnp.sum(value * done) for name, value in extras["episode_metrics"].items()}
    ended["count"] = jnp.sum(done)
    return (TrainingState(params, normalizer, opt_state, env_state, key),
            (jax.tree.map(jnp.mean, metrics), ended))

  def epoch(state: TrainingState):
    state, (metrics, ended) = jax.lax.scan(iteration, state, (), length=iterations)
    ended = jax.tree.map(jnp.sum, ended)
    if axis_name is not None:
      ended = jax.lax.psum(ended, axis_name)
    count = ended.pop("count")
    episodes = {f"episode/{name}": jnp.where(count > 0, total / jnp.maximum(count, 1.0), jnp.nan)
                for name, total in ended.items()}  # NaN: no episode ended in this epoch.
    episodes["episode/count"] = count
    return state, jax.tree.map(lambda m: _mean_over_devices(jnp.mean(m), axis_name), metrics), episodes
  return epoch


def env_arrays(environment) -> tuple[Any, Callable[[Any], Any]]:
  """(arrays, rebuild): the env's reference table (a DanceEnv's; () for another env) and rebuild(arrays), the env
  playing them. The training programs take the table as an argument: captured as a constant, a table of 17,000 clips
  (2.9 GB) was still being lowered into the program after 3 min on an H100 (experiments/RESULTS.md, "Scaling")."""
  if hasattr(environment, "with_table"):
    return environment.table, environment.with_table
  return (), lambda _: environment


def make_training_fns(environment, wrap_env_fn: Callable, nets: ppo_networks.PPONetworks,
                      optimizer: optax.GradientTransformation, ppo: PPOConfig, iterations: int,
                      axis_name: Optional[str] = None) -> tuple[Callable, Callable, Any]:
  """(reset(keys, arrays) -> batched env state, jitted; epoch(state, arrays) -> make_epoch_fn's outputs, not jitted
  (the caller may spread it over devices first); arrays) for the env `environment` wrapped by wrap_env_fn
  (episode_length and action_repeat from ppo), its arrays an argument of both (`env_arrays`)."""
  arrays, rebuild = env_arrays(environment)
  wrap = lambda a: wrap_env_fn(rebuild(a), episode_length=ppo.episode_length, action_repeat=ppo.action_repeat)
  reset = jax.jit(lambda keys, a: wrap(a).reset(keys))
  epoch = lambda state, a: make_epoch_fn(wrap(a), nets, optimizer, ppo, iterations, axis_name)(state)
  return reset, epoch, arrays


def brax_params(state: TrainingState) -> list[Any]:
  """The policy as brax saves it: [normaliser, policy params, value params], on the host."""
  return jax.device_get([state.normalizer, state.params.policy, state.params.value])


def check_devices(ppo: PPOConfig) -> None:
  """Each local device takes num_envs / n envs and batch_size / n of each minibatch; one process only."""
  if jax.process_count() > 1:
    raise ConfigError(f"the trainer runs in one process; found {jax.process_count()} (jax.distributed): start one "
                      "process per host")
  check_split_over_devices(ppo, jax.local_device_count(), "local devices the trainer splits it over")


def non_finite(losses: dict[str, Any], params: list[Any]) -> list[str]:
  """Names of what is not finite: loss metrics (incl. `grad_norm`) by name, and `parameters`."""
  bad = [name for name, value in losses.items() if not np.all(np.isfinite(value))]
  leaves = jax.tree.leaves(params)
  if not all(np.all(np.isfinite(np.asarray(x))) for x in leaves if np.issubdtype(np.asarray(x).dtype, np.floating)):
    bad.append("parameters")
  return bad


def local_mesh() -> jax.sharding.Mesh:
  """The local devices along DEVICE_AXIS, sharded automatically outside shard_map (make_mesh's default is Explicit,
  which would make every caller place its arguments first)."""
  return jax.make_mesh((jax.local_device_count(),), (DEVICE_AXIS,), axis_types=(jax.sharding.AxisType.Auto,),
                       devices=jax.local_devices())


def per_device(fn: Callable, in_specs, out_specs) -> Callable:
  """fn run on each local device under shard_map, with the collectives that fn's axis_name asks for.

  check_vma is off: MJX's solver loops mix per-device and replicated values, which JAX's replication typing refuses.
  Under that typing JAX would also sum the gradients of replicated parameters across devices by itself; without it,
  the explicit averages in sgd are what keep the replicated outputs equal (tests/test_multidevice.py checks them).
  """
  return jax.shard_map(fn, mesh=local_mesh(), in_specs=in_specs, out_specs=out_specs, check_vma=False)


def spread_over_devices(epoch: Callable, state: TrainingState) -> tuple[Callable, TrainingState]:
  """The epoch(state, arrays) under shard_map over the local devices, and the state placed to match (envs split, the
  rest and the env's arrays replicated)."""
  replicated, split = PartitionSpec(), PartitionSpec(DEVICE_AXIS)
  specs = TrainingState(params=replicated, normalizer=replicated, opt_state=replicated, env_state=split,
                        key=replicated)
  mesh = local_mesh()

  def place(part, spec):
    # Zero-size leaves (MJX's empty fields) come out of shard_map replicated whatever their spec: placed so here, the
    # epoch's outputs match its inputs, and the second epoch reuses the program instead of compiling it again.
    return jax.tree.map(lambda x: jax.device_put(x, NamedSharding(mesh, replicated if np.size(x) == 0 else spec)), part)

  state = TrainingState(*(place(part, spec) for part, spec in zip(state, specs)))
  spread = None if epoch is None else per_device(epoch, in_specs=(specs, replicated),
                                                 out_specs=(specs, replicated, replicated))
  return spread, state


# Programs of this process, by what they depend on (train's program_key): a second run of the same env and PPO (a
# resume, a curriculum stage, a test) reuses them instead of tracing and compiling them again.
_PROGRAMS: dict[Any, tuple[Callable, Callable, Any]] = {}


def _program_key(program_key: Any, ppo: PPOConfig, iterations: int) -> Any:
  """program_key with what of `ppo` the programs depend on: not the step budget, seed or learning rate (state)."""
  shape = ppo.replace(num_timesteps=1, num_evals=2, seed=0, learning_rate=1.0)
  return program_key, shape, iterations, jax.local_device_count()


def train(environment, wrap_env_fn: Callable, network_factory: Callable[..., ppo_networks.PPONetworks],
          ppo: PPOConfig, on_epoch: Callable[[int, list, dict], None], restore_params: Optional[list[Any]] = None,
          eval_env=None, log: Callable[[str], None] = print, program_key: Any = None) -> list[Any]:
  """Trains for `config.plan_epochs(ppo)`'s epochs (brax's arithmetic) and returns the final params.

  on_epoch(step, params, metrics) after each epoch, with brax's params [normaliser, policy, value] on the host and
  the metrics `episode/*` (the episodes that ended in the epoch), `training/*` (mean losses) and, with
  ppo.run_evals, brax's evaluator's `eval/*`; with run_evals also once before training, at step 0, with the
  evaluation of the starting params. An epoch with a non-finite loss, gradient norm or parameter raises
  NonFiniteError instead of its on_epoch. `log` gets a line when compilation starts and one when it ends.
  `program_key` (hashable) names the env, network factory and wrapper: a later call with the same key and the same
  PPO shape reuses this call's compiled programs (None: compile afresh).
  """
  check_devices(ppo)
  key = jax.random.PRNGKey(ppo.seed)
  key_train, key_eval = jax.random.split(key)
  nets = make_networks(environment.observation_size, environment.action_size, ppo, network_factory)
  optimizer = make_optimizer(ppo)
  plan = plan_epochs(ppo)
  iterations = plan.epoch_steps // plan.steps_per_update
  memo = None if program_key is None else _program_key(program_key, ppo, iterations)
  several_devices = jax.local_device_count() > 1  # One device: the plain epoch, with no collectives.
  make_policy = ppo_networks.make_inference_fn(nets)
  arrays, _ = env_arrays(environment)
  if several_devices:  # On every device once, rather than copied there by each epoch call.
    arrays = jax.device_put(arrays, NamedSharding(local_mesh(), PartitionSpec()))
  if memo in _PROGRAMS:
    reset, epoch_fn, evaluator = _PROGRAMS[memo]
    log("training epoch compiled earlier in this process: reusing it")
    state = init_state(lambda keys: reset(keys, arrays), nets, optimizer, ppo, key_train, restore_params)
    if several_devices:
      state = spread_over_devices(None, state)[1]
  else:
    if jax.config.jax_compilation_cache_dir:
      # JAX's tracing caches make a program's HLO, and so its persistent-cache key, depend on what this process
      # traced before; cleared, the programs get the key a fresh process gives them, so that a curriculum after its
      # imitation stage, a notebook or a later run in another process loads them instead of compiling them again.
      # The programs kept above lose their traces with it, so they go too: rebuilt, they load from that cache.
      jax.clear_caches()
      _PROGRAMS.clear()
    t_compile = time.perf_counter()
    log(f"compiling the training epoch ({ppo.num_envs} envs, {iterations} iterations per epoch)...")
    reset, epoch_fn, _ = make_training_fns(environment, wrap_env_fn, nets, optimizer, ppo, iterations,
                                           DEVICE_AXIS if several_devices else None)
    state = init_state(lambda keys: reset(keys, arrays), nets, optimizer, ppo, key_train, restore_params)
    if several_devices:
      epoch_fn, state = spread_over_devices(epoch_fn, state)
    epoch_fn = jax.jit(epoch_fn, donate_argnums=0)
    epoch_fn.lower(state, arrays).compile()  # Here, to time it; the calls below reuse it.
    log(f"compiled in {time.perf_counter() - t_compile:.1f} s")
    evaluator = None
    if ppo.run_evals:
      eval_wrapped = wrap_env_fn(eval_env or environment, episode_length=ppo.episode_length,
                                 action_repeat=ppo.action_repeat)
      evaluator = acting.Evaluator(eval_wrapped, functools.partial(make_policy, deterministic=ppo.deterministic_eval),
                                   num_eval_envs=ppo.num_eval_envs, episode_length=ppo.episode_length,
                                   action_repeat=ppo.action_repeat, key=key_eval)
    if memo is not None:
      _PROGRAMS[memo] = (reset, epoch_fn, evaluator)
  if evaluator is not None:
    evaluator._key = key_eval  # pylint: disable=protected-access  (each run evaluates as a fresh evaluator would)
    params = brax_params(state)
    metrics = evaluator.run_evaluation(params, training_metrics={})
    on_epoch(0, params, {k: float(v) for k, v in metrics.items() if np.ndim(v) == 0})
  step = 0
  for _ in range(plan.num_epochs):
    state, losses, episodes = epoch_fn(state, arrays)
    step += plan.epoch_steps
    losses, params = jax.device_get(losses), brax_params(state)
    bad = non_finite(losses, params)
    if bad:
      raise NonFiniteError(step, bad)
    metrics = {k: float(v) for k, v in jax.device_get(episodes).items()}
    metrics.update({f"training/{k}": float(np.mean(v)) for k, v in losses.items()})
    if evaluator is not None:
      metrics = evaluator.run_evaluation(params, metrics)
    on_epoch(step, params, {k: float(v) for k, v in metrics.items() if np.ndim(v) == 0})
  return brax_params(state)
