"""The comparison with the authors' logs, and the claims table."""

import numpy as np
import pandas as pd
import pytest

from snake_suite.benchmarks import validation
from snake_suite.reporting import claims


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
