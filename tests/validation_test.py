"""The comparison with the authors' logs, and the claims table."""

import numpy as np
import pandas as pd
import pytest

from snake_suite.experiments import claims, validation


def test_authors_logs_are_shipped_with_their_published_figures():
  logs = validation.authors_logs()
  assert sorted(logs.band.unique()) == [0, 3, 4, 8]
  assert (logs.groupby('band').size() == 110).all()
  fastest = logs.groupby('band').velocity.max()
  assert fastest[0] == pytest.approx(0.0404, abs=1e-4)
  assert fastest[4] == pytest.approx(0.1952, abs=1e-4)


def test_band_figures_by_hand():
  figures = validation.band_figures([0.1, 0.09, 0.05, np.nan], [10, 18, 1, 3])
  assert figures['v_max_mps'] == 0.1
  assert figures['n_fast'] == 2  # 0.1 and 0.09 are within 80 % of 0.1.
  assert figures['p_per_v_fast'] == pytest.approx(np.median([100, 200]))


def test_compare_scales_the_logged_power_and_flags_the_goal():
  theirs = pd.DataFrame({'band': [4, 4], 'total_power_sec': [10.0, 1.0],
                         'velocity': [0.2, 0.01]})
  same = pd.DataFrame({'band': [4, 4], 'head_progress_mps': [0.2, 0.01],
                       'power_w': [36.0, 3.6]})
  row = validation.compare(same, theirs).iloc[0]
  assert row.authors_p_per_v == pytest.approx(180.0)  # 10 x 3.6 / 0.2
  assert row.v_max_ratio == pytest.approx(1.0) and row.within_goal
  faster = same.assign(head_progress_mps=[0.3, 0.01])
  assert not validation.compare(faster, theirs).iloc[0].within_goal
  assert '| 1-1.25 |' in validation.format_table(
      validation.compare(same, theirs))


def test_linear_fit_and_gait_type_measures():
  v = np.linspace(0.02, 0.25, 20)
  slope, intercept, r2 = claims.linear_fit(v, 400 * v + 3)
  assert slope == pytest.approx(400) and intercept == pytest.approx(3)
  assert r2 == pytest.approx(1.0)
  assert claims.linear_fit(v, np.cos(40 * v))[2] < 0.5


def test_bo_against_grid_compares_within_each_band():
  grid = pd.DataFrame({'omega': [1.25, 1.25, 0.25], 'velocity_mps': 0.1,
                       'diverged': False, 'appv_j_per_m': [500.0, 400, 90]})
  bo = pd.DataFrame({'band': [4, 4, 0], 'velocity_mps': 0.1,
                     'diverged': False, 'appv_j_per_m': [380.0, 600, 100]})
  table = claims.bo_against_grid(grid, bo).set_index('band')
  assert table.loc[4, 'bo_over_grid'] == pytest.approx(380 / 400)
  assert table.loc[0, 'bo_over_grid'] == pytest.approx(100 / 90)


def test_shipped_comparison_is_the_readme_table():
  table = validation.shipped_comparison()
  assert table.band.tolist() == [0, 3, 4, 8]
  assert np.isfinite(table[['v_max_ratio', 'p_per_v_ratio']]).all().all()
  row = table.set_index('band').loc[4]
  assert row.authors_v_max_mps == pytest.approx(0.1952, abs=1e-4)


def test_shipped_band_run_is_read_in_their_reading():
  """The shipped run maximised and is compared in the authors' reading
  (an older run in fresh head progress would read 1 / 0.75 faster)."""
  ours = validation._shipped(validation.OURS_FILE)
  assert validation._velocity_column(ours) == 'authors_velocity_mps'
  assert set(ours['objective']) == {'authors_velocity'}


def test_initial_sets_are_their_seeded_draws():
  """bayes_opt >= 1.0: per point, one uniform draw per key, keys sorted
  (alpha_deg, lambda_deg, w_para, y_para), from RandomState(1)."""
  from snake_suite.experiments import validation
  rng = np.random.RandomState(1)
  first = [rng.uniform(40, 130), rng.uniform(40, 190), rng.uniform(1.0, 1.25),
           rng.uniform(0.1, 0.5)]
  sets = validation.initial_sets(4)
  assert len(sets) == 10 and list(sets['evaluation']) == list(range(10))
  row = sets.iloc[0]
  assert [row['amplitude_deg'], row['lambda_deg'], row['omega'],
          row['y']] == first
  assert sets['omega'].between(1.0, 1.25).all()
  old = validation.initial_sets(4, order='bayes_opt_0.6')
  assert not np.allclose(old['omega'], sets['omega'])
  with pytest.raises(ValueError, match='order must be one of'):
    validation.initial_sets(4, order='reversed')


def test_per_set_validation_pairs_each_set_with_its_log_row(tmp_path):
  from snake_suite.experiments import validation
  from snake_suite.protocol import replicates
  sets, bands = validation.per_set(
      bands=(4,), replicate_set=replicates.Replicates(k=2), steps=60,
      skip=10, out_dir=tmp_path, progress=False)
  assert len(sets) == 10 and (sets['replicates'] == 2).all()
  logs = validation.authors_logs()
  logged = logs[(logs['band'] == 4) & (logs['evaluation'] < 10)]
  np.testing.assert_array_equal(sets['v_log_mps'], logged['velocity'])
  assert np.isfinite(sets['v_ratio']).all()
  assert list(bands['band']) == [4] and -1 <= bands['spearman_v'][0] <= 1
