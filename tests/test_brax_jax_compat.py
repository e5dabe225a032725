"""The device_put_replicated shim that brax 0.14.2's ppo.train needs on this jax (the peer benchmark trains with it)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from dfm_jax.experiments import brax_jax_compat


def test_replicates_on_a_leading_device_axis():
  tree = {"w": np.arange(6.0).reshape(2, 3), "step": 3}
  devices = jax.local_devices()
  out = brax_jax_compat.device_put_replicated(tree, devices)
  assert out["w"].shape == (len(devices), 2, 3)
  np.testing.assert_array_equal(np.asarray(out["w"][0]), tree["w"])
  assert int(out["step"][0]) == 3
  assert jax.device_put_replicated is not None  # installed (or original kept)
  # pmap consumes it as replicated input.
  summed = jax.pmap(lambda t: t["w"].sum())(out)
  assert float(summed[0]) == pytest.approx(15.0)


def test_mesh_axis_matches_brax_pmap_axis():
  """Outputs of brax's pmapped epoch carry its axis name; the replicated input must too, or epoch 2 recompiles."""
  from brax.training.agents.ppo import train as ppo
  assert brax_jax_compat.PMAP_AXIS == ppo._PMAP_AXIS_NAME  # pylint: disable=protected-access
  out = brax_jax_compat.device_put_replicated(np.zeros(2), jax.local_devices())
  assert out.sharding.mesh.axis_names == (ppo._PMAP_AXIS_NAME,)  # pylint: disable=protected-access
