"""`reproduce --tasks all`: the other tasks' tables, on replicates, against
the shipped ones."""

import json

import numpy as np
import pandas as pd
import pytest

from snake_suite.experiments import suite_tasks
from snake_suite.protocol import replicates, tables
from snake_suite.utils import versions

SAME = versions.environment()
OTHER = {**SAME, 'mujoco': '0.0.0'}


def _table(values, low=None, high=None):
  table = pd.DataFrame({'track': ['line', 'wave'], 'error': values,
                        'wall_s': [1.0, 2.0]})
  if low is not None:
    table['error_ci_low'], table['error_ci_high'] = low, high
  return table


def test_under_the_same_versions_a_table_must_be_bit_exact():
  ours, shipped = _table([0.2, np.nan]), _table([0.2, np.nan])
  ours['wall_s'] = [9.0, 9.0]  # wall times are not figures.
  result = suite_tasks.compare('tracking', ours, shipped, recorded=SAME)
  assert result['status'] == 'reproduced' and result['max_rel_diff'] == 0.0
  result = suite_tasks.compare('tracking', _table([0.2, 0.30000001]),
                               _table([0.2, 0.3]), recorded=SAME)
  assert result['status'] == 'differs'
  assert result['max_rel_diff'] == pytest.approx(1e-8 / 0.3)
  assert 'largest relative difference 3.3e-08' in (
      suite_tasks.format_comparison([result]))
  # A NaN where the reference has a number, or a missing row, differs.
  assert suite_tasks.compare('tracking', _table([0.2, np.nan]),
                             _table([0.2, 0.3]), recorded=SAME)[
                                 'status'] == 'differs'
  assert suite_tasks.compare('tracking', _table([0.2, 0.3]).iloc[:1],
                             _table([0.2, 0.3]), recorded=SAME)[
                                 'status'] == 'differs'


@pytest.mark.parametrize('recorded', [OTHER, None], ids=['other', 'unknown'])
def test_elsewhere_each_mean_must_lie_within_the_shipped_interval(recorded):
  shipped = _table([0.2, 0.3], low=[0.18, 0.25], high=[0.22, 0.35])
  inside = _table([0.21, 0.26])
  result = suite_tasks.compare('tracking', inside, shipped, recorded=recorded)
  assert result['status'] == 'reproduced within CI'
  assert result['versions'] == versions.compare(recorded)[0]
  outside = _table([0.21, 0.36])
  result = suite_tasks.compare('tracking', outside, shipped,
                               recorded=recorded)
  assert result['status'] == 'differs' and result['outside'] == ['error']
  assert 'outside the shipped interval: error' in (
      suite_tasks.format_comparison([result]))


def test_every_stage_has_a_shipped_reference_with_intervals_and_versions():
  meta = json.loads(tables.shipped(suite_tasks.METADATA).read_text())
  assert set(meta['versions']) >= {'mujoco', 'dm-control', 'numpy',
                                   'torch', 'python', 'cpu'}
  assert replicates.Replicates(**meta['replicates']) == suite_tasks.REPLICATES
  for name, file in suite_tasks.REFERENCE.items():
    table = tables.read_shipped_table(file, required=(), kind='reference')
    assert suite_tasks.compare(name, pd.DataFrame({'x': [1.0]}))[
        'status'] == 'differs', name
    intervals = [c for c in table if c.endswith('_ci_low')]
    assert intervals, f'{file} carries no intervals'
    for low in intervals:
      mean, high = low[:-len('_ci_low')], low[:-len('_low')] + '_high'
      if mean in table:
        ok = table[[low, mean, high]].dropna().to_numpy(float)
        assert (ok[:, 0] <= ok[:, 1] + 1e-12).all(), (file, mean)
        assert (ok[:, 1] <= ok[:, 2] + 1e-12).all(), (file, mean)


def test_tracking_stage_runs_every_track_on_replicates(monkeypatch, tmp_path):
  real = suite_tasks.tracking_table
  monkeypatch.setattr(suite_tasks, 'tracking_table',
                      lambda report: real(steps=5, report=report))
  two = replicates.Replicates(k=2)
  tables_ = suite_tasks.run_stages(tmp_path, stages=('tracking',),
                                   log=lambda _: None, report=two)
  table = tables_['tracking']
  assert set(table['track']) == {'line', 'wave', 'zigzag', 'circle',
                                 'random'}
  assert (table['replicates'] == 2).all()
  assert np.isfinite(table['mean_tracking_error']).all()
  runs = pd.read_csv(tmp_path / 'tasks' / 'tracking_replicates.csv')
  assert sorted(set(runs['seed'])) == [0, 1]
  assert len(runs) == 2 * len(table)
  assert (tmp_path / 'tasks' / 'tracking.csv').exists()
  with pytest.raises(ValueError, match='unknown stages'):
    suite_tasks.run_stages(tmp_path, stages=('juggling',))


def test_the_wheelless_grid_is_chosen_on_replicate_means():
  from snake_suite.experiments import slithering
  runs = slithering.gait_grid('tiny', report=replicates.Replicates(k=2))
  assert len(runs) == 2 * 2 and sorted(set(runs['seed'])) == [0, 1]
  table = slithering.grid_table(runs, bins=2)
  means = runs.groupby('lambda_deg')['power_w'].mean()
  for _, row in table.iterrows():
    assert row['wheelless_power_w'] == pytest.approx(
        means[row['lambda_deg']])
    assert (row['wheelless_power_w_ci_low'] <= row['wheelless_power_w']
            <= row['wheelless_power_w_ci_high'])


def test_a_summary_prints_each_figure_with_its_interval():
  runs = pd.DataFrame({'track': ['line'] * 3, 'controller': ['a'] * 3,
                       'steps': [5] * 3, 'seed': [0, 1, 2],
                       'mean_tracking_error': [0.1, 0.2, 0.15],
                       'mean_power': [1.0, 2.0, np.nan]})
  table = replicates.summarise_table(runs, ('track', 'controller', 'steps'),
                                     ('mean_tracking_error', 'mean_power'))
  text = suite_tasks.format_summary('tracking', table)
  assert text.splitlines()[0] == (
      '| controller | track | mean_tracking_error | mean_power |')
  row = table.iloc[0]
  assert (f"| a | line | 0.15 [{row['mean_tracking_error_ci_low']:.4g}, "
          f"{row['mean_tracking_error_ci_high']:.4g}] |") in text


def test_the_wheelless_table_sits_beside_the_replicated_envelope():
  """The wheeled column is the shipped replicated envelope interpolated at
  the wheel-less gaits' speeds (not its candidates, which are no envelope)."""
  from snake_suite.protocol import envelope
  table = tables.read_shipped_table(suite_tasks.REFERENCE['wheelless_grid'],
                                    required=(), kind='reference')
  expected = envelope.envelope_power_at(
      table['velocity_mps'].to_numpy(float), suite_tasks.wheeled_envelope())
  np.testing.assert_array_equal(table['wheeled_power_w'].to_numpy(float),
                                expected)
