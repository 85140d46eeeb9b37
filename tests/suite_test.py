"""Behaviour of `suite.load` and the track_velocity tasks."""

import dataclasses
import re

import numpy as np
import pytest
from dm_control.utils import containers

from snake_suite import suite
from snake_suite.tasks import config, snake, tracking, wheelless
from tests.conftest import random_policy

SHORT = {'episode_steps': 8}


@pytest.mark.parametrize('domain,task', suite.ALL_TASKS)
def test_short_episode_matches_specs(domain, task):
  env = suite.load(domain, task, task_kwargs={**SHORT, 'random': 1})
  obs_spec = env.observation_spec()
  # Every task observes the paper's 26 values and the steering input;
  # the tracking tasks add the target's bearing and distance.
  assert set(obs_spec) >= set(snake.OBSERVATION_KEYS) | {'heading_error'}
  policy = random_policy(env.action_spec())
  timestep = env.reset()
  steps = 0
  while True:
    for key, spec in obs_spec.items():
      value = timestep.observation[key]
      assert value.shape == spec.shape and value.dtype == spec.dtype, key
      assert np.all(np.isfinite(value)), key
    assert set(timestep.observation) == set(obs_spec)
    if timestep.last():
      break
    timestep = env.step(policy(timestep))
    steps += 1
    assert 0.0 <= timestep.reward <= 1.0
    assert timestep.discount == 1.0
  assert steps == SHORT['episode_steps']
  assert snake.flatten_observation(timestep.observation).shape == (26,)


def test_paper_dimensions(env):
  spec = env.action_spec()
  assert spec.shape == (8,)
  np.testing.assert_array_equal(spec.minimum, -1.5)
  np.testing.assert_array_equal(spec.maximum, 1.5)
  assert env.control_timestep() == pytest.approx(0.05)
  sizes = {k: v.shape for k, v in env.observation_spec().items()}
  assert sizes == {'snake/joints_pos': (8,), 'snake/joints_vel': (8,),
                   'snake/head_velocity': (1,), 'snake/joints_torque': (8,),
                   'target_velocity': (1,), 'heading_error': (1,)}
  # The paper's 26 values are the flattened OBSERVATION_KEYS.
  assert sum(np.prod(sizes[k]) for k in snake.OBSERVATION_KEYS) == 26
  assert suite.BENCHMARKING and set(suite.BENCHMARKING) <= set(suite.ALL_TASKS)


@pytest.mark.parametrize('domain,task', suite.ALL_TASKS)
def test_each_task_checks_its_own_kwargs(domain, task):
  factory = snake.SUITE[task]
  valid = suite.valid_task_kwargs(factory)
  assert {'target_velocity', 'episode_steps', 'preset', 'n_modules',
          'actuator'} <= valid
  assert not valid & {'self', 'random', 'environment_kwargs'}
  with pytest.raises(ValueError, match=(
      f"Unknown task_kwargs \\['speed'\\] of task '{task}'; valid: "
      f"{re.escape(str(sorted(valid)))}")):
    suite.load(domain, task, task_kwargs={'speed': 1, 'episode_steps': 2})
  env = suite.load(domain, task, task_kwargs={'n_modules': 5, 'random': 0})
  assert env.action_spec().shape == (4,)


def test_a_task_with_other_arguments_can_be_loaded(monkeypatch):
  """A new task is checked against its own arguments, not TrackVelocity's."""
  tasks = containers.TaggedTasks()

  @tasks.add()
  def declared(random=None, environment_kwargs=None, **task_kwargs):
    del random, environment_kwargs
    return task_kwargs
  declared.valid_task_kwargs = frozenset({'gain'})

  @tasks.add()
  def named(random=None, environment_kwargs=None, gain=1.0):
    del random, environment_kwargs
    return {'gain': gain}

  # A private copy of the registry: the domain is gone after the test.
  monkeypatch.setattr(suite, '_DOMAINS', dict(suite._DOMAINS))
  suite.register_domain('other', tasks)
  for task in ('declared', 'named'):
    assert suite.load('other', task, task_kwargs={'gain': 2.0}) == {
        'gain': 2.0}
    with pytest.raises(ValueError,
                       match=r"\['target_velocity'\] .*valid: \['gain'\]"):
      suite.load('other', task, task_kwargs={'target_velocity': 0.1})


@dataclasses.dataclass(frozen=True, kw_only=True)
class _GainedConfig(config.VelocityConfig):
  gain: float = 1.0
  """An option TrackVelocity does not have."""


class _Gained(snake.TrackVelocity):
  """A snake task with an argument TrackVelocity does not have: its
  config's subclass adds the field."""

  CONFIG = _GainedConfig

  @property
  def gain(self) -> float:
    return self.config.gain


def test_a_snake_task_factory_checks_its_own_task(monkeypatch):
  tasks = containers.TaggedTasks()

  @tasks.add()
  def gained(random=None, environment_kwargs=None, **task_kwargs):
    return snake.make_environment(_Gained, random, environment_kwargs,
                                  task_kwargs)

  # A private copy of the registry: the domain is gone after the test.
  monkeypatch.setattr(suite, '_DOMAINS', dict(suite._DOMAINS))
  suite.register_domain('other', tasks)
  env = suite.load('other', 'gained', task_kwargs={
      'gain': 3.0, 'n_modules': 4, 'episode_steps': 2, 'random': 0})
  assert env.task.gain == 3.0 and env.action_spec().shape == (3,)
  with pytest.raises(ValueError, match=(
      r"Unknown task_kwargs \['wheel_radiuz'\] of _Gained; valid: .*'gain'")):
    suite.load('other', 'gained', task_kwargs={'wheel_radiuz': 1})
  with pytest.raises(ValueError, match=r"\['gain'\]"):
    suite.load('snake', 'track_velocity', task_kwargs={'gain': 3.0})


def test_unknown_names_list_the_valid_ones():
  with pytest.raises(ValueError, match="valid domains: \\['snake'\\]"):
    suite.load('snak', 'track_velocity')
  with pytest.raises(ValueError, match='track_velocity'):
    suite.load('snake', 'run')
  with pytest.raises(ValueError, match="Unknown task_kwargs \\['speed'\\]"):
    suite.load('snake', 'track_velocity', task_kwargs={'speed': 1})


@pytest.mark.parametrize('kwargs,match', [
    ({'target_velocity': float('nan')}, 'target_velocity'),
    ({'target_velocity': -0.1}, 'target_velocity'),
    ({'episode_steps': 0}, 'episode_steps'),
    ({'schedule': ()}, 'schedule'),
    ({'schedule_mode': 'shuffle'}, 'schedule_mode'),
    ({'physics_timestep': 0.03}, 'divisible|multiple|timestep'),
    ({'n_modules': 1}, 'n_modules'),
    ({'wheel_damping': -1.0}, 'wheel_damping'),
])
def test_invalid_parameters_are_named(kwargs, match):
  with pytest.raises(ValueError, match=match):
    suite.load('snake', 'track_velocity', task_kwargs=kwargs)


def test_same_seed_same_episode():
  def rollout(seed):
    env = suite.load('snake', 'track_velocity',
                     task_kwargs={'random': seed, 'episode_steps': 30,
                                  'schedule_mode': 'random'})
    policy = random_policy(env.action_spec(), seed=seed)
    timestep = env.reset()
    obs, rewards = [snake.flatten_observation(timestep.observation)], []
    while not timestep.last():
      timestep = env.step(policy(timestep))
      obs.append(snake.flatten_observation(timestep.observation))
      rewards.append(timestep.reward)
    return np.array(obs), np.array(rewards)

  obs_a, rew_a = rollout(3)
  obs_b, rew_b = rollout(3)
  np.testing.assert_array_equal(obs_a, obs_b)
  np.testing.assert_array_equal(rew_a, rew_b)
  obs_c, _ = rollout(4)
  assert not np.array_equal(obs_a, obs_c)


def test_schedule_cycles_over_episodes():
  env = suite.load('snake', 'track_velocity',
                   task_kwargs={'episode_steps': 1, 'random': 0})
  seen = []
  for _ in range(6):
    timestep = env.reset()
    seen.append(float(timestep.observation['target_velocity'][0]))
  assert seen == [0.05, 0.10, 0.15, 0.20, 0.25, 0.05]


def test_random_schedule_uses_the_task_random_state():
  def targets(seed):
    env = suite.load('snake', 'track_velocity', task_kwargs={
        'episode_steps': 1, 'random': seed, 'schedule_mode': 'random'})
    return [float(env.reset().observation['target_velocity'][0])
            for _ in range(12)]
  assert targets(0) == targets(0)
  assert set(targets(0)) <= set(snake.TRAINING_SCHEDULE)
  assert len(set(targets(0))) > 1


def test_target_velocity_can_change_mid_episode(env):
  env.reset()
  env.task.set_target_velocity(0.2)
  timestep = env.step(np.zeros(8))
  assert timestep.observation['target_velocity'][0] == 0.2
  with pytest.raises(ValueError, match='target_velocity'):
    env.task.set_target_velocity(float('inf'))


def test_actions_are_clipped_and_scaled(env):
  env.reset()
  # The authors' robot: the action is the position servo's ctrl.
  env.step(np.array([3.0, -3.0, 1.5, -0.75, 0, 0, 0, 0]))
  ctrl = env.physics.bind(env.task.snake.actuators).ctrl
  np.testing.assert_allclose(ctrl[:4], [1.5, -1.5, 1.5, -0.75], rtol=1e-12)
  # The light preset: the paper's text, +-1.5 -> +-90 deg joint targets.
  light = suite.load('snake', 'track_velocity',
                     task_kwargs={'preset': 'light', 'random': 0})
  light.reset()
  light.step(np.array([3.0, -3.0, 1.5, -0.75, 0, 0, 0, 0]))
  ctrl = light.physics.bind(light.task.snake.actuators).ctrl
  np.testing.assert_allclose(
      ctrl[:4], np.deg2rad([90, -90, 90, -45]), rtol=1e-12)
  # Torque motors: +-1.5 -> +-20 N.
  torque = suite.load('snake', 'track_velocity_torque',
                      task_kwargs={'random': 0})
  torque.reset()
  torque.step(np.array([3.0, -0.75, 0, 0, 0, 0, 0, 0]))
  ctrl = torque.physics.bind(torque.task.snake.actuators).ctrl
  np.testing.assert_allclose(ctrl[:2], [20.0, -10.0], rtol=1e-12)
  assert torque.action_spec().name.startswith('motor_1')


def test_non_finite_action_is_refused_and_env_stays_usable(env):
  env.reset()
  env.step(np.zeros(8))
  state = env.physics.get_state().copy()
  bad = np.zeros(8)
  bad[[2, 5]] = [np.nan, np.inf]
  with pytest.raises(ValueError, match=r'indices \[2 5\]'):
    env.step(bad)
  np.testing.assert_array_equal(env.physics.get_state(), state)
  with pytest.raises(ValueError, match='shape'):
    env.step(np.zeros(7))
  timestep = env.step(np.zeros(8))
  assert timestep.mid()


def test_diverging_simulation_raises_a_clear_error(env):
  env.reset()
  env.physics.data.qvel[:] = np.nan
  with pytest.raises(snake.SimulationDivergedError, match='diverged'):
    env.step(np.zeros(8))
  assert env.reset().first()


@pytest.mark.parametrize('preset', ['bing2019', 'light'])
def test_a_diverging_override_raises_never_returns_nan(preset):
  # A servo far too stiff for the timestep, without force limit.
  env = suite.load('snake', 'track_velocity', task_kwargs={
      'preset': preset, 'servo_kp': 1e7, 'force_limit': 1e9, 'random': 0})
  timestep = env.reset()
  with pytest.raises(snake.SimulationDivergedError, match='diverged'):
    for k in range(200):
      timestep = env.step(np.full(8, 1.5 if k % 2 else -1.5))
      for value in timestep.observation.values():
        assert np.isfinite(value).all()


def test_shaking_in_place_earns_no_velocity_reward():
  """All joints bend in phase: the head swings at ~v_t, the body stays put.

  On the light preset, whose stiff servos make the head swing fast (the
  authors' softer robot barely moves its head this way).
  """
  env = suite.load('snake', 'track_velocity',
                   task_kwargs={'target_velocity': 0.15, 'random': 0,
                                'preset': 'light'})
  env.reset()
  previous = env.physics.named.data.site_xpos['snake/head'].copy()
  head_rewards, velocity_rewards = [], []
  for k in range(200):
    env.step(1.2 * np.sin(2 * np.pi * 0.5 * k * 0.05) * np.ones(8))
    head = env.physics.named.data.site_xpos['snake/head'].copy()
    head_speed = np.linalg.norm(head - previous) / 0.05
    previous = head
    head_rewards.append(snake.velocity_reward(0.15, head_speed))
    velocity_rewards.append(
        snake.velocity_reward(0.15, env.task.last_velocity))
  assert np.mean(head_rewards) > 0.15  # A head-speed reward would be fooled...
  assert np.mean(velocity_rewards) < 0.01  # ... progress is not.


def test_reward_terms_at_key_points():
  vr, pr = snake.velocity_reward, snake.power_reward
  assert vr(0.1, 0.1) == 1.0
  assert vr(0.1, 0.3) == pytest.approx(0.0, abs=1e-12)  # v_t + a1
  assert vr(0.1, -0.1) == pytest.approx(0.0, abs=1e-12)  # v_t - a1
  assert vr(0.1, 0.5) == 0.0 and vr(0.1, -2.0) == 0.0  # clipped beyond
  assert vr(0.1, 0.2) == pytest.approx(0.5 ** 5)
  assert pr(0.0) == 1.0 and pr(1.0) == 0.0
  assert pr(0.1) == pytest.approx(0.9 ** (1 / 0.36))
  assert snake.snake_reward(0.1, 0.2, 0.1) == pytest.approx(
      0.5 ** 5 * 0.9 ** (1 / 0.36))


def test_reward_uses_the_step_velocity_and_power(env):
  env.reset()
  for _ in range(20):
    timestep = env.step(np.full(8, 0.5) * np.sin(np.arange(8)))
  expected = snake.snake_reward(0.15, env.task.last_velocity,
                                     env.task.last_normalised_power)
  assert timestep.reward == pytest.approx(expected)
  assert env.task.last_power > 0


def test_step_power_integrates_every_substep(env):
  """The step's power is the mean over its four substeps, not a sample.

  Replays the step with plain mj_step on a copy of the state and recomputes
  |qfrc_actuator * qvel| after every substep.
  """
  import mujoco
  env.reset()
  for _ in range(10):
    env.step(np.full(8, 1.0))
  model = env.physics.model.ptr
  data = mujoco.MjData(model)
  mujoco.mj_copyData(data, model, env.physics.data.ptr)
  dof = env.physics.bind(env.task.snake.joints).dofadr
  action = np.array([1.0, -1.0, 0.5, 0.2, -0.3, 1.2, -1.5, 0.0])
  env.step(action)
  data.ctrl[:] = env.task.snake.config.action_to_ctrl(action)
  samples = []
  for _ in range(4):
    mujoco.mj_step(model, data)
    samples.append(np.abs(data.qfrc_actuator[dof] * data.qvel[dof]))
  np.testing.assert_allclose(env.task.last_joint_power,
                             np.mean(samples, axis=0), rtol=1e-9)
  assert np.ptp(np.array(samples)[:, 0]) > 0  # Substeps do differ.
  np.testing.assert_allclose(env.physics.data.qpos, data.qpos, rtol=1e-12)


# --- The task configs ---------------------------------------------------------

CONFIGS = {'track_velocity': config.VelocityConfig,
           'track_velocity_torque': config.VelocityConfig,
           'track_velocity_wheelless': config.WheellessConfig,
           **{f'follow_{t}': config.TrackingConfig for t in config.TRACKS}}


def test_every_task_has_its_config():
  assert set(CONFIGS) == {task for _, task in suite.ALL_TASKS}
  assert snake.TrackVelocity.CONFIG is config.VelocityConfig
  assert tracking.TrackTarget.CONFIG is config.TrackingConfig
  assert wheelless.TrackVelocityWheelless.CONFIG is config.WheellessConfig


@pytest.mark.parametrize('task', sorted(CONFIGS))
def test_config_fields_are_the_valid_task_kwargs(task):
  """The fields, the snake constants and the entities are what suite.load
  takes; the named tracking tasks fix their track."""
  fields = {f.name for f in dataclasses.fields(CONFIGS[task])}
  fixed = {'track'} if task.startswith('follow_') else set()
  assert suite.valid_task_kwargs(snake.SUITE[task]) == (
      fields - fixed | config.SNAKE_KWARGS | {'snake', 'arena'})
  assert 'snake_config' not in fields  # the robot it runs: no kwarg.


@pytest.mark.parametrize('task', ['track_velocity', 'follow_wave',
                                  'track_velocity_wheelless'])
def test_an_unknown_kwarg_is_named_with_the_valid_ones(task):
  with pytest.raises(ValueError) as info:
    suite.load('snake', task, task_kwargs={'floor_fricton': 0.9})
  message = str(info.value)
  assert f"Unknown task_kwargs ['floor_fricton'] of task '{task}'" in message
  for name in ('floor_friction', 'episode_steps', 'n_modules', 'preset'):
    assert repr(name) in message, name
  # Built directly, the task names it too (and lists its config's fields).
  with pytest.raises(ValueError, match=r"\['floor_fricton'\].*'floor_frictio"
                     r"n'"):
    snake.TrackVelocity(floor_fricton=0.9)


@pytest.mark.parametrize('config_class,kwargs,match', [
    (config.VelocityConfig, {'episode_steps': 0}, 'episode_steps'),
    (config.VelocityConfig, {'schedule_mode': 'shuffle'}, 'schedule_mode'),
    (config.VelocityConfig, {'mass_scale': (1.2, 0.8)}, 'mass_scale'),
    (config.VelocityConfig, {'control_timestep': -0.05}, 'control_timestep'),
    (config.VelocityConfig, {'damaged_joints': [{'joint': 1, 'mode': 'x'}]},
     r'damaged_joints\[0\]: mode'),
    (config.VelocityConfig, {'reward_velocity': 'fast'}, 'reward_velocity'),
    (config.TrackingConfig, {'set_distance': float('nan')}, 'set_distance'),
    (config.TrackingConfig, {'track': 'spiral'}, "Unknown track 'spiral'"),
    (config.WheellessConfig, {'lateral_friction': 0.05}, 'lateral_friction'),
])
def test_a_config_names_a_bad_value_when_built(config_class, kwargs, match):
  with pytest.raises(ValueError, match=match):
    config_class(**kwargs)


def test_the_snake_bounds_what_needs_it():
  """A joint index and the noise bound are checked once the robot is known:
  on its own a config cannot tell 9 joints from 8."""
  damage = [{'joint': 9, 'mode': 'locked'}]
  assert config.VelocityConfig(damaged_joints=damage).damaged_joints == (
      config.JointDamage(9, 'locked'),)
  snake_config = snake.robot.SnakeConfig()
  with pytest.raises(ValueError, match=r'joint must be an integer in 1\.\.8'):
    config.VelocityConfig(damaged_joints=damage, snake_config=snake_config)
  with pytest.raises(ValueError, match='physics_timestep .0.0125 s'):
    config.VelocityConfig(control_timestep=0.01, snake_config=snake_config)


def test_configs_are_frozen_and_the_task_exposes_its_own():
  for config_class in set(CONFIGS.values()):
    with pytest.raises(dataclasses.FrozenInstanceError):
      config_class().episode_steps = 3
  env = suite.load('snake', 'track_velocity', task_kwargs={
      'target_velocity': 0.1, 'floor_friction': [0.8, 1.2], 'random': 0})
  task_config = env.task.config
  assert isinstance(task_config, config.VelocityConfig)
  assert task_config.target_velocity == 0.1
  assert task_config.floor_friction == (0.8, 1.2)  # normalised to a tuple.
  # Resolved: the defaults the snake gives.
  assert task_config.physics_timestep == env.physics.timestep() == 0.0125
  assert task_config.phi_dot_max == env.task.phi_dot_max == 25.0
  assert task_config.robustness_options == env.task.robustness_options
  with pytest.raises(dataclasses.FrozenInstanceError):
    task_config.target_velocity = 0.2


def test_a_task_takes_a_config_with_kwargs_over_it():
  base = config.VelocityConfig(target_velocity=0.1, episode_steps=5)
  task = snake.TrackVelocity(base, episode_steps=7)
  assert task.config.target_velocity == 0.1 and task.episode_steps == 7
  assert base.episode_steps == 5  # the given config is left as it was.
  with pytest.raises(ValueError, match='takes a TrackingConfig'):
    tracking.TrackTarget(base)
