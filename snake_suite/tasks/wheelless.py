"""The wheel-less snake: the same modules sliding on anisotropic friction.

Bing et al. (2019) close with a snake without wheels as future work. This
task takes the authors' modules (`SnakeConfig(wheels=False)`: box plus
capsule, no wheels, each sliding on two massless runners along its lower
edges) and lays them on a floor whose friction is lower along each module's
axis (mu_f, ``axial_friction``) than across it (mu_t, ``lateral_friction``):
what a real snake's belly scales give it (Hu et al., PNAS 2009), and what
the wheels gave the authors' robot.

The physical model, and why this one:

* **MuJoCo contact pairs** between each runner (a capsule along the
  module) and the ground, friction (mu_f, mu_t, ...), under the elliptic
  friction cone. A pair's first coefficient acts along the first tangent of
  the contact frame, and MuJoCo's plane-capsule collider lays that tangent
  along the capsule's axis (projected on the floor), whatever the module's
  heading: checked on MuJoCo 4.0.1 (at yaw 0, 30 and 90 deg, pitched 3 deg;
  `tests/wheelless_test.py` checks it on every contact of a bent snake) and
  stated by its maintainers (google-deepmind/mujoco#67). A box's contact
  frame follows the world axes instead, so no box touches the floor.
* **Two runners, not one capsule**: the snake's joints are yaw hinges, so
  it is one rigid plate in roll, and on a single capsule under its axis it
  rolls sideways like a log instead of sliding (measured: pushed sideways
  with 0.3 of its weight per module against mu_t = 0.5, it moved 0.94 m in
  1 s, as far as along its axis against mu_f = 0.1). On two runners 0.08 m
  apart it has to lift one side to roll. They are massless, so the modules
  keep the authors' mass and inertia.
* The contact stays MuJoCo's own: implicit, with the normal force the
  solver finds at each contact, in the same compiled model that
  `snake_suite.core` steps. A Python force applied every substep
  (the other option) would be explicit, so at the authors' 12.5 ms step a
  regularised Coulomb law would need a slip velocity of order mu N dt / m,
  about 0.1 m/s here, as large as the gait's speed; and it would take the
  task off the core.
* The friction law is Coulomb's with an elliptic limit: a module sliding at
  an angle theta to its axis feels a force on the ellipse of semi-axes
  mu_f N and mu_t N (measured: on the ellipse within 1 %). Hu et al.'s law
  puts it at (mu_f cos theta, mu_t sin theta) N, on the same ellipse; MuJoCo's
  soft-contact solution lies between that point and the maximal-dissipation
  one (e.g. at 45 deg and mu_t / mu_f = 3: 0.061, 0.238 against Hu's 0.071,
  0.212, in units of N).

Limits, each measured or stated, not hidden:

* No forward/backward asymmetry: MuJoCo's friction depends on the
  direction's axis, not its sign, so mu_b = mu_f (the maintainers:
  google-deepmind/mujoco#514). Hu et al. measured mu_b / mu_f of about 1.3.
* Static and kinetic friction are one coefficient, and MuJoCo's soft
  contacts creep slightly below the Coulomb limit.
* Each runner touches the floor at its two end spheres (four contacts per
  module), not along a line; the weight is shared as the solver finds.
* The pyramidal cone (the authors' wheeled robot) would make the friction
  set a rhombus: measured, its force jumps between the two axes, so this
  task needs the elliptic one (`Floor(cone='elliptic')`).

The reward, observation, action and energy metrics are the velocity task's
(`TrackVelocity`). `sliding_power_floor` is the power floor of a snake that
can only slide; the protocol's wheel floor does not apply.
"""

from __future__ import annotations

import numpy as np

from snake_suite.physics import energy
from snake_suite.tasks import snake
from snake_suite.tasks.config import (
  AXIAL_FRICTION,
  LATERAL_FRICTION,
  WheellessConfig,
)

__all__ = ['AXIAL_FRICTION', 'LATERAL_FRICTION', 'TrackVelocityWheelless',
    'sliding_power_floor', 'track_velocity_wheelless', 'SUITE']

SUITE = snake.SUITE  # this task registers into the snake domain.


class TrackVelocityWheelless(snake.TrackVelocity):
  """`TrackVelocity` for the snake without wheels, on anisotropic friction.

  Everything but the robot and the floor is the velocity task's: the same
  observation, action, reward, power integration and its step on the core.
  """

  STEPS_ON_CORE = True  # the velocity task's step (`snake_suite.core`).
  CONFIG = WheellessConfig
  # Without a snake or arena it builds the authors' modules without wheels
  # on an elliptic friction cone.
  _SNAKE_DEFAULTS = {'wheels': False}
  _FLOOR_CONE = 'elliptic'

  def __init__(self, config: WheellessConfig | None = None, **kwargs):
    """Builds the task.

    Args:
      config: The task's parameters (the friction, `WheellessConfig`); None
        takes the defaults.
      **kwargs: Fields of `WheellessConfig` over `config`'s, a `snake`
        built with ``wheels=False`` and an `arena`, a `Floor` with
        ``cone='elliptic'``.

    Raises:
      ValueError: An invalid argument (named), a wheeled snake or a
        pyramidal arena.
    """
    super().__init__(config, **kwargs)
    snake_config = self.snake.config
    if snake_config.wheels:
      raise ValueError('the wheel-less task needs a snake built with '
                       'wheels=False (track_velocity is the wheeled one).')
    arena = self.root_entity
    if arena.mjcf_model.option.cone != 'elliptic':
      raise ValueError("the wheel-less task needs an arena with "
                       "cone='elliptic'.")
    torsional, rolling = snake_config.body_friction[1:]
    # The geoms' own margin (the authors' 0.01 m): a pair does not take it.
    arena.add_sliding_pairs(
        self.snake.belly_geoms, (self.axial_friction, self.lateral_friction,
                                 torsional, rolling, rolling),
        margin=snake_config.margin)

  @property
  def axial_friction(self) -> float:
    """mu_f: friction along the module axis."""
    return self.config.axial_friction

  @property
  def lateral_friction(self) -> float:
    """mu_t: friction across the module axis."""
    return self.config.lateral_friction

  @property
  def friction_ratio(self) -> float:
    """mu_t / mu_f, the anisotropy that propels a slithering snake."""
    return self.lateral_friction / self.axial_friction


def sliding_power_floor(velocity, mass_kg: float, axial_friction: float):
  """Least mean actuator power a sliding snake needs at `velocity`, W.

  In steady state the actuators' mean power is at least the mean friction
  dissipation. The centre of mass moves at the mass-weighted mean of the
  modules' velocities, and a module sliding at speed u under Coulomb
  friction of its weight m_i g dissipates at least mu_f m_i g u (the least
  friction of any direction is the axial one). So progress at v costs at
  least mu_f m g v. Assumptions as the wheeled floor's
  (`energy.power_floor`): no mean change of kinetic energy, each module's
  mean normal force its weight.

  Returns:
    The floor, 0 where velocity <= 0; an array for array input.
  """
  v = np.maximum(np.asarray(velocity, dtype=float), 0.0)
  out = axial_friction * mass_kg * energy.GRAVITY * v
  return out if out.ndim else float(out)


track_velocity_wheelless = snake.add_task(
    SUITE, 'track_velocity_wheelless', TrackVelocityWheelless,
    "The authors' modules without wheels on anisotropic friction.",
    'wheelless')
