"""The gait equation of Bing et al. (2019), eq. 9, as an open-loop policy.

    phi(n, t) = (n / N * x + y) * A * sin(omega * t + lambda * n),  x = 1 - y

`GaitEquation` is a dm_env policy (`policy(timestep) -> action`) so that
grid search, Bayesian optimisation, tests and logging drive it exactly as
they drive PPO. Because the gait is open loop, `control_sequence` also
produces a whole episode of actions for many parameter sets at once; the
batched engine (`snake_suite.batched`) feeds those to `mujoco.rollout`, and
the policy reads its actions from the same function, so both engines see
bit-identical controls.

Joint numbering: the paper does not say which end n = 1 is. Here n counts
joints from the TAIL: n = N + 1 - j for the environment's joint j (j = 1
between head and second module). With that choice the printed equation's
wave travels from head to tail (the phase omega t + lambda n is constant
where j grows with t), which drives the snake head first, and the amplitude
factor n / N x + y is largest (1) at the head joint and smallest
(x / N + y) at the tail, matching the paper's remark that the head joint
spends most power.

Units: omega in rad/s (t in s, t = k * 50 ms for control step k), A and
lambda in degrees. Angles beyond the joint range (+-90 deg; A reaches
180 deg) are clipped to it, as the servo would.
"""

from __future__ import annotations

import math
from typing import Mapping

import dm_env
import numpy as np

from snake_suite import snake as snake_task
from snake_suite.models import snake as snake_model

N_JOINTS = snake_model.N_MODULES - 1  # N of the equation.
CONTROL_TIMESTEP = snake_task.CONTROL_TIMESTEP  # s per policy call.
JOINT_LIMIT = snake_model.JOINT_RANGE  # rad, clip of phi.
ACTION_LIMIT = snake_task.ACTION_LIMIT
ACTION_TO_ANGLE = snake_task.ACTION_TO_ANGLE  # rad per action unit.
# Policies compute actions in blocks of this many steps and cache them.
_BLOCK_STEPS = 1000

PARAMETERS = ('omega', 'y', 'amplitude_deg', 'lambda_deg')
# Result-table column of each parameter: units in the name.
PARAMETER_COLUMNS = {'omega': 'omega_rad_s', 'y': 'y',
                     'amplitude_deg': 'amplitude_deg',
                     'lambda_deg': 'lambda_deg'}
# The paper's Table 1: the grid values; their extremes are the BO bounds.
TABLE1_VALUES = {
    'omega': tuple(0.25 * k for k in range(1, 13)),  # rad/s
    'y': (0.1, 0.2, 0.3, 0.4),
    'amplitude_deg': tuple(float(a) for a in range(40, 181, 10)),
    'lambda_deg': tuple(float(a) for a in range(40, 121, 10)),
}
TABLE1_RANGES = {name: (min(v), max(v)) for name, v in TABLE1_VALUES.items()}
# Relative slack on the range check, so that 0.1 * 3 style values pass.
_RANGE_TOLERANCE = 1e-9


def check_parameters(omega, y, amplitude_deg, lambda_deg, *,
                     allow_out_of_range: bool = False
                     ) -> dict[str, np.ndarray]:
  """Validates gait parameters and returns them as float arrays.

  Scalars and arrays mix freely; every non-scalar parameter must have the
  same shape (the batch of parameter sets), scalars are broadcast to it.

  Args:
    omega: Temporal frequency, rad/s.
    y: Linear reduction y (x = 1 - y).
    amplitude_deg: Amplitude A, degrees.
    lambda_deg: Spatial frequency (phase lag per joint), degrees.
    allow_out_of_range: Accept finite values outside Table 1's ranges.

  Returns:
    A dict from parameter name to a float64 array of the common shape.

  Raises:
    ValueError: Naming the parameter that is not numeric, not finite, of a
      mismatched shape, or (unless allowed) outside its Table 1 range.
  """
  values = {}
  for name, value in zip(PARAMETERS, (omega, y, amplitude_deg, lambda_deg)):
    try:
      values[name] = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as e:
      raise ValueError(f'{name} must be numeric, got {value!r}.') from e
  shape = _common_shape(values)
  for name, array in values.items():
    bad = ~np.isfinite(array)
    if bad.any():
      raise ValueError(f'{name} must be finite, got {array[bad].ravel()[:3]}.')
    if not allow_out_of_range:
      lo, hi = TABLE1_RANGES[name]
      slack = _RANGE_TOLERANCE * max(abs(lo), abs(hi))
      outside = (array < lo - slack) | (array > hi + slack)
      if outside.any():
        raise ValueError(
            f'{name} = {array[outside].ravel()[:3]} lies outside the Table 1 '
            f'range [{lo}, {hi}]; pass allow_out_of_range=True to use it.')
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


def joint_numbers(n_joints: int = N_JOINTS) -> np.ndarray:
  """The equation's n for environment joints j = 1..N (head first)."""
  return n_joints + 1 - np.arange(1, n_joints + 1)


def joint_angles(omega, y, amplitude_deg, lambda_deg, times,
                 n_joints: int = N_JOINTS) -> np.ndarray:
  """phi of every joint at every time, clipped to the joint range.

  Pure and vectorised; expects parameters already validated (see
  `check_parameters`), of one common shape S.

  Args:
    omega: rad/s, shape S.
    y: shape S.
    amplitude_deg: degrees, shape S.
    lambda_deg: degrees, shape S.
    times: Times in s, shape (T,).
    n_joints: N.

  Returns:
    Joint angles in rad, shape S + (T, n_joints), head joint first.
  """
  omega, y, amplitude, lam = (
      np.asarray(v, dtype=np.float64)[..., None, None]
      for v in (omega, y, np.deg2rad(amplitude_deg), np.deg2rad(lambda_deg)))
  n = joint_numbers(n_joints).astype(np.float64)
  t = np.asarray(times, dtype=np.float64)[:, None]
  envelope = (n / n_joints) * (1.0 - y) + y
  phi = envelope * amplitude * np.sin(omega * t + lam * n)
  return np.clip(phi, -JOINT_LIMIT, JOINT_LIMIT)


def control_sequence(omega, y, amplitude_deg, lambda_deg, steps: int, *,
                     allow_out_of_range: bool = False,
                     control_timestep: float = CONTROL_TIMESTEP
                     ) -> np.ndarray:
  """A whole episode of actions for one or many parameter sets.

  Step k acts at t = k * control_timestep, as `GaitEquation` does.

  Args:
    omega, y, amplitude_deg, lambda_deg: See `check_parameters`.
    steps: Number of control steps.
    allow_out_of_range: Accept values outside Table 1.
    control_timestep: Seconds per step.

  Returns:
    Actions in the task's units (angle / ACTION_TO_ANGLE, within
    [-1.5, 1.5]), shape S + (steps, N) for parameters of shape S.

  Raises:
    ValueError: Invalid parameters (see `check_parameters`) or steps < 0.
  """
  if not isinstance(steps, (int, np.integer)) or steps < 0:
    raise ValueError(f'steps must be an integer >= 0, got {steps!r}.')
  p = check_parameters(omega, y, amplitude_deg, lambda_deg,
                       allow_out_of_range=allow_out_of_range)
  times = np.arange(steps) * control_timestep
  angles = joint_angles(p['omega'], p['y'], p['amplitude_deg'],
                        p['lambda_deg'], times)
  return angles / ACTION_TO_ANGLE


class GaitEquation:
  """Open-loop gait-equation policy: `policy(timestep) -> action`.

  Keeps its own step counter, reset by a FIRST timestep, so it needs
  nothing from the observation and serves any target velocity.
  """

  def __init__(self, omega: float, y: float, amplitude_deg: float,
               lambda_deg: float, *, allow_out_of_range: bool = False):
    """Builds the policy.

    Args:
      omega: Temporal frequency, rad/s (Table 1: 0.25-3).
      y: Linear reduction, x = 1 - y (Table 1: 0.1-0.4).
      amplitude_deg: Amplitude A, degrees (Table 1: 40-180).
      lambda_deg: Spatial frequency lambda, degrees (Table 1: 40-120).
      allow_out_of_range: Accept finite values outside Table 1.

    Raises:
      ValueError: A parameter is not a finite scalar, or is outside Table 1
        without `allow_out_of_range`; the message names it.
    """
    for name, value in zip(PARAMETERS, (omega, y, amplitude_deg, lambda_deg)):
      if np.ndim(value) != 0:
        raise ValueError(f'{name} must be a scalar, got shape '
                         f'{np.shape(value)}.')
    p = check_parameters(omega, y, amplitude_deg, lambda_deg,
                         allow_out_of_range=allow_out_of_range)
    self._params = {name: float(value) for name, value in p.items()}
    self._allow_out_of_range = allow_out_of_range
    self._actions = np.zeros((0, N_JOINTS))
    self._step = 0

  @property
  def params(self) -> dict[str, float]:
    """The four parameters by name, as `GaitEquation(**params)` takes them."""
    return dict(self._params)

  def columns(self) -> dict[str, float]:
    """The parameters under their result-table column names."""
    return {PARAMETER_COLUMNS[k]: v for k, v in self._params.items()}

  def reset(self) -> None:
    """Restarts the gait at t = 0."""
    self._step = 0

  def __call__(self, timestep: dm_env.TimeStep) -> np.ndarray:
    if timestep.first():
      self._step = 0
    if self._step >= len(self._actions):
      # Same function, same times as the batched engine: identical floats.
      steps = _BLOCK_STEPS * math.ceil((self._step + 1) / _BLOCK_STEPS)
      self._actions = control_sequence(
          **self._params, steps=steps,
          allow_out_of_range=self._allow_out_of_range)
    action = self._actions[self._step].copy()
    self._step += 1
    return action

  def __repr__(self) -> str:
    args = ', '.join(f'{k}={v:g}' for k, v in self._params.items())
    return f'GaitEquation({args})'
