"""The target-velocity warm-up as a task option (PPO's paper protocol)."""

import numpy as np
import pytest

from snake_suite import suite
from snake_suite.agents.ppo import workers


def _env(**task_kwargs):
  return suite.load('snake', 'track_velocity',
                    task_kwargs={'episode_steps': 2, 'random': 0,
                                 **task_kwargs})


def _episode_targets(env, episodes: int) -> list[float]:
  """v_t of each episode, checking that the observation shows it."""
  targets = []
  for _ in range(episodes):
    timestep = env.reset()
    target = env.task.target_velocity
    np.testing.assert_array_equal(timestep.observation['target_velocity'],
                                  [target])
    while not timestep.last():
      timestep = env.step(np.zeros(8))
      np.testing.assert_array_equal(
          timestep.observation['target_velocity'], [target])
      assert env.task.target_velocity == target
    targets.append(target)
  return targets


def test_warmup_episodes_then_the_schedule_from_its_start():
  env = _env(schedule=(0.05, 0.2, 0.15), warmup_episodes=2,
             warmup_velocity=0.07)
  assert env.task.warmup_episodes == 2 and env.task.warmup_velocity == 0.07
  assert _episode_targets(env, 6) == [0.07, 0.07, 0.05, 0.2, 0.15, 0.05]
  assert env.task.episode == 6


def test_no_warmup_by_default():
  env = _env(schedule=(0.05, 0.2))
  assert env.task.warmup_episodes == 0
  assert _episode_targets(env, 3) == [0.05, 0.2, 0.05]


def test_warmup_before_a_fixed_target():
  env = _env(target_velocity=0.2, warmup_episodes=1, warmup_velocity=0.1)
  assert _episode_targets(env, 3) == [0.1, 0.2, 0.2]


def test_warmup_before_random_draws():
  schedule = (0.05, 0.2, 0.25)
  env = _env(schedule=schedule, schedule_mode='random', warmup_episodes=3,
             warmup_velocity=0.12)
  targets = _episode_targets(env, 12)
  assert targets[:3] == [0.12] * 3
  assert set(targets[3:]) <= set(schedule) and len(set(targets[3:])) > 1


@pytest.mark.parametrize('name, value', [
    ('warmup_episodes', -1), ('warmup_episodes', 1.5),
    ('warmup_episodes', True), ('warmup_episodes', '3'),
    ('warmup_velocity', -0.1), ('warmup_velocity', float('nan')),
    ('warmup_velocity', float('inf')), ('warmup_velocity', 'fast')])
def test_bad_warmup_values_name_the_argument(name, value):
  with pytest.raises(ValueError, match=name):
    _env(**{name: value})


@pytest.mark.parametrize('num_envs, first_episode, warmup, schedule', [
    (1, 0, 3, (0.05, 0.2)),
    (3, 0, 4, (0.05, 0.2, 0.15)),
    (4, 7, 10, (0.05, 0.1, 0.15, 0.2, 0.25)),  # warm-up ends mid-round.
    (2, 13, 5, (0.05, 0.2, 0.15, 0.1)),  # resumed after the warm-up.
])
def test_copy_task_kwargs_give_the_global_schedule(num_envs, first_episode,
                                                   warmup, schedule):
  target_schedule = workers.TargetSchedule(schedule, warmup, 0.11)
  for i in range(num_envs):
    kwargs = target_schedule.task_kwargs(i, num_envs, first_episode)
    env = _env(**kwargs)
    episodes = [first_episode + j * num_envs + i for j in range(9)]
    # The global rule, written out: warm-up first, then cycle by index.
    expected = [0.11 if e < warmup else schedule[e % len(schedule)]
                for e in episodes]
    assert [target_schedule(e) for e in episodes] == expected
    assert _episode_targets(env, 9) == expected


def test_copy_task_kwargs_refuse_a_copy_outside_the_pool():
  with pytest.raises(ValueError, match='copy'):
    workers.TargetSchedule().task_kwargs(3, 3)


def test_workers_observe_the_task_target():
  spec = workers.EnvSpec(task_kwargs=(('episode_steps', 2),))
  schedule = workers.TargetSchedule((0.05, 0.2), warmup_episodes=3,
                                    warmup_velocity=0.1)
  with workers.RolloutWorkers(spec, 0, 2, seed=0,
                              target_schedule=schedule) as pool:
    obs = pool.reset()
    seen = [obs[:, -1]]
    for _ in range(6):
      out = pool.step(np.zeros((2, 8)))
      seen.append(out.obs[:, -1])
  # Episodes j = 0..3 of copies 0 and 1: global 2 j and 2 j + 1.
  starts = np.array(seen)[[0, 2, 4, 6]]
  np.testing.assert_array_equal(
      starts, [[schedule(2 * j), schedule(2 * j + 1)] for j in range(4)])
  np.testing.assert_array_equal(starts, [[0.1, 0.1], [0.1, 0.2],
                                         [0.05, 0.2], [0.05, 0.2]])


def test_workers_refuse_task_kwargs_that_set_the_target():
  spec = workers.EnvSpec(task_kwargs=(('target_velocity', 0.2),))
  with pytest.raises(ValueError, match='target_velocity'):
    workers.RolloutWorkers(spec, 0, 1, seed=0)
  # Without a target schedule the task's own options decide.
  spec = workers.EnvSpec(task_kwargs=(('episode_steps', 2),
                                      ('warmup_episodes', 1),
                                      ('warmup_velocity', 0.12)))
  with workers.RolloutWorkers(spec, 0, 2, seed=0,
                              target_schedule=None) as pool:
    np.testing.assert_array_equal(pool.reset()[:, -1], [0.12, 0.12])
