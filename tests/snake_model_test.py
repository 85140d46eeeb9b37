"""The procedural snake: structure, constants, and that it stays on its wheels."""

import numpy as np
import pytest
from dm_control import mjcf

from snake_suite.models import arena as arena_lib
from snake_suite.models import snake as snake_lib


def _physics(**overrides):
  arena = arena_lib.Floor()
  snake = snake_lib.Snake(**overrides)
  arena.add_free_entity(snake)
  return mjcf.Physics.from_mjcf_model(arena.mjcf_model), snake


@pytest.mark.parametrize('n_modules', [2, 5, 9])
def test_structure_scales_with_n_modules(n_modules):
  physics, snake = _physics(n_modules=n_modules)
  assert len(snake.modules) == n_modules
  assert len(snake.joints) == len(snake.actuators) == n_modules - 1
  assert len(snake.wheel_joints) == 2 * n_modules
  np.testing.assert_allclose(physics.bind(snake.joints).range,
                             [[-np.pi / 2, np.pi / 2]] * (n_modules - 1))
  np.testing.assert_allclose(physics.bind(snake.joints).axis,
                             [[0, 0, 1]] * (n_modules - 1))


def test_every_element_is_named():
  _, snake = _physics()
  for kind in ('body', 'joint', 'geom', 'actuator', 'site', 'sensor'):
    for element in snake.mjcf_model.find_all(kind):
      assert element.name, f'unnamed {kind}'


def test_paper_constants():
  physics, snake = _physics()
  bodies = physics.bind(snake.modules)
  spacing = np.linalg.norm(np.diff(bodies.xpos, axis=0), axis=1)
  np.testing.assert_allclose(spacing, 0.35)
  # Uniform density: every geom's mass over its volume is 600 kg/m^3.
  c = snake.config
  chassis_volume = c.module_length * c.module_width * c.module_height
  wheel_volume = 4 / 3 * np.pi * c.wheel_radius**3
  assert physics.bind(snake.modules[1]).mass == pytest.approx(
      600 * chassis_volume)
  assert physics.bind(snake.wheels[0]).mass == pytest.approx(600 * wheel_volume)
  act = physics.bind(snake.actuators)
  np.testing.assert_allclose(act.gear[:, 0], 0.175)
  np.testing.assert_allclose(act.forcerange, [[-20, 20]] * 8)
  assert c.torque_limit == pytest.approx(3.5)
  np.testing.assert_allclose(physics.bind(snake.wheel_joints).damping,
                             snake_lib.WHEEL_DAMPING)


def test_servo_torque_saturates_at_3_5_newton_metres():
  physics, snake = _physics()
  physics.bind(snake.actuators).ctrl = np.pi / 2
  physics.forward()
  torque = physics.bind(snake.joints).qfrc_actuator
  np.testing.assert_allclose(torque, 3.5)


def test_torque_motor_variant():
  physics, snake = _physics(actuator='torque')
  physics.bind(snake.actuators).ctrl = 10.0  # N of actuator force.
  physics.forward()
  np.testing.assert_allclose(physics.bind(snake.joints).qfrc_actuator,
                             10.0 * 0.175)


def test_bad_constants_are_refused():
  with pytest.raises(ValueError, match='n_modules'):
    snake_lib.Snake(n_modules=1)
  with pytest.raises(ValueError, match='actuator'):
    snake_lib.Snake(actuator='hydraulic')
  with pytest.raises(ValueError, match='Unknown snake parameters'):
    snake_lib.Snake(wheel_size=1.0)
  with pytest.raises(ValueError, match='timestep'):
    arena_lib.Floor(timestep=0.0)


def test_arena_overrides_the_slow_composer_defaults():
  physics, _ = _physics()
  assert physics.model.opt.cone == 0  # mjCONE_PYRAMIDAL
  assert physics.model.opt.noslip_iterations == 0


def test_rests_on_all_wheels():
  physics, snake = _physics()
  for _ in range(200):
    physics.step()
  wheels = physics.bind(snake.wheels)
  heights = wheels.xpos[:, 2] - snake.config.wheel_radius
  assert np.all(np.abs(heights) < 1e-3)
  assert np.all(np.abs(physics.bind(snake.modules).xpos[:, 2]
                       - snake.config.wheel_radius) < 1e-3)
