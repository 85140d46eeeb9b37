"""The Gymnasium vector adapter runs N SnakeGymEnv copies exactly."""

import numpy as np
import pytest

gymnasium = pytest.importorskip(
    'gymnasium', reason='gymnasium is an optional extra: pip install '
    'snake-suite[gym]')

from gymnasium.utils.env_checker import data_equivalence  # noqa: E402
from gymnasium.vector import AutoresetMode, SyncVectorEnv  # noqa: E402

from snake_suite.wrappers import gym_env, gym_vector, vector  # noqa: E402

EPISODE = 6  # control steps per episode: two auto-resets in 14 steps.
STEPS = 14
N = 2
KWARGS = {'episode_steps': EPISODE}
# The seed matters: each episode draws its target with the copy's random
# state (the physics itself is deterministic).
RANDOM = {**KWARGS, 'schedule': tuple(np.linspace(0.05, 0.25, 9)),
          'schedule_mode': 'random'}


def _actions(steps=STEPS, n=N, seed=0):
  rng = np.random.default_rng(seed)
  return rng.uniform(-1.5, 1.5, (steps, n, 8)).astype(np.float32)


def _run(envs, seed, actions, options=None):
  """[(reset obs, infos), then (obs, rew, term, trunc, infos) per step]."""
  rows = [envs.reset(seed=seed, options=options)]
  rows += [envs.step(a) for a in actions]
  return rows


def _assert_rows_equal(got, want):
  assert len(got) == len(want)
  for t, (g, w) in enumerate(zip(got, want)):
    assert len(g) == len(w), t
    for a, b in zip(g, w):
      assert data_equivalence(a, b, exact=True), (t, a, b)


SAME, NEXT = AutoresetMode.SAME_STEP, AutoresetMode.NEXT_STEP


@pytest.fixture(scope='module')
def envs():
  envs = gym_vector.SnakeGymVectorEnv(N, task_kwargs=KWARGS, seed=0,
                                      autoreset_mode=SAME)
  yield envs
  envs.close()


def test_spaces_are_the_single_envs_batched(envs):
  single = gym_env.SnakeGymEnv(task_kwargs=KWARGS)
  assert envs.num_envs == N
  assert envs.single_observation_space == single.observation_space
  assert envs.single_action_space == single.action_space
  assert envs.observation_space.shape == (N, 26)
  assert envs.observation_space.dtype == np.float32
  assert envs.action_space.shape == (N, 8)
  np.testing.assert_array_equal(envs.action_space.low, -1.5)
  np.testing.assert_array_equal(envs.action_space.high, 1.5)
  assert envs.metadata['autoreset_mode'] == SAME
  default = gym_vector.SnakeGymVectorEnv(1, task_kwargs=KWARGS)
  # Gymnasium's default mode, and the fast step.
  assert default.metadata['autoreset_mode'] == NEXT
  assert default.vector_env.mode == 'batched'
  default.close()
  obs, infos = envs.reset(seed=0)
  assert envs.observation_space.contains(obs)
  np.testing.assert_array_equal(infos['_target_velocity'], True)
  single.close()


@pytest.mark.parametrize('task_kwargs,options', [
    (KWARGS, None),
    # A schedule: targets change at the auto-reset; a commanded target.
    ({**KWARGS, 'schedule': (0.05, 0.25), 'warmup_episodes': 1,
      'warmup_velocity': 0.1}, None),
    (KWARGS, {'target_velocity': 0.2}),
    (RANDOM, None),
])
def test_equals_sync_vector_env_of_single_gym_envs(task_kwargs, options):
  """Obs, rewards, flags and infos (final_obs, final_info and the masks
  included) equal gymnasium's SyncVectorEnv, SAME_STEP, over SnakeGymEnv."""
  actions = _actions()
  reference = SyncVectorEnv(
      [lambda: gym_env.SnakeGymEnv(task_kwargs=task_kwargs)] * N,
      autoreset_mode=SAME)
  want = _run(reference, 5, actions, options)
  reference.close()
  envs = gym_vector.SnakeGymVectorEnv(N, task_kwargs=task_kwargs,
                                      autoreset_mode=SAME)
  got = _run(envs, 5, actions, options)
  envs.close()
  _assert_rows_equal(got, want)
  # The time limit truncates both copies at steps 6 and 12, never
  # terminates, and the final observation is the LAST one.
  truncations = np.array([row[3] for row in got[1:]])
  ends = np.zeros((STEPS, N), bool)
  ends[[EPISODE - 1, 2 * EPISODE - 1]] = True
  np.testing.assert_array_equal(truncations, ends)
  assert not any(row[2].any() for row in got[1:])
  infos = got[EPISODE][4]
  np.testing.assert_array_equal(infos['_final_obs'], True)
  assert not np.array_equal(infos['final_obs'][0], got[EPISODE][0][0])
  assert '_final_obs' not in got[EPISODE - 1][4]


def test_copies_equal_single_gym_envs_seeded_seed_plus_i(envs):
  actions = _actions(seed=1)
  got = _run(envs, 3, actions)
  for i in range(N):
    env = gym_env.SnakeGymEnv(task_kwargs=KWARGS)
    obs, _ = env.reset(seed=3 + i)
    np.testing.assert_array_equal(got[0][0][i], obs)
    for t, action in enumerate(actions):
      obs, reward, terminated, truncated, _ = env.step(action[i])
      row = got[t + 1]
      assert (row[1][i], row[2][i], row[3][i]) == (
          reward, terminated, truncated)
      if truncated:
        np.testing.assert_array_equal(row[4]['final_obs'][i], obs)
        obs, _ = env.reset()
      np.testing.assert_array_equal(row[0][i], obs)
    env.close()


def _targets(rows):
  """(steps + 1, N): the target of each returned observation."""
  return np.array([row[-1]['target_velocity'] for row in rows])


def test_seeded_resets_repeat_and_seeds_differ():
  envs = gym_vector.SnakeGymVectorEnv(N, task_kwargs=RANDOM, seed=0,
                                      autoreset_mode=SAME)
  actions = _actions(steps=STEPS, seed=2)
  first = _run(envs, 3, actions)
  second = _run(envs, 3, actions)
  _assert_rows_equal(first, second)
  # Seeds [4, 3] (first had 3 + i), actions swapped: the copies swap.
  swapped = _run(envs, [4, 3], actions[:, ::-1])
  for got, want in zip(swapped, first):
    np.testing.assert_array_equal(got[0], want[0][::-1])
  np.testing.assert_array_equal(_targets(swapped), _targets(first)[:, ::-1])
  # Another seed draws other targets (3 episodes per copy here).
  other = _run(envs, 10, actions)
  assert not np.array_equal(_targets(other), _targets(first))
  # An unseeded reset goes on from the current random state.
  obs, _ = envs.reset()
  assert envs.observation_space.contains(obs)
  envs.close()


def test_discount_zero_is_a_termination_with_final_info(envs, monkeypatch):
  """A LAST with discount 0 (a diverged copy, on_divergence='reset')."""
  envs.reset(seed=0)
  venv = envs.vector_env
  real_step = venv.step

  def fake_step(actions):
    batch = real_step(actions)
    discount, diverged = batch.discount.copy(), batch.diverged.copy()
    discount[1], diverged[1] = 0.0, True
    step_type = batch.step_type.copy()
    step_type[1] = vector.LAST
    return batch._replace(step_type=step_type, discount=discount,
                          diverged=diverged)

  monkeypatch.setattr(venv, 'step', fake_step)
  _, rewards, terminations, truncations, infos = envs.step(np.zeros((N, 8)))
  np.testing.assert_array_equal(terminations, [False, True])
  np.testing.assert_array_equal(truncations, [False, False])
  np.testing.assert_array_equal(infos['_final_info'], [False, True])
  np.testing.assert_array_equal(infos['final_info']['_diverged'],
                                [False, True])
  np.testing.assert_array_equal(infos['_velocity'], [True, False])
  assert infos['final_obs'][0] is None


def test_bad_inputs_raise_value_error(envs):
  with pytest.raises(ValueError, match='num_envs'):
    gym_vector.SnakeGymVectorEnv(0)
  with pytest.raises(ValueError, match='random'):
    gym_vector.SnakeGymVectorEnv(N, task_kwargs={'random': 1})
  with pytest.raises(ValueError, match='seed'):
    gym_vector.SnakeGymVectorEnv(N, seed='zero')
  envs.reset(seed=0)
  for seed in (1.5, 'x', [1], [1, None], [1, -2], True):
    with pytest.raises(ValueError, match='seed'):
      envs.reset(seed=seed)
  for options in ({'reset_mask': np.ones(N, bool)}, {'target_velocity': 'a'},
                  {'target_velocity': [0.1, 0.2, 0.3]},
                  {'target_velocity': np.nan}, ['target_velocity']):
    with pytest.raises(ValueError, match='options'):
      envs.reset(options=options)
  for actions in (np.zeros((N + 1, 8)), np.zeros(8), np.full((N, 8), 'a'),
                  np.full((N, 8), np.nan)):
    with pytest.raises(ValueError, match='actions'):
      envs.step(actions)
  # Nothing was stepped: the env still runs.
  assert envs.step(np.zeros((N, 8)))[0].shape == (N, 26)


def test_step_before_reset_and_after_close_raise():
  envs = gym_vector.SnakeGymVectorEnv(1, task_kwargs=KWARGS, seed=0)
  with pytest.raises(RuntimeError, match='reset'):
    envs.step(np.zeros((1, 8)))
  envs.close()
  envs.close()
  assert envs.closed and envs.vector_env.closed
  with pytest.raises(RuntimeError, match='closed'):
    envs.reset()


@pytest.mark.parametrize('mode', ['batched', 'step'])
def test_next_step_equals_sync_vector_env_next_step(mode):
  """NEXT_STEP: the step after an end returns the first observation with
  reward 0, ignoring its action, exactly as SyncVectorEnv over SnakeGymEnv."""
  actions = _actions()
  reference = SyncVectorEnv(
      [lambda: gym_env.SnakeGymEnv(task_kwargs=RANDOM)] * N,
      autoreset_mode=NEXT)
  want = _run(reference, 5, actions)
  reference.close()
  envs = gym_vector.SnakeGymVectorEnv(N, task_kwargs=RANDOM, mode=mode)
  got = _run(envs, 5, actions)
  envs.close()
  _assert_rows_equal(got, want)
  truncations = np.array([row[3] for row in got[1:]])
  assert truncations[EPISODE - 1].all() and not truncations[EPISODE].any()
  assert (got[EPISODE + 1][1] == 0).all()  # the reset step's reward.


def test_next_step_copies_ending_at_different_steps():
  """Copy 1 ends every 4 steps, copy 0 every 6: the steps where only some
  copies reset still equal SyncVectorEnv's."""
  actions = _actions(steps=16, seed=3)
  reference = SyncVectorEnv(
      [lambda: gym_env.SnakeGymEnv(task_kwargs=RANDOM)] * N,
      autoreset_mode=NEXT)
  envs = gym_vector.SnakeGymVectorEnv(N, task_kwargs=RANDOM)
  rows = {}
  for name, venv, tasks in (
      ('want', reference, lambda: [e.unwrapped.dm_env.task
                                   for e in reference.envs]),
      ('got', envs, lambda: envs.get_attr('task'))):
    first = venv.reset(seed=7)
    tasks()[1]._episode_steps = 4
    rows[name] = [first] + [venv.step(a) for a in actions]
    venv.close()
  _assert_rows_equal(rows['got'], rows['want'])
  ends = np.array([row[3] for row in rows['got'][1:]])
  assert ends[3, 1] and not ends[3, 0] and ends[5, 0]


def test_call_get_attr_set_attr_act_on_the_copies(envs):
  assert envs.get_attr('task')[1] is envs.vector_env.envs[1].task
  specs = envs.call('action_spec')
  assert len(specs) == N and specs[0].shape == (8,)
  envs.set_attr('note', ['a', 'b'])
  assert envs.get_attr('note') == ('a', 'b')
  envs.set_attr('note', 'c')
  assert envs.get_attr('note') == ('c', 'c')
  with pytest.raises(ValueError, match='values'):
    envs.set_attr('note', ['a'])


def test_gymnasium_vector_wrappers_accept_it():
  """The stateful observation wrappers need NEXT_STEP; they, the
  per-copy transforms and episode statistics run on it."""
  from gymnasium.wrappers import vector as wrappers
  envs = gym_vector.SnakeGymVectorEnv(N, task_kwargs={'episode_steps': 3})
  envs = wrappers.RecordEpisodeStatistics(envs)
  envs = wrappers.NormalizeObservation(envs)
  envs = wrappers.TransformObservation(
      envs, lambda obs: np.clip(obs, -5, 5), envs.observation_space)
  envs = wrappers.FlattenObservation(envs)
  envs = wrappers.NormalizeReward(envs)
  envs.reset(seed=0)
  episodes = []
  for _ in range(4):
    obs, *_, infos = envs.step(np.zeros((N, 8), np.float32))
    assert obs.shape == (N, 26) and np.isfinite(obs).all()
    # CleanRL's loop reads the statistics this way.
    if '_episode' in infos:
      episodes += [infos['episode']['l'][i]
                   for i in np.flatnonzero(infos['_episode'])]
  assert episodes == [3] * N
  envs.close()


def test_make_vec_builds_it_with_task_kwargs():
  envs = gymnasium.make_vec('SnakeSuite/TrackVelocity-v0', num_envs=N,
                            episode_steps=3, target_velocity=0.2)
  assert isinstance(envs, gym_vector.SnakeGymVectorEnv)
  obs, infos = envs.reset(seed=0)
  np.testing.assert_allclose(obs[:, -1], 0.2)
  envs.close()
  sync = gymnasium.make_vec('SnakeSuite/TrackVelocity-v0', num_envs=N,
                            vectorization_mode='sync', episode_steps=3)
  assert sync.reset(seed=0)[0].shape == (N, 26)
  sync.close()
  with pytest.raises(ValueError, match='wheel_radiuz'):
    gymnasium.make_vec('SnakeSuite/TrackVelocity-v0', num_envs=N,
                       wheel_radiuz=1)
  with pytest.raises(ValueError, match='autoreset_mode'):
    gym_vector.SnakeGymVectorEnv(N, autoreset_mode='Sometimes')
  with pytest.raises(ValueError, match='render_mode'):
    gym_vector.SnakeGymVectorEnv(N, render_mode='rgb_array')
