"""Restores `jax.device_put_replicated` for brax 0.14.2 on jax >= 0.10, for the peer benchmark (`bench_peer`), which
trains MuJoCo Playground's Go1 with brax's own `ppo.train` as Playground does; dfm_jax's trainer does not need it.

brax 0.14.2's `ppo.train` (and `brax.training.pmap.bcast_local_devices`) replicate the training state with
`jax.device_put_replicated`, which jax 0.10 removed (brax issue #671). Importing this module puts back a function
with the same contract: a pytree whose leaves gain a leading axis of `len(devices)`, one shard on each device, as
`jax.pmap` expects. On a jax that still has the original, nothing is changed.

The shards live on a one-axis mesh named like brax's pmap axis ("i"): the state that a pmapped training epoch
returns carries that mesh, and a different name would make brax compile its training epoch a second time.
"""

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec


PMAP_AXIS = "i"  # brax.training.agents.ppo.train._PMAP_AXIS_NAME


def device_put_replicated(tree, devices):
  """Copies every leaf of `tree` to each of `devices`, stacked on a new leading axis."""
  devices = list(devices)
  sharding = NamedSharding(Mesh(np.array(devices), (PMAP_AXIS,)), PartitionSpec(PMAP_AXIS))

  def put(leaf):
    leaf = jnp.asarray(leaf)
    return jax.device_put(jnp.broadcast_to(leaf, (len(devices),) + leaf.shape), sharding)

  return jax.tree.map(put, tree)


if not hasattr(jax, "device_put_replicated"):
  jax.device_put_replicated = device_put_replicated
