"""Energy metrics of Bing et al. (2019), section 3.2, as pure functions.

All powers are mechanical actuator powers in watts: |tau_j * dphi_j| summed
over joints, the paper's definition (negative work counts, as it costs a real
servo energy too). The task integrates them over every physics substep and
hands out per-control-step means, so that averages do not alias with the
50 ms control period.
"""

from __future__ import annotations

import numpy as np

__all__ = ['GRAVITY', 'PHI_DOT_MAX', 'joint_power', 'total_power',
    'power_profile', 'normalised_power', 'appv', 'cost_of_transport',
    'rolling_limit_speed', 'power_floor']

GRAVITY = 9.81  # m/s^2
# Maximum joint speed in the normalised power P_hat. The paper leaves it out;
# the authors' code divides by 25 rad/s (the `bing2019` preset's
# `phi_dot_max`). The task takes the value from the snake's config.
PHI_DOT_MAX = 25.0  # rad/s


def joint_power(torque: np.ndarray, joint_velocity: np.ndarray) -> np.ndarray:
  """Instantaneous per-joint power |tau_j * dphi_j| in W (broadcasts)."""
  return np.abs(np.asarray(torque) * np.asarray(joint_velocity))


def total_power(torque: np.ndarray, joint_velocity: np.ndarray) -> np.ndarray:
  """P = sum_j |tau_j * dphi_j| over the last axis, in W."""
  return joint_power(torque, joint_velocity).sum(axis=-1)


def power_profile(per_joint_power: np.ndarray) -> np.ndarray:
  """Time average P_bar_j of per-joint power, shape (..., steps, joints)."""
  return np.asarray(per_joint_power).mean(axis=-2)


def normalised_power(power: np.ndarray | float, n_joints: int,
                     torque_limit: float,
                     phi_dot_max: float = PHI_DOT_MAX) -> np.ndarray:
  """P_hat = P / (N * f_max * h * dphi_max): mean of per-joint fractions.

  The paper's formula divides each joint's power by f_max h_j dphi_max and
  averages over the N joints; with identical joints that is the total power
  over N times the largest power one joint can deliver.
  """
  if n_joints <= 0 or torque_limit <= 0 or phi_dot_max <= 0:
    raise ValueError('n_joints, torque_limit and phi_dot_max must be > 0, got '
                     f'{n_joints}, {torque_limit}, {phi_dot_max}.')
  return np.asarray(power) / (n_joints * torque_limit * phi_dot_max)


def _safe_divide(numerator, denominator):
  """x / v that returns inf (not a warning) where v <= 0: no progress made."""
  numerator = np.asarray(numerator, dtype=float)
  denominator = np.asarray(denominator, dtype=float)
  out = np.full(np.broadcast(numerator, denominator).shape, np.inf)
  np.divide(numerator, denominator, out=out, where=denominator > 0)
  return out if out.ndim else float(out)


def appv(power, velocity):
  """Averaged power per velocity P / v in J/m; inf where v <= 0."""
  return _safe_divide(power, velocity)


def cost_of_transport(power, velocity, mass: float, gravity: float = GRAVITY):
  """COT = P / (m g v), dimensionless; inf where v <= 0."""
  return _safe_divide(np.asarray(power) / (mass * gravity), velocity)


def rolling_limit_speed(damping: float, radius: float, normal_force: float,
                        friction: float) -> float:
  """Wheel speed a* above which sliding dissipates less than rolling.

  A wheel carrying normal force N can produce at most mu N of traction, so
  sliding at speed s costs mu N s; rolling at u costs c (u / r)^2. Getting a
  contribution a to forward motion costs at least
  D(a) = min over a = u + s of c (u/r)^2 + mu N s, whose minimiser rolls up
  to a* = mu N r^2 / (2 c) and slides beyond.
  """
  return friction * normal_force * radius**2 / (2.0 * damping)


def power_floor(velocity, n_wheels: int, damping: float, radius: float,
                normal_force: float, friction: float) -> np.ndarray:
  """Least mean actuator power any gait needs to progress at `velocity`.

  Derivation (docs/energy.md, "The power floor"). In steady state the actuators'
  mean net power equals the mean dissipation, and sum |tau dphi| is at least
  the net power. The only dissipative elements besides the actuators are the
  wheel dampers (c omega^2 each) and sliding friction at the wheel contacts.
  The snake's centre of mass moves at the mean of its wheel-centre velocities
  (identical modules, wheels at the module centres), so progress v along the
  heading requires sum_w a_w >= n_wheels * v, where a_w is wheel w's
  rolling-plus-sliding speed. Each wheel dissipates at least the convex D(a_w)
  of `rolling_limit_speed`, and Jensen's inequality gives
  P >= n_wheels * D(v), i.e. n_wheels c (v/r)^2 for v <= a*.

  Assumptions: the mean change of kinetic energy over the window is
  negligible, normal forces are equal on average (`normal_force` is m g /
  n_wheels) and contacts obey Coulomb's law (MuJoCo's soft contacts can creep
  below the friction limit, which the stiff wheel contacts keep small).

  Returns:
    The floor in W, 0 where velocity <= 0 (standing still costs nothing).
  """
  v = np.maximum(np.asarray(velocity, dtype=float), 0.0)
  a_star = rolling_limit_speed(damping, radius, normal_force, friction)
  rolling = damping * (np.minimum(v, a_star) / radius) ** 2
  sliding = friction * normal_force * np.maximum(v - a_star, 0.0)
  out = n_wheels * (rolling + sliding)
  return out if out.ndim else float(out)
