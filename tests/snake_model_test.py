"""The procedural snake: the authors' constants, presets, and its wheels."""

import dataclasses
import math

import numpy as np
import pytest
from dm_control import mjcf

from snake_suite import suite
from snake_suite.models import presets, robot
from snake_suite.models.arena import Floor


def _physics(**overrides):
  arena = Floor()
  snake = robot.Snake(**overrides)
  arena.add_free_entity(snake)
  return mjcf.Physics.from_mjcf_model(arena.mjcf_model), snake


@pytest.mark.parametrize('n_modules', [2, 5, 9, 12])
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


def test_the_authors_robot_is_the_default():
  """The facts of the authors' model e413ec3, checked on the compiled model."""
  env = suite.load('snake', 'track_velocity')
  physics, snake = env.physics, env.task.snake
  model = physics.model
  modules = physics.bind(snake.modules)
  np.testing.assert_allclose(
      np.linalg.norm(np.diff(modules.xpos, axis=0), axis=1), 0.35)
  # Box 0.25 x 0.1 x 0.1 plus a capsule r 0.05 over 0.25 m, 600 kg/m^3.
  box = 0.25 * 0.1 * 0.1
  capsule = math.pi * 0.05**2 * 0.25 + 4 / 3 * math.pi * 0.05**3
  assert physics.bind(snake.modules[1]).mass == pytest.approx(
      600 * (box + capsule))
  wheel = physics.bind(snake.wheels[0])
  assert wheel.mass == pytest.approx(600 * math.pi * 0.05**2 * 0.025)
  assert float(physics.bind(snake.root_body).subtreemass) == pytest.approx(
      29.05, abs=0.01)
  # Wheels: centres 0.175 m behind the joint, 0.05 m below the axis,
  # 0.0625 m either side.
  np.testing.assert_allclose(wheel.pos, [-0.175, 0.0625, -0.05])
  geoms = physics.bind(snake.wheel_geoms)
  assert (geoms.type == 5).all()  # mjGEOM_CYLINDER
  np.testing.assert_allclose(geoms.size[:, :2], [[0.05, 0.0125]] * 18)
  np.testing.assert_allclose(geoms.friction, [[1.25, 1.0, 0.0001]] * 18)
  np.testing.assert_allclose(geoms.margin, 0.01)
  np.testing.assert_allclose(physics.bind(snake.wheel_joints).damping, 0.2)
  np.testing.assert_allclose(model.dof_armature, 0.001)
  np.testing.assert_allclose(model.dof_frictionloss, 0.001)
  # MuJoCo position servos: kp 20 on gear * q, gear 0.175, +-20 N, ctrl 1.5.
  act = physics.bind(snake.actuators)
  np.testing.assert_allclose(act.gear[:, 0], 0.175)
  np.testing.assert_allclose(act.gainprm[:, 0], 20.0)
  np.testing.assert_allclose(act.biasprm[:, :3], [[0, -20.0, 0]] * 8)
  np.testing.assert_allclose(act.forcerange, [[-20, 20]] * 8)
  np.testing.assert_allclose(act.ctrlrange, [[-1.5, 1.5]] * 8)
  # Euler at 12.5 ms, 4 substeps per 50 ms step.
  assert model.opt.integrator == 0 and model.opt.timestep == 0.0125
  assert env.task.physics_steps_per_control_step == 4
  assert env.task.phi_dot_max == 25.0


def test_position_servo_follows_mujoco_gear_semantics():
  physics, snake = _physics()
  physics.bind(snake.actuators).ctrl = 0.1
  physics.bind(snake.joints).qpos = 0.2
  physics.forward()
  # force = kp (ctrl - gear q) = 20 (0.1 - 0.035); torque = gear * force.
  np.testing.assert_allclose(physics.bind(snake.joints).qfrc_actuator,
                             0.175 * 20 * (0.1 - 0.175 * 0.2))
  physics.bind(snake.actuators).ctrl = 1.5
  physics.bind(snake.joints).qpos = 0.0
  physics.forward()
  np.testing.assert_allclose(physics.bind(snake.joints).qfrc_actuator, 3.5)


def test_torque_motor_variant():
  physics, snake = _physics(actuator='torque')
  physics.bind(snake.actuators).ctrl = 10.0  # N of actuator force.
  physics.forward()
  np.testing.assert_allclose(physics.bind(snake.joints).qfrc_actuator,
                             10.0 * 0.175)


def test_presets_are_tables_and_overrides_go_on_top():
  light = robot.SnakeConfig.from_preset('light')
  assert light.wheel_shape == 'sphere' and light.servo_target == 'angle'
  assert dataclasses.asdict(light) == {
      **dataclasses.asdict(robot.SnakeConfig()), **presets.values('light')}
  tuned = robot.SnakeConfig.from_preset('light', wheel_damping=0.002)
  assert tuned.wheel_damping == 0.002 and tuned.servo_kp == light.servo_kp
  assert set(presets.sources('bing2019')) == set(
      robot.SnakeConfig.field_names())
  env = suite.load('snake', 'track_velocity', task_kwargs={
      'preset': 'light', 'wheel_damping': 0.002})
  assert env.task.snake.config == tuned
  assert env.physics.model.opt.timestep == 0.01


def test_light_servo_targets_joint_angles():
  physics, snake = _physics(preset='light')
  physics.bind(snake.actuators).ctrl = np.pi / 2
  physics.forward()
  np.testing.assert_allclose(physics.bind(snake.joints).qfrc_actuator, 3.5)


@pytest.mark.parametrize('kwargs, match', [
    (dict(n_modules=1), 'n_modules'), (dict(actuator='hydraulic'), 'actuator'),
    (dict(wheel_size=1.0), 'Unknown snake parameters'),
    (dict(preset='heavy'), "Unknown snake preset 'heavy'.*bing2019"),
    (dict(wheel_damping=-0.1), 'wheel_damping'),
    (dict(density=float('nan')), 'density'),
    (dict(wheel_shape='cube'), 'wheel_shape'),
    (dict(wheel_friction=(1.0, -1.0, 0.0)), 'wheel_friction'),
    (dict(servo_target='speed'), 'servo_target'),
    (dict(wheel_solimp=(0.9, 1.5, 0.001)), 'wheel_solimp')])
def test_bad_constants_are_refused(kwargs, match):
  with pytest.raises(ValueError, match=match):
    robot.Snake(**kwargs)


def test_bad_preset_through_the_suite_is_named():
  with pytest.raises(ValueError, match="Unknown snake preset 'fast'"):
    suite.load('snake', 'track_velocity', task_kwargs={'preset': 'fast'})
  with pytest.raises(ValueError, match='timestep'):
    Floor(timestep=0.0)


def test_arena_sets_the_authors_solver_options():
  physics, _ = _physics()
  assert physics.model.opt.cone == 0  # mjCONE_PYRAMIDAL
  assert physics.model.opt.noslip_iterations == 0
  assert physics.model.opt.solver == 2  # mjSOL_NEWTON


@pytest.mark.parametrize('preset', sorted(presets.PRESETS))
def test_rests_on_all_wheels(preset):
  env = suite.load('snake', 'track_velocity', task_kwargs={'preset': preset})
  env.reset()
  for _ in range(20):
    env.step(np.zeros(8))
  physics, snake = env.physics, env.task.snake
  c = snake.config
  heights = physics.bind(snake.wheels).xpos[:, 2] - c.wheel_radius
  # MuJoCo holds a contact at its margin.
  assert np.all(np.abs(heights - c.margin) < 2e-3)
  np.testing.assert_allclose(physics.bind(snake.modules).xpos[:, 2],
                             c.axle_height + c.margin, atol=2e-3)
