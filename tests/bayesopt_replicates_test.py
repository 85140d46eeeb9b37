"""BO whose objective is a mean over replicate episodes (`--replicates K`)."""

import numpy as np
import pytest

from snake_suite.agents import bayesopt, gait_engine

STEPS, SKIP = 60, 10
KW = dict(bands=(4,), n_startup=2, n_guided=0, steps=STEPS, skip=SKIP,
          progress=False)


def test_each_row_is_the_mean_over_the_replicate_episodes(tmp_path):
  table = bayesopt.bayesopt(str(tmp_path), replicate_episodes=2, **KW)
  assert len(table) == 2 and (table['replicates'] == 2).all()
  params = table[['omega', 'y', 'amplitude_deg', 'lambda_deg']]
  # The oracle: the same sets through the replicate evaluation path.
  rows = gait_engine.evaluate_replicates(
      params, bayesopt.objective_replicates(2), steps=STEPS, skip=SKIP)
  column = bayesopt.OBJECTIVES['appv']
  by_set = rows.groupby(['omega', 'y', 'amplitude_deg', 'lambda_deg'],
                        sort=False)
  np.testing.assert_allclose(table[column], by_set[column].mean(),
                             rtol=1e-12)
  np.testing.assert_allclose(table[f'{column}_sd'],
                             by_set[column].std(ddof=1), rtol=1e-12)
  np.testing.assert_allclose(table['power_w'], by_set['power_w'].mean(),
                             rtol=1e-12)
  # The two replicates really differ (else the mean would prove nothing).
  assert (table[f'{column}_sd'] > 0).all()
  assert list(table['seed']) == [bayesopt.objective_replicates(2).seeds[0]] * 2


def test_one_episode_keeps_the_papers_settings():
  args = ((4,), 'authors', 2, 0, 'appv', STEPS, SKIP, 0, None)
  assert 'replicates' not in bayesopt.bayesopt_settings(*args)
  assert bayesopt.bayesopt_settings(*args, k=3)['replicates']['k'] == 3


def test_a_folder_of_k_replicates_refuses_another_k(tmp_path):
  bayesopt.bayesopt(str(tmp_path), replicate_episodes=2, max_rounds=1, **KW)
  with pytest.raises(ValueError, match='replicates'):
    bayesopt.bayesopt(str(tmp_path), **KW)


@pytest.mark.parametrize('k', [0, 1.5, True, -2])
def test_bad_k_is_named(k):
  with pytest.raises(ValueError, match='replicate_episodes'):
    bayesopt.bayesopt('/nonexistent', replicate_episodes=k, **KW)
