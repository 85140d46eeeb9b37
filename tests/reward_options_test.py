"""The reward's `power_scale_w` training option: named, off by default."""

import numpy as np
import pytest

from snake_suite import suite
from snake_suite.tasks import snake


def _run(**task_kwargs):
  env = suite.load('snake', 'track_velocity', task_kwargs={
      'target_velocity': 0.1, 'random': 0, **task_kwargs})
  env.reset()
  rewards, powers = [], []
  for k in range(30):
    timestep = env.step(np.full(8, 0.8 * np.sin(0.3 * k)))
    rewards.append(timestep.reward)
    powers.append(env.task.last_power)
  return env, np.array(rewards), np.array(powers)


def test_default_is_the_papers_reward():
  env, rewards, _ = _run()
  assert rewards[-1] == snake.snake_reward(0.1, env.task.last_velocity,
                                           env.task.last_normalised_power)
  assert env.task.power_scale_w is None


def test_power_scale_changes_the_reward_not_the_physics():
  _, paper, power = _run()
  env, scaled, scaled_power = _run(power_scale_w=50.0)
  np.testing.assert_array_equal(power, scaled_power)  # same trajectory.
  assert np.all(scaled <= paper) and np.any(scaled < 0.99 * paper)
  assert env.task.reward_power(1e6) == 1.0  # capped.
  assert env.task.reward_power(25.0) == pytest.approx(0.5)


@pytest.mark.parametrize('bad', [0.0, -3.0, float('nan'), 'x'])
def test_bad_power_scale_is_named(bad):
  with pytest.raises(ValueError, match='power_scale_w'):
    suite.load('snake', 'track_velocity', task_kwargs={'power_scale_w': bad})
