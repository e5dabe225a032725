"""Latent interpolation between two dances (the paper's Eq. 4, with its two slips fixed).

Eq. 4 as printed, θ_{A→B} = α θ_A + (1 − α) θ_B with α ramped from 0 to 1, starts at B and ends at A: the weights
are swapped. It also mixes φ linearly, which jumps by a whole cycle where a wrapped phase crosses ±0.5. Here
θ = (f, a, b) goes linearly from A to B, (1 − α) θ_A + α θ_B, and φ moves along the shorter arc of the circle.
"""

import jax.numpy as jnp

from dfm_jax.representation.types import Latents

TRANSITION_S = 0.5  # Paper, Hardware Inference: "set to 0.5 seconds".


def wrap_phase(phase):
  """Maps a phase in cycles to [-0.5, 0.5), FLD's convention."""
  return (phase + 0.5) % 1.0 - 0.5


def circular_lerp(phase_a, phase_b, alpha):
  """Phase a fraction `alpha` of the way from a to b along the shorter arc, in cycles."""
  return wrap_phase(phase_a + alpha * wrap_phase(phase_b - phase_a))


def blend(latents_a: Latents, latents_b: Latents, alpha) -> Latents:
  """Eq. 4 (corrected): alpha = 0 gives A, alpha = 1 gives B; alpha broadcasts over the channel axis."""
  alpha = jnp.asarray(alpha)[..., None] if jnp.ndim(alpha) else jnp.asarray(alpha)
  lerp = lambda x, y: (1.0 - alpha) * x + alpha * y
  return Latents(phase=circular_lerp(latents_a.phase, latents_b.phase, alpha),
                 frequency=lerp(latents_a.frequency, latents_b.frequency),
                 amplitude=lerp(latents_a.amplitude, latents_b.amplitude),
                 offset=lerp(latents_a.offset, latents_b.offset))


def ramp(time_since_switch, duration: float = TRANSITION_S):
  """α of a transition `time_since_switch` seconds after the switch: 0 → 1 linearly over `duration`."""
  return jnp.clip(jnp.asarray(time_since_switch) / duration, 0.0, 1.0)
