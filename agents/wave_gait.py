"""A travelling wave with a learnable shape and a learnable amplitude per joint.

The gait equation (`gait.py`) has four numbers: one frequency, one wave
number, and an amplitude that grows linearly from tail to head. That
family may simply be too small to come near the power floor, which would
make the paper's saving a weak baseline's rather than a strong learner's.
`WaveGait` is the next family up, keeping everything else of the authors'
convention (time base, soft start, steering bias, sign):

    theta_i(t) = omega pi t - lambda i                     (i = 1..N)
    s(theta)   = cos theta + sum_{h=2..H} (c_h cos h theta + d_h sin h theta)
    phi_i(t)   = b + A_i s(theta_i(t))
    ctrl_i     = -phi_i (1 - exp(-0.5 t))

with b the authors' steering bias, -(heading error in degrees) / 100. So
every joint follows the same periodic shape, delayed by lambda per joint
(a travelling wave), scaled by its own amplitude A_i, and the shape is a
Fourier series with H harmonics. H = 1 with A_i = A (i y / N + 1 - y) is
the gait equation exactly (tests/wave_gait_test.py checks it bit for bit).

Parameters, as one flat vector (what CMA-ES searches over):

    [omega (pi rad/s), lambda (deg), A_1 .. A_N (deg),
     c_2, d_2, .., c_H, d_H]

so 2 + N + 2 (H - 1) numbers: 14 for the authors' robot with H = 3.
As a controller spec: `wave:H:v1,v2,...` (`agents.controllers`).
"""

from __future__ import annotations

import math
from typing import Sequence

import dm_env
import numpy as np

from snake_suite.agents import gait

__all__ = ['BOUNDS', 'WaveGait', 'actions', 'check_harmonics',
           'from_gait_equation', 'n_parameters', 'parameter_names',
           'split_parameters']

# Search bounds per parameter kind: omega and lambda span the gait
# equation's grid and BO ranges (`gait.VALID_RANGES`), amplitudes run from
# rest to the BO's largest A, and the harmonic coefficients are kept below
# the fundamental's 1 so that the fundamental stays the wave's period.
BOUNDS = {'omega': (0.0, 3.0), 'lambda_deg': (40.0, 190.0),
          'amplitude_deg': (0.0, 130.0), 'harmonic': (-0.5, 0.5)}


def check_harmonics(harmonics) -> int:
  """H as an int >= 1, else ValueError naming it."""
  if (isinstance(harmonics, (bool, np.bool_))
      or not isinstance(harmonics, (int, np.integer)) or harmonics < 1):
    raise ValueError(f'harmonics must be an integer >= 1, got '
                     f'{harmonics!r}.')
  return int(harmonics)


def n_parameters(harmonics: int, n_joints: int = 8) -> int:
  """Length of the parameter vector."""
  return 2 + int(n_joints) + 2 * (check_harmonics(harmonics) - 1)


def parameter_names(harmonics: int, n_joints: int = 8) -> list[str]:
  """The vector's entries by name, in order (result-table columns)."""
  names = ['omega', 'lambda_deg']
  names += [f'amplitude_{i}_deg' for i in range(1, n_joints + 1)]
  for h in range(2, check_harmonics(harmonics) + 1):
    names += [f'c_{h}', f'd_{h}']
  return names


def bounds(harmonics: int, n_joints: int = 8) -> tuple[np.ndarray, np.ndarray]:
  """(lower, upper) arrays of the search box, per vector entry."""
  kinds = (['omega', 'lambda_deg'] + ['amplitude_deg'] * n_joints
           + ['harmonic'] * (2 * (check_harmonics(harmonics) - 1)))
  return (np.array([BOUNDS[k][0] for k in kinds]),
          np.array([BOUNDS[k][1] for k in kinds]))


def split_parameters(vectors: np.ndarray, harmonics: int, n_joints: int
                     ) -> tuple[np.ndarray, ...]:
  """(omega (S,), lambda rad (S,), A rad (S, N), c (S, H-1), d (S, H-1))
  from vectors of shape (S, P); ValueError on a wrong length or a
  non-finite entry."""
  vectors = np.asarray(vectors, dtype=np.float64)
  if vectors.ndim == 1:
    vectors = vectors[None]
  p = n_parameters(harmonics, n_joints)
  if vectors.ndim != 2 or vectors.shape[1] != p:
    raise ValueError(f'a wave gait with {harmonics} harmonic(s) and '
                     f'{n_joints} joints takes {p} parameters '
                     f'({", ".join(parameter_names(harmonics, n_joints))}), '
                     f'got shape {vectors.shape}.')
  if not np.isfinite(vectors).all():
    raise ValueError('wave gait parameters must be finite.')
  omega, lam = vectors[:, 0], np.deg2rad(vectors[:, 1])
  amplitude = np.deg2rad(vectors[:, 2:2 + n_joints])
  rest = vectors[:, 2 + n_joints:]
  return omega, lam, amplitude, rest[:, 0::2], rest[:, 1::2]


def actions(vectors: np.ndarray, step: int, heading_error, *,
            harmonics: int, n_joints: int = 8,
            ctrl_range: float = gait.DEFAULT_CTRL_RANGE) -> np.ndarray:
  """One control step's actions for S parameter vectors at once.

  Args:
    vectors: (S, P) or (P,) parameter vectors (see the module doc).
    step: The control step, 0-based.
    heading_error: The task's `heading_error` (rad), shape (S,) or scalar.
    harmonics, n_joints, ctrl_range: As `WaveGait`.

  Returns:
    (S, N) actions, head joint first.
  """
  omega, lam, amplitude, c, d = split_parameters(vectors, harmonics,
                                                 n_joints)
  t = gait.step_time(step, 'authors')
  i = np.arange(1, n_joints + 1, dtype=np.float64)
  theta = omega[:, None] * math.pi * t - lam[:, None] * i
  shape = np.cos(theta)
  for h in range(2, harmonics + 1):
    shape = (shape + c[:, h - 2, None] * np.cos(h * theta)
             + d[:, h - 2, None] * np.sin(h * theta))
  bias = -np.degrees(np.asarray(heading_error, dtype=np.float64)
                     ) / gait.STEERING_GAIN_DEG
  bias = np.broadcast_to(bias, omega.shape)[:, None]
  phi = bias + amplitude * shape
  ctrl = -phi * (1.0 - math.exp(-gait.SOFT_START_RATE * t))
  return ctrl * (gait.ACTION_LIMIT / ctrl_range)


def from_gait_equation(omega: float, y: float, amplitude_deg: float,
                       lambda_deg: float, harmonics: int = 1,
                       n_joints: int = 8) -> np.ndarray:
  """The wave vector that reproduces a gait-equation set (authors'
  convention): its linear amplitude ramp as A_i, no higher harmonics. A
  natural start for a search, which then begins at a known gait."""
  i = np.arange(1, n_joints + 1, dtype=np.float64)
  amplitude = np.rad2deg(np.deg2rad(amplitude_deg) *
                         (i * y / n_joints + 1 - y))
  extra = np.zeros(2 * (check_harmonics(harmonics) - 1))
  return np.concatenate([[omega, lambda_deg], amplitude, extra])


class WaveGait:
  """Shaped-wave policy: `policy(timestep) -> action`, steered closed loop
  like the authors' gait equation; its step counter resets at FIRST."""

  def __init__(self, parameters: Sequence[float], harmonics: int, *,
               n_joints: int = 8,
               ctrl_range: float = gait.DEFAULT_CTRL_RANGE):
    """Args:
      parameters: The flat vector (`parameter_names`).
      harmonics: H >= 1.
      n_joints: The snake's joints (N).
      ctrl_range: The servo's ctrl range (as `gait.GaitEquation`).

    Raises:
      ValueError: H < 1, a vector of the wrong length or non-finite, or
        bad n_joints / ctrl_range (each named).
    """
    if not (isinstance(n_joints, (int, np.integer)) and n_joints >= 1):
      raise ValueError(f'n_joints must be an integer >= 1, got {n_joints!r}.')
    if not ctrl_range > 0:
      raise ValueError(f'ctrl_range must be > 0, got {ctrl_range!r}.')
    self._harmonics = check_harmonics(harmonics)
    self._n_joints = int(n_joints)
    vector = np.asarray(parameters, dtype=np.float64)
    split_parameters(vector, self._harmonics, self._n_joints)  # validates
    self._vector = vector.copy()
    self._ctrl_range = float(ctrl_range)
    self._step = 0

  @property
  def parameters(self) -> np.ndarray:
    return self._vector.copy()

  @property
  def harmonics(self) -> int:
    return self._harmonics

  def columns(self) -> dict[str, float]:
    """The parameters under their result-table column names."""
    names = parameter_names(self._harmonics, self._n_joints)
    return {'harmonics': self._harmonics,
            **dict(zip(names, map(float, self._vector)))}

  def reset(self) -> None:
    self._step = 0

  def __call__(self, timestep: dm_env.TimeStep) -> np.ndarray:
    if timestep.first():
      self._step = 0
    try:
      error = float(np.ravel(timestep.observation[gait.HEADING_KEY])[0])
    except (KeyError, TypeError, IndexError) as e:
      raise ValueError(
          f'the wave gait steers with the observation {gait.HEADING_KEY!r}, '
          'which this timestep lacks; use a snake_suite task.') from e
    action = actions(self._vector, self._step, error,
                     harmonics=self._harmonics, n_joints=self._n_joints,
                     ctrl_range=self._ctrl_range)[0]
    self._step += 1
    return action

  def __repr__(self) -> str:
    return (f'WaveGait(harmonics={self._harmonics}, '
            f'parameters={np.array2string(self._vector, precision=4)})')
