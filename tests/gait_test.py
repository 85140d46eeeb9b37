"""The gait equation: formula, joint numbering, validation, policy."""

import dm_env
import numpy as np
import pytest

from snake_suite import snake as snake_task
from snake_suite.agents import GaitEquation
from snake_suite.agents import gait

N = gait.N_JOINTS


def _phi_by_hand(omega, y, a_deg, lam_deg, t, j):
  """The paper's eq. 9 written out, n counted from the tail."""
  n = N + 1 - j
  x = 1 - y
  return (n / N * x + y) * np.deg2rad(a_deg) * np.sin(
      omega * t + np.deg2rad(lam_deg) * n)


def test_angles_follow_the_equation():
  times = np.array([0.0, 0.05, 1.3, 7.25])
  phi = gait.joint_angles(1.7, 0.3, 60.0, 75.0, times)
  assert phi.shape == (4, N)
  for k, t in enumerate(times):
    for j in range(1, N + 1):
      assert phi[k, j - 1] == pytest.approx(
          _phi_by_hand(1.7, 0.3, 60.0, 75.0, t, j), abs=1e-12)


def test_wave_travels_from_head_to_tail():
  # Joint j's motion reappears at joint j + 1 a lag lambda / omega later.
  omega, lam = 2.0, np.deg2rad(50.0)
  t = np.linspace(0, 5, 11)
  phi_now = gait.joint_angles(omega, 0.2, 60.0, 50.0, t)
  phi_later = gait.joint_angles(omega, 0.2, 60.0, 50.0, t + lam / omega)
  n = gait.joint_numbers()
  envelope = n / N * 0.8 + 0.2
  for j in range(N - 1):
    np.testing.assert_allclose(phi_later[:, j + 1] / envelope[j + 1],
                               phi_now[:, j] / envelope[j], atol=1e-12)


def test_amplitude_is_largest_at_the_head_and_clipped():
  t = np.arange(400) * 0.05  # several periods at omega = 3.
  peak = np.abs(gait.joint_angles(3.0, 0.1, 60.0, 40.0, t)).max(axis=0)
  assert np.all(np.diff(peak) < 0)  # shrinks from head to tail.
  assert peak[0] == pytest.approx(np.deg2rad(60.0), rel=1e-3)
  clipped = gait.joint_angles(3.0, 0.4, 180.0, 40.0, t)
  assert np.abs(clipped).max() == gait.JOINT_LIMIT


def test_control_sequence_is_in_action_units_and_batched():
  omegas = np.array([0.5, 1.0, 3.0])
  actions = gait.control_sequence(omegas, 0.2, 180.0, 90.0, steps=30)
  assert actions.shape == (3, 30, N)
  assert np.abs(actions).max() == pytest.approx(snake_task.ACTION_LIMIT)
  single = gait.control_sequence(1.0, 0.2, 180.0, 90.0, steps=30)
  np.testing.assert_array_equal(actions[1], single)
  np.testing.assert_allclose(
      single * snake_task.ACTION_TO_ANGLE,
      gait.joint_angles(1.0, 0.2, 180.0, 90.0, np.arange(30) * 0.05))


def test_policy_replays_the_sequence_and_restarts_on_first():
  policy = GaitEquation(1.25, 0.3, 90.0, 70.0)
  expected = gait.control_sequence(1.25, 0.3, 90.0, 70.0, steps=1003)
  first, mid = dm_env.restart(None), dm_env.transition(0.0, None)
  actions = [policy(first)] + [policy(mid) for _ in range(1002)]
  np.testing.assert_array_equal(np.array(actions), expected)  # past a block.
  np.testing.assert_array_equal(policy(first), expected[0])
  np.testing.assert_array_equal(policy(mid), expected[1])
  assert policy.params == {'omega': 1.25, 'y': 0.3, 'amplitude_deg': 90.0,
                           'lambda_deg': 70.0}
  assert policy.columns()['omega_rad_s'] == 1.25


@pytest.mark.parametrize('name, kwargs', [
    ('omega', dict(omega=3.5)), ('y', dict(y=0.05)),
    ('amplitude_deg', dict(amplitude_deg=200.0)),
    ('lambda_deg', dict(lambda_deg=10.0))])
def test_out_of_range_needs_permission(name, kwargs):
  params = dict(omega=1.0, y=0.2, amplitude_deg=90.0, lambda_deg=60.0)
  params.update(kwargs)
  with pytest.raises(ValueError, match=f'{name}.*outside the Table 1'):
    GaitEquation(**params)
  policy = GaitEquation(**params, allow_out_of_range=True)
  assert np.all(np.isfinite(policy(dm_env.restart(None))))


@pytest.mark.parametrize('name', gait.PARAMETERS)
@pytest.mark.parametrize('bad', [np.nan, np.inf, 'fast'])
def test_non_finite_or_non_numeric_parameters_are_named(name, bad):
  params = dict(omega=1.0, y=0.2, amplitude_deg=90.0, lambda_deg=60.0)
  params[name] = bad
  with pytest.raises(ValueError, match=name):
    GaitEquation(**params, allow_out_of_range=True)


def test_shape_mismatch_is_named():
  with pytest.raises(ValueError, match='lambda_deg has shape'):
    gait.control_sequence([1.0, 2.0], 0.2, 90.0, [60.0, 70.0, 80.0], 5)
  with pytest.raises(ValueError, match='y must be a scalar'):
    GaitEquation(1.0, [0.2, 0.3], 90.0, 60.0)
  with pytest.raises(ValueError, match='steps'):
    gait.control_sequence(1.0, 0.2, 90.0, 60.0, -1)


def test_table1_has_the_papers_sizes():
  sizes = [len(gait.TABLE1_VALUES[k]) for k in gait.PARAMETERS]
  assert sizes == [12, 4, 15, 9]
  assert gait.TABLE1_RANGES == {'omega': (0.25, 3.0), 'y': (0.1, 0.4),
                                'amplitude_deg': (40.0, 180.0),
                                'lambda_deg': (40.0, 120.0)}
