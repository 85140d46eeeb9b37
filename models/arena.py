"""A flat floor with the physics options of the authors' model.

The authors' model (MuJoCo 1.50) uses the Euler integrator, the pyramidal
friction cone, the Newton solver and no noslip iterations; dm_control's base
arena asks for the elliptic cone and five noslip iterations instead, so this
arena sets all four explicitly. The timestep comes from the snake's config
(12.5 ms for the authors' robot).

`Floor.add_sliding_pairs` gives chosen geoms anisotropic friction against the
ground (the wheel-less snake, `snake_suite.tasks.wheelless`): MuJoCo contact
pairs with one friction coefficient per tangent direction of the contact
frame. That needs the elliptic cone: measured here (MuJoCo 4.0.1), a
capsule sliding at an angle to its axis gets a force on the ellipse of
semi-axes mu1 N, mu2 N under the elliptic cone, but under the pyramidal one
the force jumps between the two axes (its limit set is a rhombus).
"""

from __future__ import annotations

import math

from dm_control import composer

__all__ = ['PHYSICS_TIMESTEP', 'FLOOR_SIZE', 'FLOOR_FRICTION', 'FLOOR_MARGIN',
    'CONES', 'Floor']

PHYSICS_TIMESTEP = 0.0125  # s: the authors' 4 substeps per 50 ms step.
FLOOR_SIZE = 50.0  # m, half-extent: a 1000-step episode covers < 10 m.
# The authors' floor takes their default geom friction.
FLOOR_FRICTION = (1.0, 0.05, 0.00001)
# Contact margin of the floor. In the authors' model every geom, the floor
# included, has margin 0.01 m, and MuJoCo 1.50 took the larger margin of a
# geom pair: their wheels touched down at 0.01 m. MuJoCo 3.x/4.x adds the two
# margins (tested: a 0.01 + 0.01 pair rests at 0.02 m), so the floor gets
# none here and each pair keeps the authors' effective 0.01 m from the
# snake's geoms (docs/robot.md, "Paper against code"; docs/validation.md, "Validation against the authors' logs").
FLOOR_MARGIN = 0.0
# MuJoCo's friction cones: the authors' pyramidal one is the default.
CONES = ('pyramidal', 'elliptic')


class Floor(composer.Arena):
  """An infinite-looking checkered plane, lit for the tracking camera."""

  def _build(self, name: str = 'floor', timestep: float = PHYSICS_TIMESTEP,
             size: float = FLOOR_SIZE, margin: float = FLOOR_MARGIN,
             cone: str = 'pyramidal'):
    """Builds the arena.

    Args:
      name: Model name.
      timestep: Physics timestep in seconds.
      size: Half-extent of the floor plane in metres.
      margin: Contact margin of the floor in metres, added to every
        snake geom's margin by MuJoCo.
      cone: MuJoCo's friction cone, 'pyramidal' (the authors') or
        'elliptic' (needed by `add_sliding_pairs`).

    Raises:
      ValueError: A non-positive timestep or size, or an unknown cone.
    """
    if not timestep > 0:
      raise ValueError(f'timestep must be > 0 s, got {timestep!r}.')
    if not size > 0:
      raise ValueError(f'size must be > 0 m, got {size!r}.')
    if cone not in CONES:
      raise ValueError(f'cone must be one of {list(CONES)}, got {cone!r}.')
    super()._build(name=name)
    option = self._mjcf_root.option
    option.timestep = timestep
    option.cone = cone
    option.noslip_iterations = 0
    option.solver = 'Newton'
    option.integrator = 'Euler'
    self._mjcf_root.visual.headlight.set_attributes(
        ambient=(0.4, 0.4, 0.4), diffuse=(0.8, 0.8, 0.8))
    texture = self._mjcf_root.asset.add(
        'texture', name='grid', type='2d', builtin='checker', width=512,
        height=512, rgb1=(0.2, 0.3, 0.4), rgb2=(0.3, 0.4, 0.5))
    material = self._mjcf_root.asset.add(
        'material', name='grid', texture=texture, texrepeat=(1, 1),
        texuniform=True, reflectance=0.1)
    self._ground = self._mjcf_root.worldbody.add(
        'geom', name='ground', type='plane', size=(size, size, 0.1),
        material=material, contype=1, conaffinity=0,
        friction=FLOOR_FRICTION, margin=margin)
    self._mjcf_root.worldbody.add(
        'light', name='top', pos=(0, 0, 5), dir=(0, 0, -1), directional=True)

  @property
  def ground_geom(self):
    return self._ground

  def add_sliding_pairs(self, geoms, friction, margin: float = 0.0) -> list:
    """Contact pairs of `geoms` with the ground, with per-direction friction.

    A pair replaces the contact MuJoCo would otherwise make between the two
    geoms (checked: one contact set, not two). Its first friction
    coefficient acts along the first tangent of the contact frame, which
    MuJoCo's plane-capsule collider lays along the capsule's axis
    (projected on the plane); other geom types may orient it otherwise
    (a box's follows the world axes), so pair capsules only.

    Args:
      geoms: MJCF geoms already attached to this arena (capsules).
      friction: Five coefficients: first tangent (along the capsule),
        second tangent (across it), torsional, rolling, rolling.
      margin: The pairs' contact margin, m (a pair does not take its geoms'
        margins).

    Returns:
      The pair elements.

    Raises:
      ValueError: The cone is not elliptic, a geom is not a capsule, or the
        friction is not five finite numbers >= 0 with the first two > 0.
    """
    if self._mjcf_root.option.cone != 'elliptic':
      raise ValueError("add_sliding_pairs needs Floor(cone='elliptic'): "
                       'the pyramidal cone does not keep the friction '
                       'ellipse.')
    friction = tuple(float(f) for f in friction)
    if len(friction) != 5 or not all(math.isfinite(f) and f >= 0
                                     for f in friction) or min(
                                         friction[:2]) <= 0:
      raise ValueError('friction must be 5 finite numbers >= 0, the first '
                       f'two > 0; got {friction!r}.')
    pairs = []
    for geom in geoms:
      if geom.type != 'capsule':
        raise ValueError(f'geom {geom.name!r} is a {geom.type!r}, not a '
                         'capsule: its contact frame need not follow it.')
      pairs.append(self._mjcf_root.contact.add(
          'pair', name=f'sliding_{geom.name}', geom1=self._ground,
          geom2=geom, condim=3, friction=friction, margin=margin))
    return pairs
