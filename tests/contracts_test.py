"""SnakeEnvironment keeps composer.Environment's contracts.

Its `step` runs on the suite's core at N = 1 (the velocity and tracking
tasks) or, for a task the core does not step (a hook of its own, an
undeclared subclass), in composer's own loop; these tests pin that both
honour every composer argument (time_limit,
raise_exception_on_physics_error), that the core gives composer's
trajectory, and that both name the time at which MuJoCo flagged a
diverging simulation.
"""

import logging
import re

import dm_env
import numpy as np
import pytest
from dm_control import composer
from dm_control.rl import control

from snake_suite import suite
from snake_suite.tasks import snake

N_SUBSTEPS = 4  # 50 ms control steps of 12.5 ms physics steps.
# A stiff servo without force limit, for Euler at 12.5 ms: each of these
# diverges within a few steps, at a different substep.
STIFF = {'force_limit': 1e9}


def _load(task_kwargs=None, **environment_kwargs):
  return suite.load('snake', 'track_velocity',
                    task_kwargs={'random': 0, **(task_kwargs or {})},
                    environment_kwargs=environment_kwargs)


def _use_composer_loop(env):
  """An extra substep hook that does nothing: composer's loop must run it."""
  env.add_extra_hook('after_substep', lambda physics, random_state: None)


class _OffCoreTask(snake.TrackVelocity):
  """The velocity task, undeclared for the core: composer's loop steps it."""


LOOPS = ['core', 'composer']


def _load_loop(loop, task_kwargs=None, **environment_kwargs):
  """A fresh environment whose episodes step in `loop` (checked on a twin
  at a reset, so that the returned one has not started an episode)."""

  def build():
    if loop == 'composer':
      return snake.make_environment(_OffCoreTask, random=0,
                                    environment_kwargs=environment_kwargs,
                                    task_kwargs=task_kwargs)
    return _load(task_kwargs, **environment_kwargs)

  twin = build()
  twin.reset()
  assert twin.steps_on_core == (loop == 'core'), twin.core_unsupported
  return build()


def _actions(n, seed=0):
  return np.random.default_rng(seed).uniform(-1.5, 1.5, (n, 8))


def _record(env, timestep):
  """Everything a step returns or leaves behind, as one flat vector."""
  observation = snake.flatten_observation(timestep.observation)
  task = env.task
  return np.concatenate([
      observation, timestep.observation['heading_error'],
      [timestep.reward, timestep.discount, task.last_velocity,
       task.last_head_progress], task.last_joint_power,
      env.physics.get_state()])


def _rollout(env, actions, step=None):
  step = step or type(env).step
  env.reset()
  records, types = [], []
  for action in actions:
    timestep = step(env, action)
    records.append(_record(env, timestep))
    types.append(timestep.step_type)
  return np.array(records), types


@pytest.mark.parametrize('loop', LOOPS)
@pytest.mark.parametrize('time_limit,steps', [(1.0, 20), (0.05, 1),
                                              (0.51, 11)])
def test_time_limit_ends_the_episode_after_its_steps(loop, time_limit, steps):
  # 1 s is 80 substeps of 12.5 ms, which add up to 0.9999999999999984 s:
  # composer's own comparison would run a 21st step.
  env = _load_loop(loop, {'episode_steps': 1000}, time_limit=time_limit)
  env.reset()
  for k in range(steps):
    timestep = env.step(np.zeros(8))
    assert timestep.last() == (k == steps - 1), k
  assert timestep.discount == 1.0  # a time limit is no failure.
  assert 0.0 <= timestep.reward <= 1.0
  assert env.step(np.zeros(8)).first()
  for _ in range(steps - 1):
    assert env.step(np.zeros(8)).mid()
  assert env.step(np.zeros(8)).last()


def test_the_core_gives_composers_trajectory():
  actions = _actions(30)
  ours_env = _load_loop('core', {'episode_steps': 30})
  composer_env = _load({'episode_steps': 30})
  ours, our_types = _rollout(ours_env, actions)
  stock, stock_types = _rollout(composer_env, actions,
                                step=composer.Environment.step)
  np.testing.assert_array_equal(ours, stock)
  assert our_types == stock_types
  assert our_types[-1] == dm_env.StepType.LAST
  assert np.ptp(ours[:, 0]) > 0.1  # the joints do move.


def test_a_pose_set_between_steps_is_where_the_next_step_starts():
  """A dm_env user may move the physics between steps (a pose after reset,
  a restored state): the core starts its next step from there, as
  composer's loop does, figures and step count included."""
  actions = _actions(8)

  def rollout(env, step, poses=(0, 4)):
    env.reset()
    rows = []
    for k, action in enumerate(actions):
      if k in poses:
        with env.physics.reset_context():
          env.physics.bind(env.task.snake.joints).qpos = 0.3 * (-1) ** k
      rows.append(np.append(_record(env, step(env, action)),
                            env.task.step_count))
    return np.array(rows)

  ours = rollout(_load_loop('core', {'episode_steps': 30}), type(_load()).step)
  stock = rollout(_load({'episode_steps': 30}), composer.Environment.step)
  np.testing.assert_array_equal(ours, stock)
  assert ours[-1, -1] == len(actions)
  unmoved = rollout(_load({'episode_steps': 30}), composer.Environment.step,
                    poses=())
  assert not np.array_equal(ours[:, :-1], unmoved[:, :-1])


ROBUSTNESS = {
    'floor_friction': (0.6, 1.25), 'mass_scale': (0.8, 1.2),
    'wheel_hinge_damping': 0.1, 'initial_joint_noise': 0.1,
    'initial_heading': (-0.5, 0.5),
    'damaged_joints': [{'joint': 4, 'mode': 'locked', 'from_step': 7},
                       {'joint': 2, 'mode': 'weak', 'fraction': 0.3,
                        'from_step': 12},
                       {'joint': 6, 'mode': 'weak', 'fraction': 0.5}]}


def test_the_core_gives_composers_trajectory_with_robustness_options():
  """Damage that sets in mid-episode, draws and a perturbed start: every
  loop applies them alike, over two episodes."""
  actions = _actions(30)
  options = {'episode_steps': 15, **ROBUSTNESS}
  ours_env, composer_env = _load_loop('core', options), _load(options)
  ours, _ = _rollout(ours_env, actions)
  stock, _ = _rollout(composer_env, actions, step=composer.Environment.step)
  np.testing.assert_array_equal(ours, stock)
  plain, _ = _rollout(_load({'episode_steps': 15}), actions)
  assert not np.array_equal(ours, plain)


class _CountingTask(snake.TrackVelocity):
  """A task with a substep hook of its own."""

  calls = 0

  def before_substep(self, physics, action, random_state):
    self.calls += 1


class _CountingPowerTask(snake.TrackVelocity):
  """A task extending the power integration hook."""

  calls = 0

  def after_substep(self, physics, random_state):
    super().after_substep(physics, random_state)
    self.calls += 1


def _env_of(task):
  return snake.SnakeEnvironment(task, random_state=0,
                                strip_singleton_obs_buffer_dim=True)


@pytest.mark.parametrize('task_class', [_CountingTask, _CountingPowerTask])
def test_a_task_substep_hook_runs_every_substep(task_class):
  actions = _actions(5)
  env = _env_of(task_class(target_velocity=0.1))
  hooked, _ = _rollout(env, actions)
  assert not env.steps_on_core
  assert env.task.calls == N_SUBSTEPS * len(actions)
  plain, _ = _rollout(_env_of(snake.TrackVelocity(target_velocity=0.1)),
                      actions)
  np.testing.assert_array_equal(hooked, plain)  # power included.


def test_an_entity_substep_hook_runs_every_substep():
  env = _load()
  calls = []
  # composer memoises entity hooks when it compiles, at reset.
  env.task.snake.before_substep = lambda physics, random_state: calls.append(
      physics.time())
  env.reset()
  assert not env.steps_on_core
  for _ in range(3):
    env.step(np.zeros(8))
  assert len(calls) == 3 * N_SUBSTEPS
  np.testing.assert_allclose(np.diff(calls), 0.0125)


def test_an_extra_substep_hook_runs_every_substep():
  env = _load()
  calls = []
  env.add_extra_hook('before_substep',
                     lambda physics, action, random_state: calls.append(1))
  env.reset()
  for _ in range(3):
    env.step(np.zeros(8))
  assert len(calls) == 3 * N_SUBSTEPS


def test_any_substep_hook_of_an_entity_takes_composers_loop():
  # Declared by identity, not guessed from bytecode: even an empty hook set
  # on an entity runs (composer's loop, the same numbers).
  env = _load()

  def nothing(physics, random_state):
    """Does nothing."""

  env.task.snake.after_substep = nothing
  env.reset()
  assert 'entity Snake has its own' in env.core_unsupported


def _diverge(env):
  """Puts NaN into the velocities: the next step diverges."""
  env.reset()
  for _ in range(40):  # to t = 2 s.
    env.step(np.zeros(8))
  env.physics.data.qvel[:] = np.nan


@pytest.mark.parametrize('loop', LOOPS)
def test_a_diverged_step_raises_by_default(loop):
  env = _load_loop(loop)
  _diverge(env)
  with pytest.raises(snake.SimulationDivergedError, match='diverged') as info:
    env.step(np.zeros(8))
  assert isinstance(info.value, control.PhysicsError)  # composer's type.
  assert env.step(np.zeros(8)).first()


@pytest.mark.parametrize('loop', LOOPS)
def test_a_diverged_step_ends_the_episode_if_asked(loop, caplog):
  env = _load_loop(loop, raise_exception_on_physics_error=False)
  _diverge(env)
  with caplog.at_level(logging.WARNING):
    timestep = env.step(np.zeros(8))
  assert timestep.last()
  assert timestep.reward == 0.0 and timestep.discount == 0.0
  assert any('mjWARN_BADQPOS' in r.getMessage() for r in caplog.records)
  assert env.step(np.zeros(8)).first()
  assert env.step(np.zeros(8)).mid()


def _mujoco_time(caplog) -> str:
  """The time in MuJoCo's own instability warning, e.g. '2.0125'."""
  times = [m.group(1) for r in caplog.records
           if (m := re.search(r'unstable\. Time = ([0-9.]+)\.',
                              r.getMessage()))]
  assert len(times) == 1, times
  return times[0]


@pytest.mark.parametrize('loop', LOOPS)
@pytest.mark.parametrize('servo_kp', [None, 1e3, 3e3, 3e4, 1e5])
def test_divergence_names_the_time_mujoco_flagged(loop, servo_kp, caplog):
  """MuJoCo resets the state when it flags it: the error must not read the
  time after that reset (it said t = 0.050 s where MuJoCo logged 51.4 s).

  The stiff servos diverge at different substeps of their first few steps;
  servo_kp=None puts NaN into the velocities at t = 2 s.
  """
  env = _load_loop(loop, None if servo_kp is None
                   else {**STIFF, 'servo_kp': servo_kp})
  with caplog.at_level(logging.WARNING):
    with pytest.raises(snake.SimulationDivergedError) as info:
      if servo_kp is None:
        _diverge(env)
        env.step(np.zeros(8))
      else:
        env.reset()
        for k in range(50):
          env.step(np.full(8, 1.5 if (k // 3) % 2 else -1.5))
  flagged = _mujoco_time(caplog)
  assert f'at t = {flagged} s' in str(info.value)
  if servo_kp is None:
    assert flagged == '2.0125'  # the first substep's mj_step1 after 2 s.


def test_a_task_off_the_core_says_so_once(caplog):
  """Nothing falls back silently: the first reset of an environment whose
  task the core does not step logs why (once, not every episode)."""
  env = _load_loop('composer')
  caplog.clear()  # what the twin _load_loop checks on said.
  with caplog.at_level(logging.WARNING):
    env.reset()
    env.reset()
  said = [r.getMessage() for r in caplog.records
          if "composer's own loop" in r.getMessage()]
  assert len(said) == 1 and 'does not declare STEPS_ON_CORE' in said[0]
  assert env.core_unsupported in said[0]


def test_the_step_figures_are_in_the_core_state_as_in_the_task():
  env = _load({'episode_steps': 5})
  assert env.state is None  # no episode yet.
  env.reset()
  assert env.state.step[0] == 0
  for action in _actions(3):
    env.step(action)
    metrics, task = env.state.metrics, env.task
    assert metrics['velocity'][0] == task.last_velocity
    assert metrics['authors_velocity'][0] == task.last_authors_velocity
    np.testing.assert_array_equal(metrics['joint_power'][0],
                                  task.last_joint_power)
  assert env.state.step[0] == task.step_count == 3
  off_core = _load_loop('composer')
  off_core.reset()
  assert off_core.state is None
