"""The gait equation of Bing et al. (2019), as the authors ran it and as printed.

`GaitEquation` is a dm_env policy (`policy(timestep) -> action`) so that
grid search, Bayesian optimisation, tests and logging drive it exactly as
they drive PPO. It takes a `convention`:

``'authors'`` (default): what produced the paper's gait results, read from
the authors' code. For joint i = 1..N counted from the head (N = 8),

    phi_i(t) = b + A (i y / N + 1 - y) cos(omega pi t - lambda i)
    ctrl_i   = -phi_i (1 - exp(-0.5 t))

with omega in units of pi rad/s (Table 1's 0.25 ... 3 mean 0.25 pi ...
3 pi rad/s), t = (k + 1) * 50 ms at control step k, phi in radians sent as
the servo's ctrl (clamped to +-1.5 by the actuator), a soft start, and a
closed-loop steering bias b = -(heading error in degrees) / 100, the heading
error being the task's `heading_error` observation. Grid: lambda 40-180 deg
(15 values), A 40-120 deg (9).

``'paper'``: the printed equation 9,

    phi(n, t) = (n / N x + y) A sin(omega t + lambda n),  x = 1 - y,

open loop, omega in rad/s, t = k * 50 ms, n counted from the tail (so the
wave runs head to tail and the head joint has the largest amplitude), phi a
joint angle clipped to +-90 deg and mapped linearly onto the action range
(+-1.5 <-> +-90 deg, the paper's text). Grid as printed: A 40-180 deg
(15 values), lambda 40-120 deg (9).

The table in docs/robot.md, "Paper against code" lists these differences.
`actions` computes a step's actions for a whole batch of parameter sets at
once; the policy and the batched engine both call it, so both engines see
bit-identical controls.
"""

from __future__ import annotations

import math
from typing import Mapping

import dm_env
import numpy as np

__all__ = ['CONTROL_TIMESTEP', 'ACTION_LIMIT', 'JOINT_LIMIT', 'ACTION_PER_RAD',
    'SOFT_START_RATE', 'STEERING_GAIN_DEG', 'DEFAULT_CTRL_RANGE',
    'HEADING_KEY', 'REFERENCE_GAIT', 'CONVENTIONS', 'DEFAULT_CONVENTION',
    'PARAMETERS', 'PARAMETER_COLUMNS', 'GRID_VALUES', 'TABLE1_VALUES',
    'OMEGA_BAND_WIDTH', 'N_OMEGA_BANDS', 'BO_BOUNDS', 'VALID_RANGES',
    'TABLE1_RANGES', 'omega_band', 'check_convention', 'check_parameters',
    'step_time', 'actions', 'is_closed_loop', 'GaitEquation']

CONTROL_TIMESTEP = 0.05  # s per policy call (the task's control step).
ACTION_LIMIT = 1.5  # the task's action range.
JOINT_LIMIT = math.pi / 2  # rad, the paper convention's clip of phi.
ACTION_PER_RAD = ACTION_LIMIT / JOINT_LIMIT  # the paper's linear map.
SOFT_START_RATE = 0.5  # 1/s, the authors' (1 - exp(-0.5 t)).
STEERING_GAIN_DEG = 100.0  # the authors' b = -error_deg / 100.
DEFAULT_CTRL_RANGE = 1.5  # the authors' servo ctrl range (bing2019 preset).
HEADING_KEY = 'heading_error'  # the observation the closed loop reads.

# A mid-grid gait of the authors' Table 1 (omega in pi rad/s, y, A deg,
# lambda deg): what benchmarks and model checks drive the snake with.
REFERENCE_GAIT = (1.0, 0.2, 80.0, 120.0)
CONVENTIONS = ('authors', 'paper')
DEFAULT_CONVENTION = 'authors'
PARAMETERS = ('omega', 'y', 'amplitude_deg', 'lambda_deg')
# Result-table column of each parameter (omega's unit follows the
# convention, recorded in the `convention` column).
PARAMETER_COLUMNS = {'omega': 'omega', 'y': 'y',
                     'amplitude_deg': 'amplitude_deg',
                     'lambda_deg': 'lambda_deg'}
_OMEGAS = tuple(0.25 * k for k in range(1, 13))
_Y = (0.1, 0.2, 0.3, 0.4)
_TO_180 = tuple(float(a) for a in range(40, 181, 10))
_TO_120 = tuple(float(a) for a in range(40, 121, 10))
# The grid of each convention: 12 x 4 x 15 x 9 = 6480 sets either way.
GRID_VALUES = {
    'authors': {'omega': _OMEGAS, 'y': _Y, 'amplitude_deg': _TO_120,
                'lambda_deg': _TO_180},
    'paper': {'omega': _OMEGAS, 'y': _Y, 'amplitude_deg': _TO_180,
              'lambda_deg': _TO_120},
}
TABLE1_VALUES = GRID_VALUES[DEFAULT_CONVENTION]
# Bayesian optimisation: omega within band k = [k/4, (k+1)/4], k = 0..11, and
# these bounds on the other parameters (the authors' code; the paper: "the
# same boundaries as Table 1").
OMEGA_BAND_WIDTH = 0.25
N_OMEGA_BANDS = 12
BO_BOUNDS = {
    'authors': {'y': (0.1, 0.5), 'amplitude_deg': (40.0, 130.0),
                'lambda_deg': (40.0, 190.0)},
    'paper': {'y': (0.1, 0.4), 'amplitude_deg': (40.0, 180.0),
              'lambda_deg': (40.0, 120.0)},
}
# Values accepted without allow_out_of_range: the grid and the BO bounds.
VALID_RANGES = {
    c: {'omega': (0.0, 3.0),
        **{k: (min(min(GRID_VALUES[c][k]), BO_BOUNDS[c][k][0]),
               max(max(GRID_VALUES[c][k]), BO_BOUNDS[c][k][1]))
           for k in BO_BOUNDS[c]}}
    for c in CONVENTIONS}
TABLE1_RANGES = VALID_RANGES[DEFAULT_CONVENTION]
_RANGE_TOLERANCE = 1e-9  # relative slack, so that 0.1 * 3 style values pass.


def omega_band(k: int) -> tuple[float, float]:
  """The omega bounds of BO band k (0-based), as the authors' code draws."""
  if not isinstance(k, (int, np.integer)) or not 0 <= k < N_OMEGA_BANDS:
    raise ValueError(f'omega band must be an integer in [0, '
                     f'{N_OMEGA_BANDS}), got {k!r}.')
  return (k * OMEGA_BAND_WIDTH, (k + 1) * OMEGA_BAND_WIDTH)


def check_convention(convention: str) -> str:
  if convention not in CONVENTIONS:
    raise ValueError(f'Unknown gait convention {convention!r}; valid: '
                     f'{list(CONVENTIONS)}.')
  return convention


def check_parameters(omega, y, amplitude_deg, lambda_deg, *,
                     convention: str = DEFAULT_CONVENTION,
                     allow_out_of_range: bool = False
                     ) -> dict[str, np.ndarray]:
  """Validates gait parameters and returns them as float arrays.

  Scalars and arrays mix freely; every non-scalar parameter must have the
  same shape (the batch of parameter sets), scalars are broadcast to it.

  Raises:
    ValueError: Naming the parameter that is not numeric, not finite, of a
      mismatched shape, or (unless allowed) outside the convention's grid
      and BO ranges (`VALID_RANGES`).
  """
  ranges = VALID_RANGES[check_convention(convention)]
  values = {}
  for name, value in zip(PARAMETERS, (omega, y, amplitude_deg, lambda_deg)):
    try:
      array = np.asarray(value)
      if array.dtype.kind not in 'biuf':
        raise TypeError
      values[name] = array.astype(np.float64)
    except (TypeError, ValueError) as e:
      raise ValueError(f'{name} must be numeric, got {value!r}.') from e
  shape = _common_shape(values)
  for name, array in values.items():
    bad = ~np.isfinite(array)
    if bad.any():
      raise ValueError(f'{name} must be finite, got {array[bad].ravel()[:3]}.')
    if not allow_out_of_range:
      lo, hi = ranges[name]
      slack = _RANGE_TOLERANCE * max(abs(lo), abs(hi))
      outside = (array < lo - slack) | (array > hi + slack)
      if outside.any():
        raise ValueError(
            f'{name} = {array[outside].ravel()[:3]} lies outside the '
            f'{convention!r} range [{lo}, {hi}] (the grid and BO bounds); '
            'the command line keeps to it, and in Python '
            'allow_out_of_range=True accepts it.')
  return {name: np.broadcast_to(a, shape) for name, a in values.items()}


def _common_shape(values: Mapping[str, np.ndarray]) -> tuple[int, ...]:
  """The one shape all non-scalar parameters share; names the odd one out."""
  shape, first = (), None
  for name, array in values.items():
    if array.ndim == 0:
      continue
    if first is None:
      shape, first = array.shape, name
    elif array.shape != shape:
      raise ValueError(f'{name} has shape {array.shape} but {first} has '
                       f'shape {shape}; parameter arrays must match.')
  return shape


def step_time(step: int, convention: str) -> float:
  """The gait's t at control step `step` (0-based), s."""
  offset = 1 if convention == 'authors' else 0
  return (step + offset) * CONTROL_TIMESTEP


def actions(params: Mapping[str, np.ndarray], step: int,
            heading_error: np.ndarray | float, *,
            convention: str = DEFAULT_CONVENTION, n_joints: int = 8,
            ctrl_range: float = DEFAULT_CTRL_RANGE) -> np.ndarray:
  """One control step's actions for a batch of parameter sets.

  Pure and vectorised; `params` as returned by `check_parameters`, of one
  shape S.

  Args:
    params: The four parameters, arrays of shape S.
    step: The control step, 0-based.
    heading_error: The task's `heading_error` (rad), shape S or scalar;
      only the 'authors' convention reads it.
    convention: 'authors' or 'paper'.
    n_joints: N.
    ctrl_range: The servo's symmetric ctrl range: the 'authors' convention
      sends phi as ctrl, which is the action times ctrl_range / 1.5.

  Returns:
    Actions in the task's units, shape S + (n_joints,), head joint first.
  """
  t = step_time(step, convention)
  omega, y, amplitude, lam = (
      np.asarray(params[k], dtype=np.float64)[..., None] for k in PARAMETERS)
  amplitude, lam = np.deg2rad(amplitude), np.deg2rad(lam)
  if convention == 'authors':
    i = np.arange(1, n_joints + 1, dtype=np.float64)
    bias = -np.degrees(np.asarray(heading_error, dtype=np.float64)
                       ) / STEERING_GAIN_DEG
    bias = np.broadcast_to(bias, omega.shape[:-1])[..., None]
    phi = bias + amplitude * (i * y / n_joints + 1 - y) * np.cos(
        omega * math.pi * t - lam * i)
    ctrl = -phi * (1.0 - math.exp(-SOFT_START_RATE * t))
    return ctrl * (ACTION_LIMIT / ctrl_range)
  check_convention(convention)
  n = n_joints + 1 - np.arange(1, n_joints + 1, dtype=np.float64)
  envelope = (n / n_joints) * (1.0 - y) + y
  phi = envelope * amplitude * np.sin(omega * t + lam * n)
  return np.clip(phi, -JOINT_LIMIT, JOINT_LIMIT) * ACTION_PER_RAD


def is_closed_loop(convention: str) -> bool:
  """Whether the convention reads the heading error (needs feedback)."""
  return check_convention(convention) == 'authors'


class GaitEquation:
  """Gait-equation policy: `policy(timestep) -> action`.

  Keeps its own step counter, reset by a FIRST timestep. The 'authors'
  convention steers with the observation's `heading_error`; the 'paper'
  convention is open loop.
  """

  def __init__(self, omega: float, y: float, amplitude_deg: float,
               lambda_deg: float, *, convention: str = DEFAULT_CONVENTION,
               allow_out_of_range: bool = False, n_joints: int = 8,
               ctrl_range: float = DEFAULT_CTRL_RANGE):
    """Builds the policy.

    Args:
      omega: Temporal frequency: pi rad/s ('authors') or rad/s ('paper').
      y: Linear reduction y.
      amplitude_deg: Amplitude A, degrees.
      lambda_deg: Spatial frequency lambda, degrees.
      convention: 'authors' (default) or 'paper'; see the module doc.
      allow_out_of_range: Accept finite values outside the ranges.
      n_joints: The snake's joints (N).
      ctrl_range: The servo's ctrl range ('authors' convention; 1.5 for the
        authors' robot, pi / 2 for the `light` preset).

    Raises:
      ValueError: A parameter is not a finite scalar, or is outside the
        convention's ranges without `allow_out_of_range`; an unknown
        convention.
    """
    for name, value in zip(PARAMETERS, (omega, y, amplitude_deg, lambda_deg)):
      if np.ndim(value) != 0:
        raise ValueError(f'{name} must be a scalar, got shape '
                         f'{np.shape(value)}.')
    if not (isinstance(n_joints, (int, np.integer)) and n_joints >= 1):
      raise ValueError(f'n_joints must be an integer >= 1, got {n_joints!r}.')
    if not ctrl_range > 0:
      raise ValueError(f'ctrl_range must be > 0, got {ctrl_range!r}.')
    p = check_parameters(omega, y, amplitude_deg, lambda_deg,
                         convention=convention,
                         allow_out_of_range=allow_out_of_range)
    self._params = {name: float(value) for name, value in p.items()}
    self._convention = convention
    self._n_joints = int(n_joints)
    self._ctrl_range = float(ctrl_range)
    self._step = 0

  @classmethod
  def for_env(cls, env, *args, **kwargs) -> 'GaitEquation':
    """A gait sized for `env`'s snake (joints and ctrl range)."""
    config = env.task.snake.config
    kwargs.setdefault('n_joints', config.n_joints)
    kwargs.setdefault('ctrl_range', config.ctrl_range)
    return cls(*args, **kwargs)

  @property
  def params(self) -> dict[str, float]:
    """The four parameters by name, as `GaitEquation(**params)` takes them."""
    return dict(self._params)

  @property
  def convention(self) -> str:
    return self._convention

  def columns(self) -> dict[str, object]:
    """The parameters under their result-table column names."""
    return {**{PARAMETER_COLUMNS[k]: v for k, v in self._params.items()},
            'convention': self._convention}

  def reset(self) -> None:
    """Restarts the gait at its first step."""
    self._step = 0

  def __call__(self, timestep: dm_env.TimeStep) -> np.ndarray:
    if timestep.first():
      self._step = 0
    error = 0.0
    if self._convention == 'authors':
      try:
        error = float(np.ravel(timestep.observation[HEADING_KEY])[0])
      except (KeyError, TypeError, IndexError) as e:
        raise ValueError(
            f"the 'authors' gait steers with the observation "
            f"{HEADING_KEY!r}, which this timestep lacks; use a snake_suite "
            "task or convention='paper'.") from e
    action = actions(self._params, self._step, error,
                     convention=self._convention, n_joints=self._n_joints,
                     ctrl_range=self._ctrl_range)
    self._step += 1
    return action

  def __repr__(self) -> str:
    args = ', '.join(f'{k}={v:g}' for k, v in self._params.items())
    return f'GaitEquation({args}, convention={self._convention!r})'
