"""A saved environment state restores a randomised, damaged episode exactly."""

import numpy as np
import pytest

from snake_suite import suite
from snake_suite.agents.ppo import checkpoints, workers
from snake_suite.tasks import snake

OPTIONS = {'episode_steps': 30, 'mass_scale': (0.6, 1.4),
           'floor_friction': (0.7, 1.2), 'wheel_hinge_damping': (0.1, 0.3),
           'damaged_joints': [{'joint': 2, 'mode': 'locked', 'from_step': 3}]}


def test_restore_puts_the_drawn_robot_back():
  actions = np.random.default_rng(0).uniform(-1.5, 1.5, (12, 8))
  env = suite.load('snake', 'track_velocity', {**OPTIONS, 'random': 5})
  env.reset()
  for action in actions[:6]:
    env.step(action)
  # Through a checkpoint's round trip (tensors and back), as PPO saves it.
  saved = checkpoints.numpy_tree(
      checkpoints.tensor_tree(workers.env_state(env)))
  other = suite.load('snake', 'track_velocity', {**OPTIONS, 'random': 99})
  workers.restore_env_state(other, saved)
  assert other.task.episode_parameters == env.task.episode_parameters
  for field in workers.MODEL_FIELDS:
    np.testing.assert_array_equal(getattr(other.physics.model, field),
                                  getattr(env.physics.model, field))
  for action in actions[6:]:
    a, b = env.step(action), other.step(action)
    np.testing.assert_array_equal(a.observation['snake/joints_pos'],
                                  b.observation['snake/joints_pos'])
    assert a.reward == b.reward


def test_a_nominal_task_saves_no_model():
  env = suite.load('snake', 'track_velocity', {'random': 0})
  env.reset()
  assert workers.env_state(env)['model'] is None


def test_an_observable_with_memory_is_refused_by_name():
  """A delayed observable reads values earlier steps left in composer's
  buffers, which a state does not hold: saving it is refused."""
  env = suite.load('snake', 'track_velocity', {'random': 0})
  env.task.snake.observables.joints_vel.delay = 1
  env.reset()
  with pytest.raises(ValueError, match=r"\['snake/joints_vel'\].*delay"):
    workers.env_state(env)


def test_a_state_saved_with_composers_buffers_still_restores():
  """Checkpoints before 2026-12-24 also held composer's step-logging count
  and observation buffers; the next step reads neither."""
  actions = np.random.default_rng(1).uniform(-1.5, 1.5, (10, 8))
  env = suite.load('snake', 'track_velocity', {**OPTIONS, 'random': 5})
  env.reset()
  for action in actions[:5]:
    env.step(action)
  saved = {**workers.env_state(env), 'episode_step_count': 5,
           'observations': {'step_counter': 20, 'observables': []}}
  other = suite.load('snake', 'track_velocity', {**OPTIONS, 'random': 7})
  workers.restore_env_state(other, saved)
  for action in actions[5:]:
    a, b = env.step(action), other.step(action)
    np.testing.assert_array_equal(a.observation['snake/joints_vel'],
                                  b.observation['snake/joints_vel'])
    assert a.reward == b.reward and a.step_type == b.step_type


# Attributes a task rewrites at the start of every step or keeps as a
# cache, which a saved state need not hold: composer's loop notes where its
# step starts (start_com, start_centre, heading) and collects substep power
# (dof_power); the random track is rebuilt when its drawn headings are not
# the ones it was built from (built_headings, by identity).
_SCRATCH = {'_start_com', '_start_centre', '_heading', '_dof_power',
            '_built_headings'}


def _plain(obj) -> dict:
  """obj's attributes holding numbers, strings, tuples of them or numeric
  arrays: what a step could read as episode state."""
  plain = {}
  for name, value in vars(obj).items():
    if isinstance(value, np.ndarray) and value.dtype.kind in 'biuf':
      plain[name] = value
    elif isinstance(value, (bool, int, float, str, np.generic, type(None))):
      plain[name] = value
    elif isinstance(value, tuple) and all(
        isinstance(v, (bool, int, float, str, np.generic)) for v in value):
      plain[name] = value
  return plain


def _kwargs(task_name: str, seed: int, schedule) -> dict:
  valid = suite.valid_task_kwargs(snake.SUITE[task_name])
  kwargs = {'episode_steps': 6, 'random': seed}
  if 'schedule' in valid:
    kwargs['schedule'] = schedule
  if 'mass_scale' in valid:
    kwargs.update({k: v for k, v in OPTIONS.items() if k in valid
                   and k != 'episode_steps'})
  return kwargs


@pytest.mark.parametrize('task_name', suite.TASKS_BY_DOMAIN['snake'])
def test_the_declared_episode_state_is_all_a_restore_needs(task_name):
  """For every registered task: after a restore (through a checkpoint's
  round trip) into a copy built with another seed and schedule, every
  plain attribute of the task and environment equals the original's,
  scratch aside, and both step on bit for bit across an episode end."""
  actions = np.random.default_rng(2).uniform(-1.5, 1.5, (23, 8))
  env = suite.load('snake', task_name, _kwargs(task_name, 5, (0.05, 0.2)))
  env.reset()
  for action in actions[:15]:  # two episodes of 6 steps, then 3 more.
    env.step(action)
  saved = checkpoints.numpy_tree(
      checkpoints.tensor_tree(workers.env_state(env)))
  other = suite.load('snake', task_name, _kwargs(task_name, 99, (0.1,)))
  workers.restore_env_state(other, saved)
  for a, b in ((env.task, other.task), (env, other)):
    mine, theirs = _plain(a), _plain(b)
    differ = sorted(name for name in set(mine) | set(theirs)
                    if name not in _SCRATCH and not np.array_equal(
                        mine.get(name, 'absent'), theirs.get(name, 'absent')))
    assert not differ, f'{type(a).__name__}: {differ} not restored'
  assert other.task.episode_parameters == env.task.episode_parameters
  for action in actions[15:]:
    x, y = env.step(action), other.step(action)
    assert (x.step_type, x.reward) == (y.step_type, y.reward)
    for key in x.observation:
      np.testing.assert_array_equal(x.observation[key], y.observation[key])


def test_a_state_missing_a_declared_name_is_refused_by_name():
  env = suite.load('snake', 'track_velocity', {'random': 0})
  env.reset()
  saved = workers.env_state(env)
  del saved['task']['schedule']
  with pytest.raises(ValueError, match=r"missing \['schedule'\]"):
    workers.restore_env_state(env, saved)


def test_a_checkpoint_of_private_attributes_still_restores():
  """Checkpoints before 2026-12-25 held the task's and environment's
  attributes by their private names, the draws as a repr beside the
  model."""
  actions = np.random.default_rng(3).uniform(-1.5, 1.5, (10, 8))
  env = suite.load('snake', 'track_velocity', {**OPTIONS, 'random': 5})
  env.reset()
  for action in actions[:5]:
    env.step(action)
  saved = workers.env_state(env)
  task = saved['task']
  saved['model']['episode_parameters'] = repr(task.pop('episode_parameters'))
  saved['task'] = {'_' + name: value for name, value in task.items()}
  saved['task']['_n_joints'] = 8  # a constant such checkpoints also held.
  saved['environment'] = {'_episode_over': False, '_reset_next_step': False}
  other = suite.load('snake', 'track_velocity', {**OPTIONS, 'random': 7})
  workers.restore_env_state(other, saved)
  assert other.task.episode_parameters == env.task.episode_parameters
  for action in actions[5:]:
    a, b = env.step(action), other.step(action)
    np.testing.assert_array_equal(a.observation['snake/joints_vel'],
                                  b.observation['snake/joints_vel'])
    assert a.reward == b.reward and a.step_type == b.step_type


def test_an_environment_state_with_other_keys_is_refused_by_name():
  env = suite.load('snake', 'track_velocity', {'random': 0})
  env.reset()
  with pytest.raises(ValueError, match=r"episode_over only, got \['over'\]"):
    env.restore_episode_state({'over': True})
