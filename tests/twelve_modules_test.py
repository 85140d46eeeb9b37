"""A 12-module snake (11 joints) runs through every tool end to end."""

import numpy as np
import pandas as pd
import pytest
import torch

from snake_suite import suite
from snake_suite.agents import gait, gait_engine, ppo, search
from snake_suite.agents.ppo import workers
from snake_suite.protocol import evaluation
from snake_suite.visualisation import ppo_figures, recording

TASK_KWARGS = {'n_modules': 12}
JOINTS = 11
STEPS, SKIP = 30, 10
# The mid-grid gait of the authors' Table 1.
PARAMS = dict(zip(gait.PARAMETERS, gait.REFERENCE_GAIT))


def _env(**kwargs):
  return suite.load('snake', 'track_velocity', task_kwargs={
      **TASK_KWARGS, 'episode_steps': STEPS, 'random': 0, **kwargs})


def test_the_environment_has_eleven_joints():
  env = _env()
  assert env.action_spec().shape == (JOINTS,)
  assert env.task.snake.config.n_joints == JOINTS
  assert workers.EnvSpec(task_kwargs=tuple(TASK_KWARGS.items())).dims() == (
      3 * JOINTS + 2, JOINTS)


def test_evaluate_sizes_the_profile_and_matches_the_batched_engine():
  env = _env()
  policy = gait.GaitEquation.for_env(env, **PARAMS)
  result = evaluation.evaluate(policy, steps=STEPS, skip=SKIP,
                               task_kwargs=TASK_KWARGS)
  assert not result.diverged
  assert len(result.power_profile_w) == JOINTS
  assert np.isclose(sum(result.power_profile_w), result.power_w)
  with gait_engine.BatchedEngine(nthread=1, steps=STEPS, skip=SKIP,
                                 task_kwargs=TASK_KWARGS) as engine:
    assert engine.constants.n_joints == JOINTS
    table = engine.evaluate(pd.DataFrame([PARAMS]))
    empty = engine.evaluate(pd.DataFrame({k: [] for k in PARAMS}))
  row = table.iloc[0]
  profile = ppo_figures.profile(row)
  assert profile.shape == (JOINTS,)
  np.testing.assert_allclose(profile, result.power_profile_w, rtol=1e-6)
  np.testing.assert_allclose(row['power_w'], result.power_w, rtol=1e-6)
  # No sets: the same columns as a table with rows, 11 joints' profile.
  assert list(empty.columns) == list(table.columns)
  assert evaluation.table_joints(empty.columns) == JOINTS


def test_record_episode_and_save_rrd(tmp_path):
  env = _env()
  episode = recording.record_episode(
      env, gait.GaitEquation.for_env(env, **PARAMS), steps=STEPS)
  assert episode.joint_angle.shape == (STEPS, JOINTS)
  assert episode.joint_power.shape == (STEPS, JOINTS)
  assert episode.joint_torque.shape == (STEPS, JOINTS)
  path = recording.save_rrd(tmp_path / 'twelve.rrd', episode)
  assert path.is_file() and path.stat().st_size > 0
  contents = recording.read_rrd(path)
  assert contents.temporal


def test_grid_search_sizes_its_tables(tmp_path):
  values = {'omega': [1.0], 'y': [0.2], 'amplitude_deg': [60.0, 100.0],
            'lambda_deg': [120.0]}
  table = search.grid_search(str(tmp_path), values=values, steps=STEPS,
                             skip=SKIP, chunk_size=1, nthread=1,
                             task_kwargs=TASK_KWARGS, progress=False)
  assert len(table) == 2 and not table['diverged'].any()
  assert evaluation.table_joints(table.columns) == JOINTS
  assert list(table.columns) == list(search.chunk_columns(JOINTS))
  profiles = np.stack([ppo_figures.profile(r) for _, r in table.iterrows()])
  assert profiles.shape == (2, JOINTS)
  np.testing.assert_allclose(profiles.sum(1), table['power_w'], rtol=1e-9)


def test_ppo_trains_on_eleven_joints(tmp_path):
  config = ppo.PPOConfig(task_kwargs=TASK_KWARGS, seed=0, num_workers=0,
                         envs_per_worker=2, num_steps=8, total_timesteps=16,
                         update_epochs=1, num_minibatches=1, episode_steps=6,
                         warmup_episodes=1, checkpoint_every=1)
  trainer = ppo.train.run(config, tmp_path, progress=False)
  assert (trainer.obs_dim, trainer.act_dim) == (3 * JOINTS + 2, JOINTS)
  assert trainer.update == 1
  policy = ppo.load_policy(tmp_path / ppo.PRETRAINED_POLICY)
  env = _env(target_velocity=0.1)
  timestep = env.reset()
  action = policy(timestep)
  assert action.shape == (JOINTS,)
  assert np.all(np.abs(action) <= 1.5)
  result = evaluation.evaluate(policy, target_velocity=0.1, steps=STEPS,
                               skip=SKIP, task_kwargs=TASK_KWARGS)
  assert len(result.power_profile_w) == JOINTS
  path = tmp_path / ppo.train.CHECKPOINT
  weights = torch.load(path, weights_only=True)['agent']
  assert weights['actor_logstd'].shape == (1, JOINTS)


@pytest.mark.parametrize('columns', [JOINTS, 8])
def test_profile_reads_every_joint_of_the_row(columns):
  row = pd.Series({**{c: float(j) for j, c in enumerate(
      evaluation.profile_columns(columns), 1)}, 'power_w': 1.0})
  np.testing.assert_array_equal(ppo_figures.profile(row),
                                np.arange(1, columns + 1))
