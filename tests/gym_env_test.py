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


# --- Registration, rendering, lifetime, env-creator config ------------------

@pytest.mark.parametrize('env_id', sorted(gym_env.ENV_IDS))
def test_every_task_has_an_id_that_passes_check_env(env_id):
  env = gymnasium.make(env_id, episode_steps=5)
  assert env.unwrapped._task_name == gym_env.ENV_IDS[env_id][1]
  env_checker.check_env(env.unwrapped, skip_render_check=True)
  env.close()


def test_ids_cover_the_suite_and_import_by_module_prefix():
  from snake_suite import suite
  assert sorted(gym_env.ENV_IDS.values()) == sorted(suite.ALL_TASKS)
  assert gym_env.env_id('snake', 'follow_line') == 'SnakeSuite/FollowLine-v0'
  env = gymnasium.make(
      'snake_suite.wrappers.gym_env:SnakeSuite/TrackVelocity-v0',
      task_kwargs={'target_velocity': 0.2}, episode_steps=2)
  assert env.reset(seed=0)[1]['target_velocity'] == 0.2
  env.close()


def test_unknown_kwargs_and_render_modes_name_the_valid_ones():
  with pytest.raises(ValueError, match=r"wheel_radiuz.*wheel_radius.*"
                     r"render_mode"):
    gymnasium.make('SnakeSuite/TrackVelocity-v0', wheel_radiuz=1)
  with pytest.raises(ValueError, match=r"\['rgb_array'\]"):
    gym_env.SnakeGymEnv(render_mode='human')
  with pytest.raises(ValueError, match='random'):
    gymnasium.make('SnakeSuite/FollowLine-v0', random=1)


def test_second_close_is_a_no_op():
  env = gymnasium.make('SnakeSuite/TrackVelocity-v0', episode_steps=2)
  env.reset(seed=0)
  env.close()
  env.close()
  raw = gym_env.SnakeGymEnv()
  raw.close()
  raw.close()


def test_env_creator_config_dict_as_rllib_passes_it():
  env = gym_env.SnakeGymEnv({'task_name': 'follow_line', 'episode_steps': 3,
                             'task_kwargs': {'target_velocity': 0.2}})
  assert env.observation_space.shape == (28,)
  assert env.reset(seed=0)[1]['target_velocity'] == 0.2
  env.close()
  with pytest.raises(ValueError, match=r"tsk_name.*task_name"):
    gym_env.SnakeGymEnv({'tsk_name': 'follow_line'})
  with pytest.raises(ValueError, match='valid tasks'):
    gym_env.SnakeGymEnv({'task_name': 'follow_nothing'})
  with pytest.raises(ValueError, match='config dict'):
    gym_env.SnakeGymEnv(['snake'])
  with pytest.raises(ValueError, match='not both'):
    gym_env.SnakeGymEnv({'episode_steps': 3}, episode_steps=4)


def _rendering_or_skip():
  from snake_suite.visualisation import rendering
  problem = rendering.rendering_problem()
  if problem:
    pytest.skip(f'no offscreen rendering here: {problem}')


def test_rgb_array_frames_follow_the_snake():
  _rendering_or_skip()
  env = gymnasium.make('SnakeSuite/TrackVelocity-v0', render_mode='rgb_array',
                       episode_steps=5, width=64, height=48)
  env.reset(seed=0)
  first = env.render()
  assert first.shape == (48, 64, 3) and first.dtype == np.uint8
  # The snake fills the tracking camera's view, not a distant speck: its
  # white modules are a good part of the frame.
  assert (first.min(axis=2) > 200).mean() > 0.01
  env.step(np.full(8, 1.5, np.float32))
  assert not np.array_equal(env.render(), first)
  assert env.metadata['render_fps'] == 20
  env.close()
  assert gym_env.SnakeGymEnv().render() is None  # no render_mode.


def test_record_video_writes_a_file(tmp_path):
  _rendering_or_skip()
  pytest.importorskip('moviepy', reason='RecordVideo writes with moviepy: '
                      'pip install moviepy')
  from gymnasium.wrappers import RecordVideo
  env = RecordVideo(gymnasium.make(
      'SnakeSuite/TrackVelocity-v0', render_mode='rgb_array',
      episode_steps=4, width=64, height=48), str(tmp_path))
  env.reset(seed=0)
  for _ in range(4):
    env.step(env.action_space.sample())
  env.close()
  assert list(tmp_path.glob('*.mp4'))
