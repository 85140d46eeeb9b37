"""`reproduce --tasks all`: the other tasks' tables against shipped ones."""

import numpy as np
import pandas as pd
import pytest

from snake_suite.experiments import suite_tasks


def _table(values):
  return pd.DataFrame({'track': ['line', 'wave'], 'error': values,
                       'wall_s': [1.0, 2.0]})


def test_equal_tables_are_reproduced_and_wall_times_ignored():
  ours, shipped = _table([0.2, np.nan]), _table([0.2, np.nan])
  ours['wall_s'] = [9.0, 9.0]
  result = suite_tasks.compare('tracking', ours, shipped)
  assert result['status'] == 'reproduced' and result['max_rel_diff'] == 0.0


def test_a_changed_figure_is_reported_with_its_size():
  result = suite_tasks.compare('tracking', _table([0.2, 0.31]),
                               _table([0.2, 0.30]))
  assert result['status'] == 'differs'
  assert result['max_rel_diff'] == pytest.approx(0.01 / 0.30)
  assert 'largest relative difference 0.033' in suite_tasks.format_comparison(
      [result])
  # A NaN where the reference has a number is a difference too.
  assert suite_tasks.compare('tracking', _table([0.2, np.nan]),
                             _table([0.2, 0.3]))['status'] == 'differs'
  assert suite_tasks.compare('tracking', _table([0.2, 0.3]).iloc[:1],
                             _table([0.2, 0.3]))['status'] == 'differs'


def test_every_stage_has_a_shipped_reference():
  for name in suite_tasks.REFERENCE:
    result = suite_tasks.compare(name, pd.DataFrame({'x': [1.0]}))
    assert result['status'] != 'no reference', name


def test_tracking_stage_runs_every_track(monkeypatch, tmp_path):
  real = suite_tasks.tracking_table
  monkeypatch.setattr(suite_tasks, 'tracking_table',
                      lambda: real(steps=5))
  tables = suite_tasks.run_stages(tmp_path, stages=('tracking',),
                                  log=lambda _: None)
  table = tables['tracking']
  assert set(table['track']) == {'line', 'wave', 'zigzag', 'circle',
                                 'random'}
  assert np.isfinite(table['mean_tracking_error']).all()
  assert (tmp_path / 'tasks' / 'tracking.csv').exists()
  with pytest.raises(ValueError, match='unknown stages'):
    suite_tasks.run_stages(tmp_path, stages=('juggling',))
