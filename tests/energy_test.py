"""The energy metrics against hand-computed values."""

import numpy as np
import pytest

from snake_suite.physics import energy


def test_power_terms_by_hand():
  tau = np.array([[1.0, -2.0, 0.5], [0.0, 3.0, -1.0]])
  dphi = np.array([[2.0, 1.0, -4.0], [5.0, -1.0, -1.0]])
  np.testing.assert_array_equal(energy.joint_power(tau, dphi),
                                [[2.0, 2.0, 2.0], [0.0, 3.0, 1.0]])
  np.testing.assert_array_equal(energy.total_power(tau, dphi), [6.0, 4.0])
  np.testing.assert_array_equal(
      energy.power_profile(energy.joint_power(tau, dphi)), [1.0, 2.5, 1.5])


def test_normalised_power_is_the_mean_joint_fraction():
  # Two joints, torque limit 3.5 N m, 2 rad/s: full power is 7 W per joint.
  per_joint = np.array([7.0, 3.5])
  p_hat = energy.normalised_power(per_joint.sum(), 2, 3.5, phi_dot_max=2.0)
  assert p_hat == pytest.approx(np.mean(per_joint / 7.0))
  with pytest.raises(ValueError, match='phi_dot_max'):
    energy.normalised_power(1.0, 2, 3.5, phi_dot_max=0.0)


def test_appv_and_cot():
  assert energy.appv(3.0, 0.15) == pytest.approx(20.0)
  assert energy.cost_of_transport(3.0, 0.15, mass=10.0) == pytest.approx(
      3.0 / (10.0 * 9.81 * 0.15))
  assert energy.appv(3.0, 0.0) == np.inf
  assert energy.appv(3.0, -0.1) == np.inf
  np.testing.assert_array_equal(energy.appv(np.array([2.0, 2.0]),
                                            np.array([0.5, 0.0])), [4.0, np.inf])


def test_power_floor_rolls_then_slides():
  c, r, n, mu, wheels = 0.002, 0.05, 5.0, 1.0, 18
  a_star = energy.rolling_limit_speed(c, r, n, mu)
  assert a_star == pytest.approx(mu * n * r**2 / (2 * c))
  v = 0.2
  assert v < a_star
  assert energy.power_floor(v, wheels, c, r, n, mu) == pytest.approx(
      wheels * c * (v / r) ** 2)
  # Past a*, each extra m/s costs mu N per wheel: the slope of rolling at a*.
  above = energy.power_floor(a_star + 0.1, wheels, c, r, n, mu)
  assert above == pytest.approx(
      wheels * (c * (a_star / r) ** 2 + mu * n * 0.1))
  assert energy.power_floor(-0.1, wheels, c, r, n, mu) == 0.0
  floor = energy.power_floor(np.linspace(0, 2 * a_star, 50), wheels, c, r, n,
                             mu)
  assert np.all(np.diff(floor) > 0)
