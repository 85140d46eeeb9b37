"""The target-tracking tasks (follow_*), the steering gait and its metric."""

import math

import numpy as np
import pytest

from snake_suite import suite
from snake_suite.agents import gait, steering
from snake_suite.tasks import snake, tracking
from snake_suite.visualisation import rendering
from snake_suite.wrappers import vector
from tests.conftest import random_policy

TASKS = [f'follow_{name}' for name in tracking.TRACKS]
LENGTH = 40.0  # m of track in the pure tests.


def _track(name, seed=0):
  return tracking.make_track(name, LENGTH, np.random.RandomState(seed))


def _load(task, **kwargs):
  return suite.load('snake', task, {'random': 0, 'episode_steps': 60,
                                    **kwargs})


# --- Tracks and the target's motion ------------------------------------------

@pytest.mark.parametrize('name', tracking.TRACKS)
def test_tracks_start_at_the_origin_along_x_evenly_sampled(name):
  track = _track(name)
  points = track.points
  np.testing.assert_allclose(points[0], (0.0, 0.0), atol=1e-12)
  # The first 5 m are straight along +x on every track.
  np.testing.assert_allclose(track.point(np.linspace(0, 4.9, 50))[:, 1], 0.0,
                             atol=1e-12)
  steps = np.hypot(*np.diff(points, axis=0).T)
  # A chord across a corner is a little shorter than the spacing.
  assert np.all(steps <= tracking.TRACK_SPACING + 1e-9)
  assert np.median(steps) == pytest.approx(tracking.TRACK_SPACING, rel=1e-6)
  assert track.length >= LENGTH - tracking.TRACK_SPACING
  # Beyond its samples the track goes on straight.
  end, beyond = track.point([track.length, track.length + 1.0])
  assert math.dist(end, beyond) == pytest.approx(1.0)


def test_track_shapes_have_the_authors_parameters():
  wave = _track('wave')
  crest = wave.points[np.argmax(wave.points[:, 1])]
  assert crest[1] == pytest.approx(tracking.WAVE_AMPLITUDE, abs=1e-3)
  assert crest[0] == pytest.approx(
      tracking.WAVE_START + math.pi / 2 / tracking.WAVE_NUMBER, abs=0.05)
  zigzag = _track('zigzag')
  assert zigzag.points[:, 1].min() == pytest.approx(-5.0, abs=0.01)
  legs = np.diff(zigzag.points[zigzag.points[:, 0] > 6.0], axis=0)
  angles = np.degrees(np.abs(np.arctan2(legs[:, 1], legs[:, 0])))
  assert np.median(angles) == pytest.approx(29.2, abs=0.2)
  circle = _track('circle')
  arc = circle.points[circle.points[:, 1] > 0.01]
  np.testing.assert_allclose(np.hypot(*arc.T), tracking.CIRCLE_RADIUS,
                             atol=1e-3)
  assert circle.point(tracking.CIRCLE_RADIUS + 5.0)[1] > 4.0  # anticlockwise.
  corners = _track('random').points
  headings = np.degrees(np.arctan2(*np.diff(corners, axis=0).T[::-1]))
  turns = np.diff(np.unwrap(np.radians(headings)))
  assert np.degrees(np.abs(turns)).max() <= tracking.RANDOM_MAX_TURN_DEG


@pytest.mark.parametrize('name', tracking.TRACKS)
@pytest.mark.parametrize('head_speed', [0.1, 0.45])
def test_target_stays_ahead_of_a_head_moving_along_the_track(name, head_speed):
  """Slower (the target waits at 6 m) or faster (it jumps to 2 m ahead)."""
  track = _track(name)
  dt = snake.CONTROL_TIMESTEP
  head_s, target_s = -0.175, track.first_at_distance(-0.02, (-0.175, 0), 4.0)
  assert math.dist(track.point(target_s), (-0.175, 0)) == pytest.approx(4.0)
  for _ in range(1200):
    head = track.point(head_s)
    new_s = tracking.move_target(track, target_s, head, speed=0.3, dt=dt)
    assert new_s >= target_s
    target_s = new_s
    distance = math.dist(track.point(target_s), head)
    assert distance >= tracking.MIN_DISTANCE - 1e-9
    assert target_s > head_s
    head_s += head_speed * dt
  assert distance < tracking.MAX_DISTANCE + 0.3 * dt + 1e-9


@pytest.mark.parametrize('task', TASKS)
def test_target_stays_ahead_in_the_environment(task):
  env = _load(task)
  policy = steering.fast_steering()
  timestep = env.reset()
  assert env.steps_on_core, env.core_unsupported
  track = env.task.track
  arc = env.task.target_arc_length
  while not timestep.last():
    timestep = env.step(policy(timestep))
    head = env.physics.bind(env.task.snake.head_centre_site).xpos[:2]
    assert env.task.target_arc_length >= arc
    arc = env.task.target_arc_length
    assert track.closest_arc_length(head) < arc
    assert abs(timestep.observation['target_bearing'][0]) < math.pi / 2
    np.testing.assert_allclose(env.task.target_position, track.point(arc))
    np.testing.assert_allclose(
        env.physics.data.mocap_pos[0, :2], env.task.target_position)
  assert arc > 4.0  # it moved.


# --- Observation, reward, seeding -------------------------------------------

def test_observation_appends_bearing_and_distance():
  env = _load('follow_line')
  spec = env.observation_spec()
  assert set(spec) == (set(snake.OBSERVATION_KEYS) | {'heading_error'}
                       | set(tracking.TRACKING_KEYS))
  assert list(spec)[-6:-4] == list(tracking.TRACKING_KEYS)
  assert all(spec[k].shape == (1,) for k in tracking.TRACKING_KEYS)
  timestep = env.reset()
  obs = timestep.observation
  assert snake.flatten_observation(obs).shape == (26,)
  assert obs['target_distance'][0] == pytest.approx(4.0)
  assert obs['target_bearing'][0] == pytest.approx(0.0, abs=1e-9)
  assert obs['target_velocity'][0] == tracking.TARGET_SPEED
  policy = random_policy(env.action_spec())
  for _ in range(20):
    timestep = env.step(policy(timestep))
    obs = timestep.observation
    assert obs['heading_error'][0] == pytest.approx(-obs['target_bearing'][0])
    assert obs['target_distance'][0] == pytest.approx(env.task.last_distance)


def test_reward_is_in_unit_interval_and_peaks_at_the_set_distance():
  distances = np.linspace(0.0, 10.0, 1001)
  rewards = np.array([tracking.tracking_reward(d) for d in distances])
  assert rewards.min() == 0.0 and rewards.max() == 1.0
  assert distances[np.argmax(rewards)] == pytest.approx(tracking.SET_DISTANCE)
  assert tracking.tracking_reward(2.0) == tracking.tracking_reward(6.0) == 0.0
  assert tracking.tracking_reward(3.0) == pytest.approx(0.5)
  assert tracking.authors_tracking_reward(5.0, 4.5) == pytest.approx(0.25)
  env = _load('follow_wave')
  policy = random_policy(env.action_spec())
  timestep = env.reset()
  while not timestep.last():
    timestep = env.step(policy(timestep))
    assert 0.0 <= timestep.reward <= 1.0
    assert timestep.reward == pytest.approx(tracking.tracking_reward(
        env.task.last_distance))


def test_authors_reward_mode_is_the_change_of_closeness():
  env = _load('follow_line', reward_mode='authors')
  assert env.task.reward_mode == 'authors'
  timestep, rewards = env.reset(), []
  policy = steering.fast_steering()
  while not timestep.last():
    timestep = env.step(policy(timestep))
    rewards.append(timestep.reward)
  rewards = np.array(rewards)
  assert np.all(np.isfinite(rewards)) and np.all(np.abs(rewards) <= 1.0)
  assert np.any(rewards < 0) and np.any(rewards > 0)


def _random_tracks(seed, episodes=2):
  env = _load('follow_random', random=seed, episode_steps=2)
  tracks = []
  for _ in range(episodes):
    env.reset()
    tracks.append(env.task.track.points.copy())
  return tracks


def test_follow_random_draws_its_track_from_the_seed():
  first, second = _random_tracks(3)
  again, _ = _random_tracks(3)
  other, _ = _random_tracks(4)
  np.testing.assert_array_equal(first, again)
  assert not np.array_equal(first[:2000], other[:2000])
  assert not np.array_equal(first[:2000], second[:2000])


def test_random_track_survives_a_saved_state():
  """agents.ppo saves plain attributes: the headings rebuild the track."""
  from snake_suite.agents.ppo import workers
  env = _load('follow_random', random=5)
  env.reset()
  for _ in range(3):
    env.step(np.zeros(8))
  state = workers.env_state(env)
  other = _load('follow_random', random=6)
  workers.restore_env_state(other, state)
  a, b = env.step(np.zeros(8)), other.step(np.zeros(8))
  np.testing.assert_array_equal(env.task.target_position,
                                other.task.target_position)
  assert a.reward == b.reward


# --- Bad input ---------------------------------------------------------------

@pytest.mark.parametrize('kwargs,match', [
    ({'track': 'spiral'}, "Unknown track 'spiral'"),
    ({'set_distance': -1.0}, 'set_distance'),
    ({'min_distance': float('nan')}, 'min_distance'),
    ({'max_distance': 'far'}, 'max_distance'),
    ({'min_distance': 5.0}, 'min_distance <= set_distance'),
    ({'min_distance': 4.0, 'max_distance': 4.0}, 'min_distance < max'),
    ({'reward_mode': 'sparse'}, 'reward_mode'),
    ({'head_camera': 'yes'}, 'head_camera'),
    ({'target_velocity': -0.1}, 'target_velocity'),
])
def test_bad_arguments_are_named(kwargs, match):
  with pytest.raises(ValueError, match=match):
    snake.make_environment(tracking.TrackTarget, 0, None, kwargs)


def test_bad_input_to_the_named_tasks_and_functions():
  with pytest.raises(ValueError, match=r"Unknown task_kwargs \['track'\]"):
    suite.load('snake', 'follow_line', {'track': 'wave'})
  with pytest.raises(ValueError, match='set_distance'):
    suite.load('snake', 'follow_zigzag', {'set_distance': 0})
  with pytest.raises(ValueError, match='Unknown track'):
    tracking.make_track('square', 10.0)
  with pytest.raises(ValueError, match='length'):
    tracking.make_track('line', float('inf'))
  with pytest.raises(ValueError, match='random_state'):
    tracking.make_track('random', 10.0)
  with pytest.raises(ValueError, match='at least one'):
    tracking.mean_tracking_error([])
  with pytest.raises(ValueError, match='finite'):
    tracking.mean_tracking_error([4.0, float('nan')])
  with pytest.raises(ValueError, match='distance_gain'):
    steering.SteeringGait(distance_gain=-1.0)
  with pytest.raises(ValueError, match='omega'):
    steering.SteeringGait(omega=9.0)
  with pytest.raises(ValueError, match='heading_error'):
    steering.SteeringGait()(suite.load('snake', 'track_velocity').reset(
        )._replace(observation={}))


def test_registered_with_the_suite():
  for task in TASKS:
    assert ('snake', task) in suite.registered_tasks()
    assert ('snake', task) in suite.registered_tasks('tracking')
    assert ('snake', task) in suite.ALL_TASKS
    assert 'track' not in suite.valid_task_kwargs(snake.SUITE[task])
  rows = {r['task']: r for r in suite.task_table()}
  assert rows['snake/follow_line']['observation_size'] == 29
  assert rows['snake/follow_line']['tags'] == 'tracking'


# --- Head camera ---------------------------------------------------------------

def test_head_camera_without_rendering_is_a_clear_error(monkeypatch):
  monkeypatch.setattr(rendering, 'rendering_problem', lambda: 'no GL here')
  with pytest.raises(tracking.HeadCameraUnavailableError,
                     match='head_camera=True.*no GL here.*head_camera off'):
    _load('follow_line', head_camera=True)
  assert 'head_camera' not in _load('follow_line').observation_spec()


def test_head_camera_sees_the_target():
  problem = rendering.rendering_problem()
  if problem:
    pytest.skip(f'offscreen rendering is unavailable here: {problem}')
  env = _load('follow_line', head_camera=True, episode_steps=3)
  assert env.observation_spec()['head_camera'].shape == (32,)
  row = env.reset().observation['head_camera']
  assert row.shape == (32,) and np.all((0 <= row) & (row <= 1))
  # The red ball, 4 m ahead, is in the middle of the row and darker above.
  assert row[14:18].max() > 0.02 and row[:8].max() < row[14:18].max()
  env.physics.data.mocap_pos[0, :2] = (-50.0, 0.0)  # behind the head.
  env.physics.forward()
  assert env.task._camera_row(env.physics)[14:18].max() < row[14:18].max()


# --- Baseline, metric, vector env, PPO ------------------------------------------

def test_steering_gait_at_a_fixed_clock_is_the_gait_equation():
  env = _load('follow_circle', episode_steps=30)
  ours, theirs = steering.fast_steering(), gait.GaitEquation(*steering.FAST_GAIT)
  timestep = env.reset()
  while not timestep.last():
    action = ours(timestep)
    np.testing.assert_array_equal(action, theirs(timestep))
    timestep = env.step(action)


def test_mean_tracking_error():
  assert tracking.mean_tracking_error([4.0, 5.0, 2.0]) == pytest.approx(1.0)
  assert tracking.mean_tracking_error([3.0], set_distance=2.0) == 1.0


def test_baseline_tracks_the_line_better_than_holding_still():
  kwargs = dict(tracks=['line', 'random'], episode_steps=400, seed=0)
  baseline = steering.evaluate_tracking(
      steering.BASELINE_SPECS['fast steering gait + distance keeping'],
      **kwargs)
  still = steering.evaluate_tracking(steering.BASELINE_SPECS['zero action'],
                                     **kwargs)
  for ours, zero in zip(baseline, still):
    assert np.isfinite(ours['mean_tracking_error'])
    assert ours['steps'] == 400
  assert baseline[0]['mean_tracking_error'] < 0.6 * still[0][
      'mean_tracking_error']
  assert '| line |' in steering.format_table(baseline)


def _tracking_rollout(env, actions, step):
  """Everything a tracking step returns or leaves behind, per step."""
  env.reset()
  rows = []
  for action in actions:
    timestep = step(env, action)
    if timestep.first():
      rows.append(np.zeros(1))
      continue
    task = env.task
    rows.append(np.concatenate(
        [np.ravel(v) for v in timestep.observation.values()]
        + [[timestep.reward, timestep.discount, task.last_distance,
            task.last_velocity, task.last_power], task.target_position,
           env.physics.get_state()]))
  return rows


@pytest.mark.parametrize('task,camera', [('follow_line', False),
                                         ('follow_random', False),
                                         ('follow_circle', False),
                                         ('follow_line', True)])
def test_the_core_steps_a_tracking_task_as_composer_does(task, camera):
  """The moving target, distances, reward and tracking observation added
  on the core copy by copy give composer's own loop bit for bit, over an
  episode end and a drawn random track (and the head camera's row)."""
  from dm_control import composer
  if camera and rendering.rendering_problem():
    pytest.skip('offscreen rendering is unavailable here: '
                f'{rendering.rendering_problem()}')
  kwargs = {'random': 3, 'episode_steps': 20}
  if camera:
    kwargs['head_camera'] = True
  actions = np.random.default_rng(2).uniform(-1.5, 1.5, (45, 8))
  ours_env = suite.load('snake', task, kwargs)
  ours = _tracking_rollout(ours_env, actions, type(ours_env).step)
  assert ours_env.steps_on_core
  stock = _tracking_rollout(suite.load('snake', task, kwargs), actions,
                            composer.Environment.step)
  assert len(ours) == len(stock) == len(actions)
  for t, (a, b) in enumerate(zip(ours, stock)):
    np.testing.assert_array_equal(a, b, err_msg=f'step {t}')


def test_vector_env_steps_a_tracking_task_as_single_envs_do():
  seeds = [0, 7]
  actions = np.random.default_rng(4).uniform(-1.5, 1.5, (7, 2, 8))
  venv = vector.make('snake', 'follow_random', num_envs=2,
                     task_kwargs={'episode_steps': 4}, seed=seeds)
  singles = [suite.load('snake', 'follow_random',
                        {'episode_steps': 4, 'random': s}) for s in seeds]
  try:
    assert venv.batched
    venv.reset()
    for env in singles:
      env.reset()
    for action in actions:
      batch = venv.step(action)
      for i, env in enumerate(singles):
        timestep = env.step(action[i])
        assert batch.reward[i] == timestep.reward
        for key, value in timestep.observation.items():
          np.testing.assert_array_equal(batch.final_observation[key][i],
                                        value)
        if timestep.last():
          env.reset()
      for i, env in enumerate(venv.envs):
        assert env.task.last_distance == singles[i].task.last_distance
  finally:
    venv.close()


def test_vector_env_steps_a_tracking_task():
  venv = vector.make('snake', 'follow_line', num_envs=2,
                     task_kwargs={'episode_steps': 4}, seed=0)
  try:
    batch = venv.reset()
    assert batch.observation['target_distance'].shape == (2, 1)
    for _ in range(6):
      batch = venv.step(np.zeros((2, 8)))
      assert np.all((0 <= batch.reward) & (batch.reward <= 1))
    assert list(venv.observation_spec())[-2:] == list(tracking.TRACKING_KEYS)
  finally:
    venv.close()


def test_ppo_trains_on_follow_random_for_a_tiny_budget():
  from snake_suite.agents import ppo
  config = ppo.PPOConfig(
      domain='snake', task='follow_random', seed=3, num_workers=0,
      envs_per_worker=2, num_steps=16, total_timesteps=32, update_epochs=1,
      num_minibatches=2, episode_steps=20, warmup_episodes=0,
      checkpoint_every=1)
  trainer = ppo.train.Trainer(config)
  # The policy sees the target: the paper's 26 values, bearing, distance.
  assert trainer.observation_keys == snake.OBSERVATION_KEYS + (
      'target_bearing', 'target_distance')
  assert trainer.obs_dim == 28
  trainer.train(progress=False)
  assert trainer.update == 1


def test_an_exported_tracking_policy_reads_the_target(tmp_path):
  """The keys travel with the policy file, so evaluation flattens them."""
  from snake_suite.agents import ppo
  config = ppo.PPOConfig(
      domain='snake', task='follow_line', num_workers=0, envs_per_worker=2,
      num_steps=8, total_timesteps=16, update_epochs=1, num_minibatches=2,
      episode_steps=10, warmup_episodes=0)
  trainer = ppo.train.Trainer(config)
  trainer.train(progress=False)
  path = ppo.checkpoints.export_policy(trainer.state_dict(), tmp_path, {})
  loaded = ppo.load_policy(path)
  assert loaded.observation_keys == trainer.observation_keys
  env = suite.load('snake', 'follow_line', {'random': 0})
  timestep = env.reset()
  moved = dict(timestep.observation, target_bearing=np.array([1.0]))
  action = loaded(timestep)
  assert action.shape == (8,) and np.isfinite(action).all()
  # The bearing is an input: changing it changes the mean action.
  assert not np.array_equal(loaded.mean_action(snake.flatten_observation(
      moved, loaded.observation_keys)), loaded.mean_action(
          snake.flatten_observation(timestep.observation,
                                    loaded.observation_keys)))
