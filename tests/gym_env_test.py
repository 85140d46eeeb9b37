"""Tests of the Gymnasium adapter (skipped without gymnasium)."""

import numpy as np
import pytest

gymnasium = pytest.importorskip(
    'gymnasium', reason='gymnasium is an optional extra: pip install '
    'snake-suite[gym]')

from gymnasium.utils import env_checker  # noqa: E402

from snake_suite.agents.ppo import workers  # noqa: E402
from snake_suite.wrappers import gym_env  # noqa: E402


def test_check_env_passes():
  env = gym_env.SnakeGymEnv(task_kwargs={'episode_steps': 20})
  env_checker.check_env(env, skip_render_check=True)


def test_spaces_match_the_dm_env_specs():
  env = gym_env.SnakeGymEnv()
  assert env.observation_space.shape == (26,)
  assert env.action_space.shape == (8,)
  np.testing.assert_allclose(env.action_space.low, -1.5)
  np.testing.assert_allclose(env.action_space.high, 1.5)


def test_time_limit_is_a_truncation_not_a_termination():
  env = gym_env.SnakeGymEnv(task_kwargs={'episode_steps': 3,
                                         'target_velocity': 0.2})
  obs, info = env.reset(seed=0)
  assert obs.dtype == np.float32 and info['target_velocity'] == 0.2
  flags = [env.step(np.zeros(8))[2:4] for _ in range(3)]
  assert flags == [(False, False), (False, False), (False, True)]


def test_task_schedule_warmup_and_reset_options_set_the_target():
  env = gym_env.SnakeGymEnv(task_kwargs={
      'schedule': (0.05, 0.25), 'warmup_episodes': 1,
      'warmup_velocity': 0.1})
  targets = []
  for _ in range(4):
    obs, info = env.reset()
    targets.append(obs[-1])
    # The observation is the task's own target, not a patched copy.
    assert obs[-1] == np.float32(env.dm_env.task.target_velocity)
    assert info['target_velocity'] == env.dm_env.task.target_velocity
  np.testing.assert_allclose(targets, [0.1, 0.05, 0.25, 0.05], rtol=1e-6)
  obs, _ = env.reset(options={'target_velocity': 0.15})
  np.testing.assert_allclose(obs[-1], 0.15, rtol=1e-6)
  *_, info = env.step(np.zeros(8))
  assert info['target_velocity'] == 0.15
  assert np.isfinite(info['velocity']) and info['power'] >= 0
  # A seeded reset starts the warm-up over.
  assert env.reset(seed=0)[0][-1] == np.float32(0.1)


def test_copies_given_target_schedule_kwargs_follow_the_global_schedule():
  schedule = workers.TargetSchedule((0.05, 0.2, 0.15), warmup_episodes=4,
                                    warmup_velocity=0.1)
  n = 3
  for i in range(n):
    env = gym_env.SnakeGymEnv(task_kwargs={'episode_steps': 1,
                                           **schedule.task_kwargs(i, n)})
    targets = [env.reset()[1]['target_velocity'] for _ in range(5)]
    assert targets == [schedule(j * n + i) for j in range(5)]


def test_same_seed_same_trajectory():
  def rollout(seed):
    env = gym_env.SnakeGymEnv(task_kwargs={'schedule_mode': 'random'})
    env.action_space.seed(seed)
    obs = [env.reset(seed=seed)[0]]
    obs += [env.step(env.action_space.sample())[0] for _ in range(5)]
    return np.array(obs)
  np.testing.assert_array_equal(rollout(1), rollout(1))


def test_random_key_in_task_kwargs_is_refused():
  with pytest.raises(ValueError, match='reset'):
    gym_env.SnakeGymEnv(task_kwargs={'random': 3})
