"""The wheel-less snake: its model, its anisotropic floor and its validation."""

import dataclasses

import mujoco
import numpy as np
import pytest
from dm_control import mjcf

from snake_suite import suite
from snake_suite.agents import gait
from snake_suite.agents.ppo import train
from snake_suite.agents.ppo.config import PPOConfig
from snake_suite.experiments import slithering
from snake_suite.models import robot
from snake_suite.models.arena import Floor
from snake_suite.tasks import wheelless

TASK = 'track_velocity_wheelless'


def _env(**task_kwargs):
  return suite.load('snake', TASK, {'random': 0, **task_kwargs})


def _slide(env, direction, force, steps=80) -> float:
  """Pushes the straight, resting snake with `force` N per module along
  `direction` (in the snake's frame, x = its axis); the distance its
  centre of mass slides, m."""
  physics, snake = env.physics, env.task.snake
  ids = physics.bind(snake.modules).element_id
  com = physics.bind(snake.mjcf_model.sensor.subtreecom[0])
  adr = int(com.adr)
  start = physics.data.sensordata[adr:adr + 2].copy()
  push = np.zeros((len(ids), 6))
  push[:, :2] = force * np.asarray(direction, float)
  for _ in range(steps):
    physics.data.xfrc_applied[ids] = push
    mujoco.mj_step(physics.model.ptr, physics.data.ptr)
  return float(np.linalg.norm(physics.data.sensordata[adr:adr + 2] - start))


def test_wheelless_model_has_no_wheels():
  snake = robot.Snake(wheels=False)
  model = snake.mjcf_model
  assert not snake.wheels and not snake.wheel_joints and not snake.wheel_geoms
  assert snake.config.n_wheels == 0
  names = [e.name for kind in ('body', 'joint', 'geom')
           for e in model.find_all(kind)]
  assert not [n for n in names if 'wheel' in n]
  assert len(snake.belly_geoms) == 18  # two runners per module.
  assert all(g.type == 'capsule' for g in snake.belly_geoms)
  # The only joints are the eight yaw hinges.
  assert len(model.find_all('joint')) == 8
  # It rests on its capsules: the module axis at the capsule radius.
  assert snake.config.axle_height == snake.config.capsule_radius


def test_the_wheeled_robot_is_unchanged():
  wheeled = robot.Snake()
  assert wheeled.config.wheels is True
  assert len(wheeled.wheel_joints) == 18 and not wheeled.belly_geoms
  assert dataclasses.asdict(robot.SnakeConfig())['wheels'] is True
  env = suite.load('snake', 'track_velocity', {'random': 0})
  assert env.physics.model.npair == 0
  assert env.physics.model.opt.cone == mujoco.mjtCone.mjCONE_PYRAMIDAL


def test_capsule_contact_frame_follows_the_module():
  """The premise of the model: the first tangent lies along each module."""
  env = _env()
  env.reset()
  physics = env.physics
  actions = np.zeros(8)
  actions[::2] = 1.5  # bend the snake so that modules point every way.
  for _ in range(40):
    env.step(actions)
  data, model = physics.data, physics.model
  belly = set(physics.bind(env.task.snake.belly_geoms).element_id)
  checked = 0
  for i in range(data.ncon):
    contact = data.contact[i]
    geom = contact.geom2 if contact.geom2 in belly else contact.geom1
    assert geom in belly  # only the capsules touch the floor.
    axis = data.geom_xmat[geom].reshape(3, 3)[:, 2]  # a capsule's axis.
    axis = axis[:2] / np.linalg.norm(axis[:2])
    tangent = contact.frame[3:5] / np.linalg.norm(contact.frame[3:5])
    assert abs(abs(tangent @ axis) - 1) < 1e-3
    checked += 1
  assert checked >= 9
  assert model.npair == 18
  assert model.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC


def test_friction_is_lower_along_the_axis_than_across_it():
  """A straight snake pushed with the same force slides along its axis and
  stays put sideways (mu_f m g < push < mu_t m g per module)."""
  kwargs = dict(axial_friction=0.1, lateral_friction=0.5)
  module_weight = None
  env = _env(**kwargs)
  env.reset()
  masses = env.physics.bind(env.task.snake.modules).mass
  module_weight = float(np.mean(masses)) * 9.81
  push = 0.3 * module_weight  # between 0.1 and 0.5 of the weight.
  along = _slide(env, (1.0, 0.0), push)
  env = _env(**kwargs)
  env.reset()
  across = _slide(env, (0.0, 1.0), push)
  assert along > 0.05
  assert across < 0.1 * along
  # Isotropic friction resists both alike.
  iso = dict(axial_friction=0.3, lateral_friction=0.3)
  env = _env(**iso)
  env.reset()
  a = _slide(env, (1.0, 0.0), 0.5 * module_weight)
  env = _env(**iso)
  env.reset()
  b = _slide(env, (0.0, 1.0), 0.5 * module_weight)
  assert a == pytest.approx(b, rel=0.05)


@pytest.mark.parametrize('kwargs, name', [
    ({'axial_friction': -0.1}, 'axial_friction'),
    ({'axial_friction': 0.0}, 'axial_friction'),
    ({'lateral_friction': float('nan')}, 'lateral_friction'),
    ({'lateral_friction': 'high'}, 'lateral_friction'),
    ({'axial_friction': 0.3, 'lateral_friction': 0.2}, 'lateral_friction'),
    ({'wheels': True}, 'wheels'),
])
def test_bad_input_is_named(kwargs, name):
  with pytest.raises(ValueError, match=name):
    _env(**kwargs)


def test_bad_model_input_is_named():
  with pytest.raises(ValueError, match='capsule_radius'):
    robot.Snake(wheels=False, capsule_radius=0.0)
  with pytest.raises(ValueError, match='wheels'):
    robot.Snake(wheels='no')
  with pytest.raises(ValueError, match='body_half_size'):
    robot.Snake(wheels=False, body_half_size=(0.125, 0.05, 0.08))
  floor = Floor()
  with pytest.raises(ValueError, match='elliptic'):
    floor.add_sliding_pairs([], (0.1, 0.2, 0, 0, 0))
  with pytest.raises(ValueError, match='cone'):
    Floor(cone='round')
  with pytest.raises(ValueError, match='wheels=False'):
    wheelless.TrackVelocityWheelless(snake=robot.Snake())


def test_a_gait_moves_it_forward_on_the_core():
  env = _env(episode_steps=200)
  policy = gait.GaitEquation.for_env(env, *slithering.VALIDATION_GAIT)
  timestep = env.reset()
  assert env.steps_on_core, env.core_unsupported
  velocity = []
  while not timestep.last():
    timestep = env.step(policy(timestep))
    velocity.append(env.task.last_velocity)
  assert np.mean(velocity[100:]) > 0.05  # m/s; ~0.11 measured.
  assert env.task.friction_ratio == pytest.approx(0.20 / 0.11)


def test_isotropic_friction_barely_propels():
  """Hu et al.: the anisotropy is what propels. Same gait, ratio 1."""
  anisotropic = slithering.run_episode(5.0, 160, 60)
  isotropic = slithering.run_episode(1.0, 160, 60)
  assert isotropic['speed_mps'] < 0.3 * anisotropic['speed_mps']


def test_hu_model_kinematics_and_balance():
  """Straight snake dragged forward by no shape change stays at rest; a
  travelling wave under isotropic friction does not progress much."""
  q = np.zeros(8)
  positions, tangents, shape = slithering.body_kinematics(q, q, 0.35, 2)
  np.testing.assert_allclose(positions[:, 1], 0)
  np.testing.assert_allclose(tangents, [[1, 0]] * 18)
  motion = slithering.quasi_static_motion(positions, tangents, shape, 0.1,
                                          0.2)
  np.testing.assert_allclose(motion, 0, atol=1e-9)
  # Bending one joint: the model's balance holds (force and torque 0).
  q[3], qdot = 0.5, np.full(8, 0.3)
  positions, tangents, shape = slithering.body_kinematics(q, qdot, 0.35, 3)
  motion = slithering.quasi_static_motion(positions, tangents, shape, 0.05,
                                          0.2)
  residual = slithering._residual(motion, positions, tangents, shape, 0.05,
                                  0.2, None)
  assert np.abs(residual).max() < 1e-8


def test_validation_runs_at_a_tiny_budget(tmp_path):
  out = tmp_path / 'slithering.png'
  table = slithering.validate(out, budget='tiny')
  assert out.stat().st_size > 0 and out.with_suffix('.csv').exists()
  assert list(table['friction_ratio']) == [1.0, 5.0]
  assert np.isfinite(table.drop(columns='friction_ratio').to_numpy()).all()
  with pytest.raises(ValueError, match='budget'):
    slithering.validate(out, budget='huge')


def test_gait_grid_and_table():
  results = slithering.gait_grid('tiny')
  assert len(results) == 2 and not results['diverged'].any()
  floor = wheelless.sliding_power_floor(results['velocity_mps'], 27.0, 0.11)
  assert (np.asarray(floor) >= 0).all()
  table = slithering.grid_table(results, bins=2)
  assert {'wheelless_power_w', 'wheeled_power_w'} <= set(table.columns)
  assert '| v (m/s) |' in slithering.format_grid_table(table)


def test_ppo_trains_on_the_wheelless_task(tmp_path):
  config = PPOConfig(seed=3, task=TASK, num_workers=0, envs_per_worker=2,
                     num_steps=16, total_timesteps=32, update_epochs=1,
                     num_minibatches=2, episode_steps=20,
                     checkpoint_every=1)
  trainer = train.run(config, tmp_path, progress=False)
  assert trainer.update == 1


def test_contact_pairs_replace_the_dynamic_contacts():
  arena = Floor(cone='elliptic')
  snake = robot.Snake(wheels=False, n_modules=2)
  arena.add_free_entity(snake)
  arena.add_sliding_pairs(snake.belly_geoms, (0.1, 0.2, 0.005, 1e-4, 1e-4))
  physics = mjcf.Physics.from_mjcf_model(arena.mjcf_model)
  for _ in range(50):
    physics.step()
  assert physics.data.ncon == 8  # two end spheres per runner, once each.
  np.testing.assert_allclose(physics.data.contact.friction[:, :2],
                             [[0.1, 0.2]] * 8)
