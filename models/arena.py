"""A flat floor with the solver settings the snake is fast and accurate with.

dm_control's base arena asks for the elliptic friction cone and five noslip
iterations; for eighteen sphere wheels on a plane that made `env.step` about
3x slower than needed, so this arena replaces both (README, "Speed").
"""

from __future__ import annotations

from dm_control import composer

PHYSICS_TIMESTEP = 0.01  # s: 5 substeps per 50 ms control step (README).
FLOOR_SIZE = 50.0  # m, half-extent: a 1000-step episode covers < 10 m.


class Floor(composer.Arena):
  """An infinite-looking checkered plane, lit for the tracking camera."""

  def _build(self, name: str = 'floor', timestep: float = PHYSICS_TIMESTEP,
             size: float = FLOOR_SIZE):
    """Builds the arena.

    Args:
      name: Model name.
      timestep: Physics timestep in seconds.
      size: Half-extent of the floor plane in metres.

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
        material=material, contype=1, conaffinity=0)
    self._mjcf_root.worldbody.add(
        'light', name='top', pos=(0, 0, 5), dir=(0, 0, -1), directional=True)

  @property
  def ground_geom(self):
    return self._ground
