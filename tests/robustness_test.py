"""Robustness variants: domain randomisation, damaged joints, initial state.

They are options of `TrackVelocity`, so every task built on it takes them.
These tests pin that each option changes what it says it changes (the
contact friction MuJoCo uses, the masses, the wheel damping, the joint's
range and force), that draws are seeded and never compound, that the
defaults leave every number as it was, and that bad values are named.
"""

import math

import numpy as np
import pandas as pd
import pytest

from snake_suite import cli, suite
from snake_suite.agents import controllers
from snake_suite.agents.gait import REFERENCE_GAIT, GaitEquation
from snake_suite.experiments import robustness
from snake_suite.tasks import snake

STEPS = 20


def _load(seed=0, **task_kwargs):
  return suite.load('snake', 'track_velocity', task_kwargs={
      'random': seed, 'target_velocity': 0.1, 'episode_steps': STEPS,
      **task_kwargs})


def _trajectory(env, episodes=2, policy='random'):
  """Physics states after every step of `episodes` episodes."""
  rng = np.random.default_rng(0)
  states = []
  for _ in range(episodes):
    timestep = env.reset()
    gait = GaitEquation(*REFERENCE_GAIT)
    while not timestep.last():
      action = (rng.uniform(-1.5, 1.5, 8) if policy == 'random'
                else gait(timestep))
      timestep = env.step(action)
      states.append(env.physics.get_state())
  return np.array(states)


def _wheel_contacts(env):
  """(geom1, geom2, friction) of the wheel-floor contacts now."""
  physics = env.physics
  wheels = set(np.asarray(physics.bind(env.task.snake.wheel_geoms).element_id))
  data = physics.data
  return [c for c in data.contact[:data.ncon]
          if c.geom1 in wheels or c.geom2 in wheels]


@pytest.mark.parametrize('option,nominal', [('floor_friction', 1.25),
                                            ('mass_scale', 1.0),
                                            ('wheel_hinge_damping', 0.2)])
def test_an_option_at_its_nominal_value_changes_nothing(option, nominal):
  """The write path itself leaves the numbers bit-identical."""
  np.testing.assert_array_equal(_trajectory(_load(**{option: nominal})),
                                _trajectory(_load()))


def test_without_options_episode_parameters_are_empty():
  env = _load()
  env.reset()
  assert env.task.episode_parameters == {}
  assert env.task.robustness_options == {}
  assert env.task.damaged_joints == ()


@pytest.mark.parametrize('friction', [0.6, 0.9])
def test_floor_friction_is_the_friction_of_the_wheel_contacts(friction):
  env = _load(floor_friction=friction)
  env.reset()
  env.step(np.zeros(8))
  contacts = _wheel_contacts(env)
  assert len(contacts) >= 18  # every wheel touches the floor.
  for contact in contacts:
    # condim 3: both tangential directions take the sliding friction.
    np.testing.assert_array_equal(contact.friction[:2], friction)
  nominal = _load()
  nominal.reset()
  nominal.step(np.zeros(8))
  assert all(c.friction[0] == 1.25 for c in _wheel_contacts(nominal))


def test_floor_friction_changes_the_motion():
  velocity = {}
  for friction in (0.6, 1.25):
    env = _load(floor_friction=friction)
    _trajectory(env, episodes=1, policy='gait')
    velocity[friction] = env.task.last_velocity
  assert velocity[0.6] != velocity[1.25]


def test_mass_scale_builds_the_denser_robot():
  """Masses and inertias times 1.5 are the robot of density 900 kg/m^3,
  derived constants included."""
  scaled, dense = _load(mass_scale=1.5), _load(density=900.0)
  scaled.reset(), dense.reset()
  a, b = scaled.physics.model, dense.physics.model
  for field in ('body_mass', 'body_inertia', 'body_subtreemass',
                'dof_invweight0', 'body_invweight0'):
    np.testing.assert_allclose(getattr(a, field), getattr(b, field),
                               rtol=1e-10, err_msg=field)
  assert a.stat.meaninertia == pytest.approx(b.stat.meaninertia, rel=1e-12)
  np.testing.assert_allclose(_trajectory(scaled, 1), _trajectory(dense, 1),
                             rtol=1e-6, atol=1e-8)


def test_wheel_hinge_damping_sets_every_wheel():
  env = _load(wheel_hinge_damping=0.05)
  env.reset()
  damping = env.physics.bind(env.task.snake.wheel_joints).damping
  np.testing.assert_array_equal(damping, 0.05)
  np.testing.assert_array_equal(
      env.physics.bind(env.task.snake.joints).damping, 0.0)


RANGES = {'floor_friction': (0.6, 1.25), 'mass_scale': (0.5, 1.5),
          'wheel_hinge_damping': (0.1, 0.3)}


def _draws(seed, episodes=3, **options):
  env = _load(seed, **options)
  found = []
  nominal = _load()
  nominal.reset()
  snake_entity = env.task.snake
  for _ in range(episodes):
    env.reset()
    parameters = env.task.episode_parameters
    found.append(parameters)
    # Every episode writes from the nominal model: no compounding.
    model, base = env.physics.model, nominal.physics.model
    bodies = np.asarray(env.physics.bind(
        snake_entity.modules + snake_entity.wheels).element_id)
    np.testing.assert_allclose(
        model.body_mass[bodies],
        base.body_mass[bodies] * parameters['mass_scale'], rtol=1e-15)
    assert env.physics.bind(snake_entity.wheel_geoms).friction[0, 0] == (
        parameters['floor_friction'])
    assert env.physics.bind(snake_entity.wheel_joints).damping[0] == (
        parameters['wheel_hinge_damping'])
  return found


def test_draws_are_seeded_uniform_and_do_not_compound():
  first = _draws(0, **RANGES)
  assert first == _draws(0, **RANGES)
  assert first != _draws(1, **RANGES)
  for parameters in first:
    for name, (low, high) in RANGES.items():
      assert low <= parameters[name] <= high, name
  # Each episode draws anew.
  assert len({p['floor_friction'] for p in first}) == 3


def test_a_fixed_value_holds_in_every_episode():
  found = _draws(0, floor_friction=0.7, mass_scale=1.2,
                 wheel_hinge_damping=0.3)
  assert all(p == {'floor_friction': 0.7, 'mass_scale': 1.2,
                   'wheel_hinge_damping': 0.3} for p in found)


def _first_observation(seed, **options):
  """The first observation (heading error included) and physics state."""
  env = _load(seed, **options)
  observation = env.reset().observation
  return np.concatenate([snake.flatten_observation(observation),
                         observation['heading_error'],
                         env.physics.get_state()]), env


def test_without_perturbation_every_seed_starts_alike():
  a, _ = _first_observation(0)
  b, _ = _first_observation(1)
  np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize('options', [
    {'initial_joint_noise': 0.2}, {'initial_joint_noise': (-0.3, 0.1)},
    {'initial_heading': (-math.pi, math.pi)},
    {'initial_joint_noise': 0.1, 'initial_heading': 0.5}])
def test_initial_perturbation_is_seeded(options):
  a, env = _first_observation(0, **options)
  again, _ = _first_observation(0, **options)
  other, _ = _first_observation(1, **options)
  np.testing.assert_array_equal(a, again)
  assert not np.array_equal(a, other)
  parameters = env.task.episode_parameters
  if 'initial_joint_noise' in options:
    angles = np.array(parameters['initial_joint_angles'])
    np.testing.assert_allclose(
        env.physics.bind(env.task.snake.joints).qpos, angles)
    assert np.all(np.abs(angles) <= env.task.snake.config.joint_range)
    if isinstance(options['initial_joint_noise'], tuple):
      low, high = options['initial_joint_noise']
      assert np.all((angles >= low) & (angles <= high))
  if 'initial_heading' in options:
    yaw = parameters['initial_heading']
    root = env.physics.data.xmat[int(env.physics.bind(
        env.task.snake.root_body).element_id)].reshape(3, 3)
    assert math.atan2(root[1, 0], root[0, 0]) == pytest.approx(yaw, abs=1e-9)


def _gait_episode(env, record_joint=None):
  timestep = env.reset()
  gait = GaitEquation(*REFERENCE_GAIT)
  angles, torques = [], []
  while not timestep.last():
    timestep = env.step(gait(timestep))
    if record_joint is not None:
      angles.append(timestep.observation['snake/joints_pos'][record_joint])
      torques.append(
          timestep.observation['snake/joints_torque'][record_joint])
  return np.array(angles), np.array(torques)


def test_a_locked_joint_holds_its_angle_from_its_step():
  lock_step = 20
  env = _load(damaged_joints=[{'joint': 4, 'mode': 'locked',
                               'from_step': lock_step}], episode_steps=50)
  angles, torques = _gait_episode(env, record_joint=3)
  # The observation after step k - 1 is the angle the lock holds.
  held = angles[lock_step - 1]
  assert np.ptp(angles[:lock_step]) > 0.05  # it moved before,
  healthy, _ = _gait_episode(_load(episode_steps=50), record_joint=3)
  np.testing.assert_array_equal(healthy[:lock_step], angles[:lock_step])
  assert np.ptp(healthy[lock_step:]) > 0.3  # and would have gone on.
  assert np.max(np.abs(angles[lock_step:] - held)) < 0.03
  assert np.all(torques[lock_step:] == 0.0)  # the dead servo does nothing.
  # The next episode starts healthy: range and force limit restored.
  env.reset()
  physics, task = env.physics, env.task
  np.testing.assert_array_equal(physics.bind(task.snake.joints[3]).range,
                                [-math.pi / 2, math.pi / 2])
  np.testing.assert_array_equal(
      physics.bind(task.snake.actuators[3]).forcerange, [-20.0, 20.0])


def test_a_joint_locked_from_the_start_stays_straight():
  env = _load(damaged_joints=[{'joint': 1, 'mode': 'locked'}],
              episode_steps=30)
  angles, _ = _gait_episode(env, record_joint=0)
  assert np.max(np.abs(angles)) < 0.03


@pytest.mark.parametrize('fraction', [0.0, 0.25])
def test_a_weak_joint_keeps_a_fraction_of_its_force(fraction):
  env = _load(damaged_joints=[snake.JointDamage(joint=2, mode='weak',
                                                fraction=fraction)],
              episode_steps=30)
  _, torques = _gait_episode(env, record_joint=1)
  limit = fraction * 20.0 * 0.175  # force limit x gear, N m.
  assert np.max(np.abs(torques)) <= limit + 1e-12
  _, healthy = _gait_episode(_load(episode_steps=30), record_joint=1)
  assert np.max(np.abs(healthy)) > limit + 0.1


def test_later_damage_of_a_joint_replaces_the_earlier():
  env = _load(damaged_joints=[
      {'joint': 3, 'mode': 'locked'},
      {'joint': 3, 'mode': 'weak', 'fraction': 1.0, 'from_step': 10}],
      episode_steps=30)
  angles, _ = _gait_episode(env, record_joint=2)
  assert np.max(np.abs(angles[:10])) < 0.03
  assert np.ptp(angles[10:]) > 0.1  # free again, at full force.


def test_a_subclass_takes_the_options():
  class Slow(snake.TrackVelocity):

    def __init__(self, **kwargs):
      super().__init__(**kwargs)

  assert set(snake.ROBUSTNESS_OPTIONS) <= snake.task_kwargs_of(Slow)
  env = snake.make_environment(Slow, 0, task_kwargs={
      'floor_friction': (0.6, 0.7), 'episode_steps': 3})
  env.reset()
  assert 0.6 <= env.task.episode_parameters['floor_friction'] <= 0.7


@pytest.mark.parametrize('loop', ['fast', 'composer'])
def test_a_diverged_randomised_episode_names_its_draws(loop):
  env = _load(mass_scale=(0.001, 0.002), episode_steps=100)
  if loop == 'composer':
    env.add_extra_hook('after_substep', lambda physics, random_state: None)
  env.reset()
  drawn = env.task.episode_parameters['mass_scale']
  with pytest.raises(snake.SimulationDivergedError) as info:
    for k in range(100):
      env.step(np.full(8, 1.5 if (k // 3) % 2 else -1.5))
  assert f'mass_scale={drawn:.6g}' in str(info.value)


def test_robustness_command_writes_every_row(tmp_path, capsys):
  out = tmp_path / 'robustness'
  argv = ['robustness', '--out', str(out), '--quick', '--steps', '60',
          '--skip', '20', '--workers', '1', '--quiet']
  assert cli.main(argv) == 0
  assert 'robustness.csv' in capsys.readouterr().out
  table = pd.read_csv(out / robustness.RESULTS_CSV)
  assert list(table.columns) == list(robustness.COLUMNS)
  quick = robustness.QUICK
  per_controller = 1 + len(quick.frictions) + len(quick.mass_scales) + len(
      quick.locked_joints)
  k = quick.replicates.k
  assert len(table) == 2 * len(quick.targets) * per_controller * k
  assert sorted(set(table['seed'])) == list(quick.replicates.seeds)
  summary = pd.read_csv(out / robustness.SUMMARY_CSV)
  assert len(summary) == 2 * len(quick.targets) * per_controller
  assert (summary['replicates'] == k).all()
  assert (summary['velocity_mps_ci_low'] <= summary['velocity_mps']).all()
  assert (summary['velocity_mps'] <= summary['velocity_mps_ci_high']).all()
  assert set(table['controller']) == {'ppo', 'gait'}
  assert set(table['variant']) == {'nominal', 'floor_friction', 'mass_scale',
                                   'locked_joint'}
  for column in ('velocity_mps', 'tracking_error_mps', 'power_w'):
    assert np.isfinite(table[column]).all(), column
  assert not table['diverged'].any()
  for controller, rows in table[table['seed'] == 0].groupby('controller'):
    friction = rows[rows['variant'] == 'floor_friction'].set_index('value')
    nominal = rows[rows['variant'] == 'nominal'].iloc[0]
    # Friction changes the result; its nominal value reproduces nominal.
    assert friction.loc[0.6, 'velocity_mps'] != friction.loc[
        1.25, 'velocity_mps'], controller
    assert friction.loc[1.25, 'velocity_mps'] == nominal['velocity_mps']
  for suffix in ('.png', '.svg'):
    assert (out / (robustness.FIGURE_STEM + suffix)).stat().st_size > 0
  assert not list(out.glob('.*.tmp'))  # atomic writes leave nothing behind.


def test_robustness_command_names_a_bad_option(tmp_path, capsys):
  argv = ['robustness', '--out', str(tmp_path / 'r'), '--quick',
          '--locked-joints', '9', '--workers', '1', '--quiet']
  assert cli.main(argv) == 2
  assert 'damaged_joints[0]: joint must be an integer in 1..8' in (
      capsys.readouterr().err)
  assert not (tmp_path / 'r' / robustness.RESULTS_CSV).exists()


BAD = [
    ({'floor_friction': -0.1}, 'floor_friction must be >= 0'),
    ({'floor_friction': (1.0, 0.5)}, 'floor_friction must be .min, max. with'),
    ({'floor_friction': float('nan')}, 'floor_friction must hold finite'),
    ({'floor_friction': (0.5, float('inf'))}, 'floor_friction must hold fin'),
    ({'floor_friction': (0.5, 0.6, 0.7)}, 'floor_friction must be a number'),
    ({'floor_friction': 'high'}, 'floor_friction must hold finite'),
    ({'mass_scale': 0.0}, 'mass_scale must be > 0'),
    ({'mass_scale': (-1.0, 1.0)}, 'mass_scale must be > 0'),
    ({'mass_scale': True}, 'mass_scale must hold finite'),
    ({'wheel_hinge_damping': -1.0}, 'wheel_hinge_damping must be >= 0'),
    ({'wheel_hinge_damping': (0.3, 0.1)}, 'wheel_hinge_damping must be .min'),
    ({'initial_joint_noise': (0.2, -0.2)}, 'initial_joint_noise must be .min'),
    ({'initial_joint_noise': (-2.0, 0.0)}, 'initial_joint_noise must lie'),
    ({'initial_joint_noise': float('nan')}, 'initial_joint_noise must hold'),
    ({'initial_heading': (1.0, 0.0)}, 'initial_heading must be .min, max'),
    ({'damaged_joints': [{'joint': 9, 'mode': 'locked'}]},
     r'damaged_joints\[0\]: joint must be an integer in 1..8'),
    ({'damaged_joints': [{'joint': 0, 'mode': 'locked'}]},
     r'damaged_joints\[0\]: joint must be an integer in 1..8'),
    ({'damaged_joints': [{'joint': 2.0, 'mode': 'locked'}]},
     r'damaged_joints\[0\]: joint must be an integer'),
    ({'damaged_joints': [{'joint': 2, 'mode': 'broken'}]},
     r'damaged_joints\[0\]: mode must be one of'),
    ({'damaged_joints': [{'joint': 2, 'mode': 'weak'}]},
     r'damaged_joints\[0\]: fraction must be a number in \[0, 1\]'),
    ({'damaged_joints': [{'joint': 2, 'mode': 'weak', 'fraction': 1.5}]},
     r'damaged_joints\[0\]: fraction must be a number in \[0, 1\]'),
    ({'damaged_joints': [{'joint': 2, 'mode': 'weak',
                          'fraction': float('nan')}]},
     r'damaged_joints\[0\]: fraction must be a number'),
    ({'damaged_joints': [{'joint': 2, 'mode': 'locked', 'fraction': 0.5}]},
     r"damaged_joints\[0\]: fraction is for mode 'weak'"),
    ({'damaged_joints': [{'joint': 2, 'mode': 'locked', 'from_step': 20}]},
     r'damaged_joints\[0\]: from_step must be an integer in \[0, 20\)'),
    ({'damaged_joints': [{'joint': 2, 'mode': 'locked', 'from_step': -1}]},
     r'damaged_joints\[0\]: from_step'),
    ({'damaged_joints': [{'joint': 2, 'mode': 'locked', 'when': 3}]},
     r"damaged_joints\[0\] has unknown keys \['when'\]"),
    ({'damaged_joints': [{'joint': 2, 'mode': 'locked'},
                         {'joint': 2, 'mode': 'weak', 'fraction': 0.1}]},
     r'damaged_joints\[1\]: joint 2 already has damage from step 0'),
    ({'damaged_joints': {'joint': 2, 'mode': 'locked'}},
     'damaged_joints must be a sequence'),
    ({'damaged_joints': [4]}, r'damaged_joints\[0\] must be a dict'),
]


@pytest.mark.parametrize('options,match', BAD,
                         ids=[str(i) for i in range(len(BAD))])
def test_bad_options_are_named(options, match):
  with pytest.raises(ValueError, match=match):
    _load(**options)


def test_gait_specs_carry_every_digit_of_the_gait_table():
  """A BO set's parameters survive into the spec: six significant digits
  would run a neighbouring gait, not the envelope's."""
  table = pd.DataFrame({
      'omega': [0.11628194865687545, 0.75], 'y': [0.5, 0.1],
      'amplitude_deg': [40.0, 50.0], 'lambda_deg': [127.52623637799296, 120.0],
      'velocity_mps': [0.1, 0.2], 'power_w': [1.0, 2.0],
      'diverged': [0, 0]})
  specs = robustness.best_gait_specs(table, (0.1, 0.2))
  assert specs[0.2] == 'gait:0.75,0.1,50,120'
  assert specs[0.1] == 'gait:0.11628194865687545,0.5,40,127.52623637799296'
  params = controllers.resolve(specs[0.1]).make().params
  assert params['omega'] == 0.11628194865687545
  assert params['lambda_deg'] == 127.52623637799296
