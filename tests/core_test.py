"""The core steps N copies as N single envs step, and says what it cannot."""

import numpy as np
import pytest

from snake_suite import core, suite
from snake_suite.tasks import snake
from snake_suite.wrappers import vector

EPISODE = 5
KWARGS = {'episode_steps': EPISODE}


def _envs(seeds, task='track_velocity', **kwargs):
  return [suite.load('snake', task,
                     task_kwargs={**KWARGS, **kwargs, 'random': s})
          for s in seeds]


@pytest.mark.parametrize('kwargs', [{}, {'reward_velocity': 'authors'},
                                    {'reward_velocity': 'authors',
                                     'velocity_reward_shape': 'authors'},
                                    {'power_scale_w': 30.0}])
def test_metrics_equal_the_single_envs_task_figures(kwargs):
  seeds = (4, 9)
  stepper = core.Core.over(_envs(seeds, **kwargs))
  singles = _envs(seeds, **kwargs)
  state = stepper.reset()
  for i, env in enumerate(singles):
    first = env.reset().observation
    for key in core.OBSERVATION_KEYS:
      np.testing.assert_array_equal(state.observation[key][i],
                                    np.reshape(first[key], -1))
  actions = np.random.default_rng(1).uniform(-1.5, 1.5, (EPISODE, 2, 8))
  for t, action in enumerate(actions):
    state = stepper.step(state, action)
    for i, env in enumerate(singles):
      timestep = env.step(action[i])
      task, metrics = env.task, state.metrics
      assert state.reward[i] == timestep.reward
      assert state.step[i] == task.step_count == t + 1
      assert state.last[i] == timestep.last()
      assert metrics['velocity'][i] == task.last_velocity
      assert metrics['head_progress'][i] == task.last_head_progress
      assert metrics['authors_velocity'][i] == task.last_authors_velocity
      assert metrics['power'][i] == task.last_power
      assert metrics['target_velocity'][i] == task.target_velocity
      np.testing.assert_array_equal(metrics['joint_power'][i],
                                    task.last_joint_power)
      np.testing.assert_array_equal(metrics['target_point'][i],
                                    task.target_point)
      for key in core.OBSERVATION_KEYS:
        np.testing.assert_array_equal(state.observation[key][i],
                                      np.reshape(timestep.observation[key],
                                                 -1))
  assert state.last.all()
  # The step's figures tell the copies apart (not a shared constant).
  assert state.metrics['velocity'][0] != state.metrics['velocity'][1]


def test_step_returns_a_new_state():
  stepper = core.Core.over(_envs([0]))
  start = stepper.reset()
  after = stepper.step(start, np.zeros((1, 8)))
  assert start.step[0] == 0 and after.step[0] == 1
  assert np.isnan(start.metrics['velocity'][0])
  assert np.isfinite(after.metrics['velocity'][0])
  with pytest.raises(ValueError, match='shape'):
    stepper.step(after, np.zeros((2, 8)))


class _Undeclared(snake.TrackVelocity):
  """Inherits STEPS_ON_CORE but does not declare it."""


def test_unsupported_names_the_reason():
  env = _envs([0])[0]
  assert core.unsupported(env) is None
  undeclared = snake.make_environment(_Undeclared, task_kwargs=KWARGS)
  assert 'STEPS_ON_CORE' in core.unsupported(undeclared)
  patched = _envs([0])[0]
  patched.task.get_reward = lambda physics: 0.0
  assert 'get_reward' in core.unsupported(patched)
  hooked = _envs([0])[0]
  hooked.add_extra_hook('after_step', lambda physics, random_state: None)
  assert 'extra hooks' in core.unsupported(hooked)
  noisy = _envs([0])[0]
  noisy.task.snake.observables.joints_pos.corruptor = lambda x, **_: x
  assert 'read raw' in core.unsupported(noisy)
  with pytest.raises(ValueError, match='cannot step copy 1: .*STEPS_ON_CORE'):
    core.Core.over([env, undeclared])


def test_tracking_tasks_step_on_the_core_but_not_as_replicas():
  kwargs = {'episode_steps': EPISODE}
  with vector.make('snake', 'follow_line', 2, task_kwargs=kwargs) as venv:
    assert venv.mode == 'batched' and venv.batched
  tracking_env = _envs([0], task='follow_line')[0]
  tracking_env.reset()
  with pytest.raises(ValueError, match='TrackTarget adds to its step'):
    core.Core.replicas(tracking_env, 2)
  with pytest.raises(ValueError, match='other reward or step constants'):
    core.Core.over([_envs([0])[0], tracking_env])


def test_replicas_start_from_the_environment_and_reset_there():
  env = _envs([3], initial_joint_noise=0.2)[0]
  env.reset()
  stepper = core.Core.replicas(env, 3)
  state = stepper.reset()
  np.testing.assert_array_equal(state.observation['snake/joints_pos'][1],
                                env.physics.data.qpos[stepper.layout.qpos])
  actions = np.random.default_rng(0).uniform(-1, 1, (3, 8))
  after = stepper.step(state, actions)
  again = stepper.step(stepper.reset(), actions)
  np.testing.assert_array_equal(after.metrics['velocity'],
                                again.metrics['velocity'])
  assert len(set(after.metrics['velocity'].tolist())) == 3
  # A copy outside `active` is not stepped.
  held = stepper.step(stepper.reset(), actions,
                      active=np.array([True, False, True]))
  assert held.step.tolist() == [1, 0, 1]
  np.testing.assert_array_equal(held.positions['com'][1],
                                state.positions['com'][1])
  with pytest.raises(ValueError, match='from_step'):
    core.Core.replicas(_envs([0], damaged_joints=[
        {'joint': 2, 'mode': 'locked', 'from_step': 2}])[0], 2)
  with pytest.raises(ValueError, match='n must be'):
    core.Core.replicas(env, 0)
