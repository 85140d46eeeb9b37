"""A saved environment state restores a randomised, damaged episode exactly."""

import numpy as np
import pytest

from snake_suite import suite
from snake_suite.agents.ppo import checkpoints, workers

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
