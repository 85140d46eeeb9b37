"""A flat floor with the physics options of the authors' model.

The authors' model (MuJoCo 1.50) uses the Euler integrator, the pyramidal
friction cone, the Newton solver and no noslip iterations; dm_control's base
arena asks for the elliptic cone and five noslip iterations instead, so this
arena sets all four explicitly. The timestep comes from the snake's config
(12.5 ms for the authors' robot).
"""

from __future__ import annotations

from dm_control import composer

__all__ = ['PHYSICS_TIMESTEP', 'FLOOR_SIZE', 'FLOOR_FRICTION', 'FLOOR_MARGIN',
    'Floor']

PHYSICS_TIMESTEP = 0.0125  # s: the authors' 4 substeps per 50 ms step.
FLOOR_SIZE = 50.0  # m, half-extent: a 1000-step episode covers < 10 m.
# The authors' floor takes their default geom friction.
FLOOR_FRICTION = (1.0, 0.05, 0.00001)
# Contact margin of the floor. In the authors' model every geom, the floor
# included, has margin 0.01 m, and MuJoCo 1.50 took the larger margin of a
# geom pair: their wheels touched down at 0.01 m. MuJoCo 3.x/4.x adds the two
# margins (tested: a 0.01 + 0.01 pair rests at 0.02 m), so the floor gets
# none here and each pair keeps the authors' effective 0.01 m from the
# snake's geoms (README, "Paper against code" and "Validation").
FLOOR_MARGIN = 0.0


class Floor(composer.Arena):
  """An infinite-looking checkered plane, lit for the tracking camera."""

  def _build(self, name: str = 'floor', timestep: float = PHYSICS_TIMESTEP,
             size: float = FLOOR_SIZE, margin: float = FLOOR_MARGIN):
    """Builds the arena.

    Args:
      name: Model name.
      timestep: Physics timestep in seconds.
      size: Half-extent of the floor plane in metres.
      margin: Contact margin of the floor in metres, added to every
        snake geom's margin by MuJoCo.

    Raises:
      ValueError: A non-positive timestep or size.
    """
    if not timestep > 0:
      raise ValueError(f'timestep must be > 0 s, got {timestep!r}.')
    if not size > 0:
      raise ValueError(f'size must be > 0 m, got {size!r}.')
    super()._build(name=name)
    option = self._mjcf_root.option
    option.timestep = timestep
    option.cone = 'pyramidal'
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
