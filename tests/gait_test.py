"""The gait equation in both conventions: formula, validation, policy."""

import math

import dm_env
import numpy as np
import pytest

from snake_suite import suite
from snake_suite.agents import GaitEquation, gait

N = 8


def _authors_by_hand(omega, y, a_deg, lam_deg, k, error_rad, i):
  """The authors' code written out: joint i from the head, step k."""
  t = (k + 1) * 0.05
  b = -math.degrees(error_rad) / 100
  amp = math.radians(a_deg) * (i * y / N + 1 - y)
  phi = b + amp * math.cos(omega * math.pi * t - math.radians(lam_deg) * i)
  return -phi * (1 - math.exp(-0.5 * t))


def _paper_by_hand(omega, y, a_deg, lam_deg, k, j):
  """The printed eq. 9, n from the tail, mapped +-90 deg -> +-1.5."""
  t = k * 0.05
  n = N + 1 - j
  phi = (n / N * (1 - y) + y) * math.radians(a_deg) * math.sin(
      omega * t + math.radians(lam_deg) * n)
  return max(-math.pi / 2, min(math.pi / 2, phi)) * 1.5 / (math.pi / 2)


def _params(*values):
  return gait.check_parameters(*values, convention='authors',
                               allow_out_of_range=True)


@pytest.mark.parametrize('k, error', [(0, 0.0), (3, 0.2), (57, -0.7)])
def test_authors_convention_follows_their_code(k, error):
  params = _params(1.7, 0.3, 60.0, 75.0)
  got = gait.actions(params, k, error, convention='authors')
  for i in range(1, N + 1):
    assert got[i - 1] == pytest.approx(
        _authors_by_hand(1.7, 0.3, 60.0, 75.0, k, error, i), abs=1e-12)


@pytest.mark.parametrize('k', [0, 1, 26, 140])
def test_paper_convention_follows_the_printed_equation(k):
  params = gait.check_parameters(2.0, 0.2, 150.0, 50.0, convention='paper')
  got = gait.actions(params, k, 0.0, convention='paper')
  for j in range(1, N + 1):
    assert got[j - 1] == pytest.approx(
        _paper_by_hand(2.0, 0.2, 150.0, 50.0, k, j), abs=1e-12)


def test_soft_start_and_steering_bias():
  params = _params(1.0, 0.2, 80.0, 100.0)
  # The soft start scales everything: early actions are small.
  early = np.abs(gait.actions(params, 0, 0.0)).max()
  late = np.abs(gait.actions(params, 400, 0.0)).max()
  assert early < 0.05 * late
  # A heading error of +10 deg shifts every joint by +0.1 (times the ramp).
  t = gait.step_time(400, 'authors')
  shift = gait.actions(params, 400, math.radians(10.0)) - gait.actions(
      params, 400, 0.0)
  np.testing.assert_allclose(shift, 0.1 * (1 - math.exp(-0.5 * t)),
                             rtol=1e-12)


def test_batch_rows_equal_single_sets():
  omegas = np.array([0.5, 1.0, 3.0])
  batch = gait.actions(_params(omegas, 0.2, 120.0, 90.0), 7,
                       np.array([0.1, -0.2, 0.0]))
  assert batch.shape == (3, N)
  single = gait.actions(_params(1.0, 0.2, 120.0, 90.0), 7, -0.2)
  np.testing.assert_array_equal(batch[1], single)


def test_ctrl_range_scales_the_authors_action():
  params = _params(1.0, 0.2, 80.0, 100.0)
  default = gait.actions(params, 50, 0.1)
  light = gait.actions(params, 50, 0.1, ctrl_range=math.pi / 2)
  np.testing.assert_allclose(light, default * 1.5 / (math.pi / 2))


def test_policy_steers_with_the_observation_and_restarts_on_first():
  policy = GaitEquation(1.25, 0.3, 90.0, 70.0)
  first = dm_env.restart({'heading_error': np.array([0.0])})
  mid = dm_env.transition(0.0, {'heading_error': np.array([0.3])})
  a0, a1 = policy(first), policy(mid)
  np.testing.assert_array_equal(a0, gait.actions(policy.params, 0, 0.0))
  np.testing.assert_array_equal(a1, gait.actions(policy.params, 1, 0.3))
  np.testing.assert_array_equal(policy(first), a0)
  assert policy.params == {'omega': 1.25, 'y': 0.3, 'amplitude_deg': 90.0,
                           'lambda_deg': 70.0}
  assert policy.columns()['convention'] == 'authors'


def test_authors_policy_without_heading_error_is_refused():
  with pytest.raises(ValueError, match='heading_error'):
    GaitEquation(1.0, 0.2, 80.0, 100.0)(dm_env.restart({}))
  open_loop = GaitEquation(1.0, 0.2, 80.0, 100.0, convention='paper')
  assert np.isfinite(open_loop(dm_env.restart({}))).all()


def test_policy_sizes_itself_for_the_env():
  env = suite.load('snake', 'track_velocity',
                   task_kwargs={'n_modules': 5, 'random': 0})
  policy = GaitEquation.for_env(env, 1.0, 0.2, 80.0, 100.0)
  action = policy(env.reset())
  assert action.shape == (4,)
  env.step(action)


@pytest.mark.parametrize('convention, name, value', [
    ('authors', 'omega', 3.5), ('authors', 'y', 0.05),
    ('authors', 'amplitude_deg', 140.0), ('authors', 'lambda_deg', 200.0),
    ('paper', 'amplitude_deg', 190.0), ('paper', 'lambda_deg', 130.0)])
def test_out_of_range_needs_permission(convention, name, value):
  params = dict(omega=1.0, y=0.2, amplitude_deg=90.0, lambda_deg=60.0)
  params[name] = value
  with pytest.raises(ValueError, match=f'{name}.*outside the {convention!r}'):
    GaitEquation(**params, convention=convention)
  policy = GaitEquation(**params, convention=convention,
                        allow_out_of_range=True)
  assert np.all(np.isfinite(policy(dm_env.restart(
      {'heading_error': np.zeros(1)}))))


@pytest.mark.parametrize('name', gait.PARAMETERS)
@pytest.mark.parametrize('bad', [np.nan, np.inf, 'fast', 1j])
def test_non_finite_or_non_numeric_parameters_are_named(name, bad):
  params = dict(omega=1.0, y=0.2, amplitude_deg=90.0, lambda_deg=60.0)
  params[name] = bad
  with pytest.raises(ValueError, match=name):
    GaitEquation(**params, allow_out_of_range=True)


def test_bad_convention_and_shapes_are_named():
  with pytest.raises(ValueError, match="Unknown gait convention 'printed'"):
    GaitEquation(1.0, 0.2, 90.0, 60.0, convention='printed')
  with pytest.raises(ValueError, match='lambda_deg has shape'):
    gait.check_parameters([1.0, 2.0], 0.2, 90.0, [60.0, 70.0, 80.0])
  with pytest.raises(ValueError, match='y must be a scalar'):
    GaitEquation(1.0, [0.2, 0.3], 90.0, 60.0)
  with pytest.raises(ValueError, match='omega band'):
    gait.omega_band(12)


def test_grids_follow_the_code_and_the_printed_table():
  for convention in gait.CONVENTIONS:
    sizes = [len(gait.GRID_VALUES[convention][k]) for k in gait.PARAMETERS]
    assert int(np.prod(sizes)) == 6480
  authors = gait.GRID_VALUES['authors']
  assert (min(authors['lambda_deg']), max(authors['lambda_deg'])) == (40, 180)
  assert (min(authors['amplitude_deg']),
          max(authors['amplitude_deg'])) == (40, 120)
  paper = gait.GRID_VALUES['paper']
  assert (min(paper['amplitude_deg']), max(paper['amplitude_deg'])) == (40, 180)
  assert gait.omega_band(0) == (0.0, 0.25)
  assert gait.omega_band(11) == (2.75, 3.0)
  assert gait.BO_BOUNDS['authors']['lambda_deg'] == (40.0, 190.0)
