"""Latent interpolation of the paper's Eq. 4, with the weights and the phase wrap done right."""

import numpy as np
import pytest

from dfm_jax.representation import latent_blend as transitions
from dfm_jax.representation.types import Latents


def _latents(phase, f, a, b):
  return Latents(*(np.asarray(x, dtype=np.float64) for x in (phase, f, a, b)))


def test_end_points_are_a_and_b():
  a = _latents([0.1, -0.4], [1.0, 2.0], [0.5, 0.1], [0.0, 1.0])
  b = _latents([0.3, 0.45], [3.0, 1.0], [0.1, 0.3], [1.0, -1.0])
  for alpha, want in ((0.0, a), (1.0, b)):
    got = transitions.blend(a, b, alpha)
    for x, y in zip((got.phase, got.frequency, got.amplitude, got.offset),
                    (want.phase, want.frequency, want.amplitude, want.offset)):
      np.testing.assert_allclose(np.asarray(x), y, atol=1e-6)  # float32 arithmetic


def test_theta_is_linear_from_a_to_b():
  a = _latents([0.0], [1.0], [0.2], [-1.0])
  b = _latents([0.0], [3.0], [0.6], [1.0])
  mid = transitions.blend(a, b, 0.25)
  # (1 - 0.25) * A + 0.25 * B, worked by hand: f 1.5, a 0.3, b -0.5.
  np.testing.assert_allclose([mid.frequency[0], mid.amplitude[0], mid.offset[0]], [1.5, 0.3, -0.5])


def test_phase_takes_the_short_way_across_the_wrap():
  # From 0.45 to -0.45 cycles the short arc is +0.1 through the wrap at +-0.5, not -0.9 through zero.
  mid = transitions.blend(_latents([0.45], [1], [1], [0]), _latents([-0.45], [1], [1], [0]), 0.5)
  assert abs(abs(float(mid.phase[0])) - 0.5) < 1e-6  # halfway is the wrap point itself
  quarter = transitions.circular_lerp(0.45, -0.45, 0.25)
  assert float(quarter) == pytest.approx(0.475)
  # Along the path the phase never moves by more than the arc length per step.
  alphas = np.linspace(0.0, 1.0, 51)
  path = np.asarray(transitions.circular_lerp(0.45, -0.45, alphas))
  steps = np.abs(transitions.wrap_phase(np.diff(path)))
  assert steps.max() <= 0.1 / 50 + 1e-6
  assert np.all((path >= -0.5) & (path < 0.5))


def test_ramp_runs_zero_to_one_over_half_a_second():
  t = np.array([-0.1, 0.0, 0.25, 0.5, 2.0])
  np.testing.assert_allclose(np.asarray(transitions.ramp(t)), [0.0, 0.0, 0.5, 1.0, 1.0])


def test_batched_alpha_broadcasts_over_channels():
  a = _latents(np.zeros((3, 2)), np.ones((3, 2)), np.ones((3, 2)), np.zeros((3, 2)))
  b = _latents(np.zeros((3, 2)), 3 * np.ones((3, 2)), np.ones((3, 2)), np.zeros((3, 2)))
  got = transitions.blend(a, b, np.array([0.0, 0.5, 1.0]))
  np.testing.assert_allclose(np.asarray(got.frequency), [[1, 1], [2, 2], [3, 3]])
