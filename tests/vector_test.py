"""The vector env steps N copies exactly as N single envs, and fails loudly."""

import numpy as np
import pytest

from snake_suite import suite
from snake_suite.tasks import snake
from snake_suite.wrappers import vector

EPISODE = 6  # control steps per episode: tiny, two episodes in a test.
N = 3
KWARGS = {'episode_steps': EPISODE}


def _actions(steps, n=N, seed=0):
  return np.random.default_rng(seed).uniform(-1.5, 1.5, (steps, n, 8))


def _single_trajectory(seed, actions):
  """One env's (observation, reward, discount, last) per step; the step
  after LAST is its reset (the vector env's auto-reset)."""
  env = suite.load('snake', 'track_velocity',
                   task_kwargs={**KWARGS, 'random': seed})
  observation = env.reset().observation
  rows = []
  for action in actions:
    timestep = env.step(action)
    final = timestep.observation
    if timestep.last():
      observation = env.reset().observation
    else:
      observation = final
    rows.append((dict(observation), dict(final), timestep.reward,
                 timestep.discount, timestep.last()))
  env.close()
  return rows


@pytest.mark.parametrize('mode,nthread', [('batched', 2), ('batched', 1),
                                          ('step', 2), ('step', 1)])
def test_trajectories_equal_single_envs(mode, nthread):
  steps = 2 * EPISODE + 2  # two episodes and an auto-reset.
  actions = _actions(steps)
  seeds = [5, 0, 11]
  venv = vector.make('snake', 'track_velocity', N, task_kwargs=KWARGS,
                     seed=seeds, nthread=nthread, mode=mode)
  batch = venv.reset()
  assert venv.batched == (mode == 'batched')
  assert (batch.step_type == vector.FIRST).all()
  assert list(batch.observation)[:5] == list(snake.OBSERVATION_KEYS)
  batches = [venv.step(a) for a in actions]
  assert venv.batched == (mode == 'batched')
  venv.close()
  for i, seed in enumerate(seeds):
    single = _single_trajectory(seed, actions[:, i])
    for t, (obs, final, reward, discount, last) in enumerate(single):
      b = batches[t]
      assert b.last()[i] == last, (i, t)
      assert b.reward[i] == reward
      assert b.discount[i] == discount
      for k in obs:
        np.testing.assert_array_equal(b.observation[k][i],
                                      np.reshape(obs[k], -1))
        np.testing.assert_array_equal(b.final_observation[k][i],
                                      np.reshape(final[k], -1))
  assert [b.last().all() for b in batches].count(True) == 2
  flat = vector.flatten_observations(batches[0].observation)
  assert flat.shape == (N, 26)


def _task_figures(task):
  return (task.last_power, task.last_velocity, task.last_head_progress,
          task.last_authors_velocity, task.step_count, tuple(task.last_joint_power),
          tuple(task.target_point), task.target_velocity)


def test_batched_step_leaves_the_tasks_as_their_own_step():
  """The tasks' properties after a batched step equal a single env's."""
  actions = _actions(EPISODE + 2, n=2, seed=3)
  venv = vector.make('snake', 'track_velocity', 2, task_kwargs=KWARGS,
                     seed=[1, 2], nthread=2)
  singles = [suite.load('snake', 'track_velocity',
                        task_kwargs={**KWARGS, 'random': s}) for s in (1, 2)]
  venv.reset()
  for env in singles:
    env.reset()
  assert venv.batched
  for t, action in enumerate(actions):
    venv.step(action)
    for i, env in enumerate(singles):
      if env.step(action[i]).last():
        # The vector env has already reset its copy: compare, then reset.
        assert venv.envs[i].task.step_count == 0
        env.reset()
      assert _task_figures(venv.envs[i].task) == _task_figures(env.task), t
  venv.close()
  for env in singles:
    env.close()


class _TrackVelocityWithHook(snake.TrackVelocity):
  def after_step(self, physics, random_state):
    super().after_step(physics, random_state)
    self.seen = True


def test_auto_routes_what_the_core_does_not_step_to_mode_step():
  """A subclass that does not declare STEPS_ON_CORE, or a noisy
  observable: mode 'auto' takes 'step', mode 'batched' is refused."""
  hooked = [snake.make_environment(_TrackVelocityWithHook, random=i,
                                   task_kwargs=KWARGS) for i in range(2)]
  noisy = [suite.load('snake', 'track_velocity',
                      task_kwargs={**KWARGS, 'random': i}) for i in range(2)]
  noisy[1].task.snake.observables.joints_pos.corruptor = lambda x, **_: x
  for envs in (hooked, noisy):
    with pytest.raises(ValueError, match='core cannot step copy'):
      vector.VectorEnv(envs, nthread=2, mode='batched')
    venv = vector.VectorEnv(envs, nthread=2)
    venv.reset()
    assert not venv.batched and venv.mode == 'step'
    venv.step(np.zeros((2, 8)))
    venv.close()
  assert hooked[0].task.seen


def test_int_seed_gives_consecutive_seeds():
  actions = _actions(3, n=2)
  venv = vector.make('snake', 'track_velocity', 2, task_kwargs=KWARGS,
                     seed=7, nthread=2)
  venv.reset()
  batches = [venv.step(a) for a in actions]
  venv.close()
  single = _single_trajectory(8, actions[:, 1])
  assert [b.reward[1] for b in batches] == [row[2] for row in single]


@pytest.mark.parametrize('kwargs,name', [
    ({'num_envs': 0}, 'num_envs'),
    ({'num_envs': True}, 'num_envs'),
    ({'num_envs': 2.0}, 'num_envs'),
    ({'seed': [1, 2, 3]}, 'seed'),
    ({'seed': 'abc'}, 'seed'),
    ({'seed': [1, -2]}, 'seed'),
    ({'nthread': 0}, 'nthread'),
    ({'on_divergence': 'ignore'}, 'on_divergence'),
    ({'mode': 'fast'}, 'mode'),
    ({'task': 'no_such_task'}, 'no_such_task'),
    ({'domain': 'no_such_domain'}, 'no_such_domain'),
    ({'task_kwargs': {'random': 3}}, 'seed'),
    ({'task_kwargs': {'no_such_kwarg': 3}}, 'no_such_kwarg'),
])
def test_bad_arguments_raise_value_error(kwargs, name):
  arguments = {'domain': 'snake', 'task': 'track_velocity', 'num_envs': 2,
               **kwargs}
  with pytest.raises(ValueError, match=name):
    vector.make(**arguments)


def test_bad_actions_raise_and_step_nothing():
  venv = vector.make('snake', 'track_velocity', 2, task_kwargs=KWARGS)
  with pytest.raises(RuntimeError, match='reset'):
    venv.step(np.zeros((2, 8)))
  venv.reset()
  times = [env.physics.time() for env in venv.envs]
  with pytest.raises(ValueError, match='shape'):
    venv.step(np.zeros((3, 8)))
  bad = np.zeros((2, 8))
  bad[1, 3] = np.nan
  with pytest.raises(ValueError, match=r'copies \[1\]'):
    venv.step(bad)
  with pytest.raises(ValueError, match='real numbers'):
    venv.step(np.full((2, 8), 'a'))
  assert [env.physics.time() for env in venv.envs] == times
  venv.close()


@pytest.mark.parametrize('mode', vector.MODES)
def test_divergence_raises_naming_the_copy(mode):
  venv = vector.make('snake', 'track_velocity', 3, task_kwargs=KWARGS,
                     mode=mode)
  venv.reset()
  venv.step(np.zeros((3, 8)))
  venv.envs[1].physics.data.qvel[:] = np.nan
  with pytest.raises(vector.VectorDivergedError, match=r'copies \[1\]') as e:
    venv.step(np.zeros((3, 8)))
  assert e.value.copies == (1,)
  with pytest.raises(RuntimeError, match='reset'):
    venv.step(np.zeros((3, 8)))
  batch = venv.reset()
  assert all(np.isfinite(v).all() for v in batch.observation.values())
  assert venv.step(np.zeros((3, 8))).mid().all()
  venv.close()


@pytest.mark.parametrize('mode', vector.MODES)
def test_divergence_names_the_drawn_parameters(mode):
  venv = vector.make('snake', 'track_velocity', 2,
                     task_kwargs={**KWARGS, 'mass_scale': (0.9, 1.1)},
                     mode=mode)
  venv.reset()
  venv.envs[0].physics.data.qvel[:] = np.nan
  with pytest.raises(vector.VectorDivergedError,
                     match=r'copy 0: .*in an episode with mass_scale=') as e:
    venv.step(np.zeros((2, 8)))
  assert str(e.value).count('in an episode with') == 1
  venv.close()


ROBUST = {'episode_steps': EPISODE, 'floor_friction': (0.8, 1.2),
          'mass_scale': (0.8, 1.2), 'initial_joint_noise': 0.1,
          'damaged_joints': [{'joint': 3, 'mode': 'weak', 'fraction': 0.5,
                              'from_step': 2},
                             {'joint': 5, 'mode': 'locked', 'from_step': 4}]}


@pytest.mark.parametrize('task,kwargs', [
    ('track_velocity', ROBUST), ('track_velocity_torque', KWARGS),
    ('track_velocity', {**KWARGS, 'reward_velocity': 'authors'}),
    ('track_velocity_wheelless', KWARGS)])
def test_batched_step_equals_single_envs(task, kwargs):
  """The other velocity tasks, and draws, a perturbed start and damage
  mid-episode: batched as single."""
  steps = 2 * EPISODE + 1
  actions = _actions(steps, n=2, seed=4)
  venv = vector.make('snake', task, 2, task_kwargs=kwargs, seed=[3, 8])
  venv.reset()
  assert venv.batched
  batches = [venv.step(a) for a in actions]
  venv.close()
  for i, seed in enumerate((3, 8)):
    env = suite.load('snake', task, task_kwargs={**kwargs, 'random': seed})
    env.reset()
    for t, action in enumerate(actions[:, i]):
      timestep = env.step(action)
      np.testing.assert_array_equal(
          batches[t].final_observation['snake/joints_pos'][i],
          timestep.observation['snake/joints_pos'])
      assert batches[t].reward[i] == timestep.reward
      if timestep.last():
        env.reset()
    env.close()


@pytest.mark.parametrize('mode', vector.MODES)
def test_divergence_resets_the_copy(mode):
  venv = vector.make('snake', 'track_velocity', 3, task_kwargs=KWARGS,
                     on_divergence='reset', mode=mode)
  venv.reset()
  venv.step(np.zeros((3, 8)))
  venv.envs[2].physics.data.qvel[:] = np.nan
  batch = venv.step(np.zeros((3, 8)))
  assert batch.diverged.tolist() == [False, False, True]
  assert batch.step_type.tolist() == [vector.MID, vector.MID, vector.LAST]
  assert batch.reward[2] == 0.0 and batch.discount[2] == 0.0
  for obs in (batch.observation, batch.final_observation):
    assert all(np.isfinite(v).all() for v in obs.values())
  # The copy starts over: its observation is a fresh episode's first one.
  fresh = suite.load('snake', 'track_velocity',
                     task_kwargs={**KWARGS, 'random': 2}).reset().observation
  np.testing.assert_array_equal(batch.observation['snake/joints_pos'][2],
                                fresh['snake/joints_pos'])
  assert venv.envs[2].task.step_count == 0
  assert venv.step(np.zeros((3, 8))).mid().all()
  venv.close()


def test_close_releases_the_pool():
  venv = vector.make('snake', 'track_velocity', 2, task_kwargs=KWARGS,
                     nthread=2)
  venv.reset()
  venv.step(np.zeros((2, 8)))
  pool = venv._pool
  venv.close()
  assert venv.closed
  with pytest.raises(RuntimeError):
    pool.submit(int)
  with pytest.raises(RuntimeError, match='closed'):
    venv.step(np.zeros((2, 8)))
  venv.close()  # idempotent.
  with vector.make('snake', 'track_velocity', 1, task_kwargs=KWARGS) as one:
    assert one.nthread == 1 and one._pool is None
    one.reset()
  assert one.closed


def test_benchmark_runs():
  from snake_suite.benchmarks import vector_speed
  result = vector_speed.bench_vector(num_envs=2, steps=3, rounds=1,
                                     threads=(1, 2))
  assert result.sequential_steps_per_s > 0
  assert set(result.vector_steps_per_s) == {
      (m, t) for m in (*vector.MODES, 'rollout') for t in (1, 2)}
  assert all(rate > 0 for rate in result.vector_steps_per_s.values())
  text = result.format()
  assert 'load average' in text and 'nthread=2' in text
  assert 'over bare rollout, 2 thread(s)' in text and '2 threads over 1' in text


def test_the_substep_benchmark_steps_both_ways_alike():
  """`bench substeps`: one mujoco.rollout call per copy-step, given the
  copy's own MjData, state, warm start and ctrl, leaves the copies bit for
  bit where the core's substep loop does; the check sees a difference."""
  from snake_suite.benchmarks import substep_speed
  result = substep_speed.bench_substeps(num_envs=2, steps=4, rounds=1)
  assert result.identical
  assert set(result.steps_per_s) == set(substep_speed._TIMED)
  assert all(rate > 0 for rate in result.steps_per_s.values())
  assert 'bit for bit alike: yes' in result.format()
  envs = [suite.load('snake', 'track_velocity', task_kwargs={'random': i})
          for i in range(2)]
  for env in envs:
    env.reset()
  ctrl = np.zeros((1, 2, 8))
  a, b = (substep_speed._Copies(envs, ctrl, way)
          for way in ('substeps', 'rollout'))
  a.step(0, [0, 1])
  b.step(0, [0, 1])
  assert substep_speed._alike(a, b)
  b.datas[1].qacc_warmstart[0] += 1e-12
  assert not substep_speed._alike(a, b)
