"""The shipped grid and BO tables load and describe themselves."""

import json
import shutil

import numpy as np
import pytest

from snake_suite.agents import gait
from snake_suite.protocol import evaluation, tables
from snake_suite.protocol.envelope import default_envelope, envelope_power_at
from snake_suite.utils import versions


def test_grid_table_is_the_full_table1_grid():
  grid = tables.load_baseline_table('grid')
  assert len(grid) == 6480
  # Computed before the authors' reading was a column (LATER_COLUMNS).
  assert set(evaluation.RESULT_COLUMNS) - set(evaluation.LATER_COLUMNS) <= (
      set(grid.columns))
  for name, column in gait.PARAMETER_COLUMNS.items():
    np.testing.assert_allclose(sorted(grid[column].unique()),
                               gait.TABLE1_VALUES[name])
  assert (grid.convention == 'authors').all()
  meta = tables.baseline_metadata()
  assert meta['grid']['n_sets'] == 6480
  assert meta['grid']['wall_s_total'] > 0
  assert meta['grid']['invocations'][-1]['load_average_at_end']
  assert meta['grid']['n_diverged'] == int(grid.diverged.sum())
  assert (grid.steps == 1000).all() and (grid.skip == 200).all()


def test_bayesopt_tables_hold_every_evaluation_and_the_best():
  rows = tables.load_baseline_table('bayesopt')
  best = tables.load_baseline_table('bayesopt_best')
  settings = tables.baseline_metadata()['bayesopt']['settings']
  per_study = settings['n_startup'] + settings['n_guided']
  assert rows.groupby('band').size().tolist() == [per_study] * 12
  assert len(best) == 12 and best.band.tolist() == list(range(12))
  assert settings['convention'] == 'authors'
  assert settings['model_sha256'] == tables.baseline_metadata()['grid'][
      'settings']['model_sha256']
  for _, row in best.iterrows():
    assert row.objective_value == rows[rows.study == row.study
                                       ].objective_value.min()
  # The shipped BO averages its objective over 2 selection replicates.
  assert settings['replicates'] == {'k': 2, 'joint_noise_rad': 1e-3,
                                    'first_seed': 1000}
  assert (rows['replicates'] == 2).all()


def test_the_baselines_name_the_versions_they_were_computed_with():
  meta = tables.baseline_metadata()
  assert set(meta['versions']) >= {'python', 'mujoco', 'dm-control', 'numpy',
                                   'torch', 'cpu', 'simd'}
  assert meta['versions']['mujoco'] == '4.0.1'


def test_envelope_of_the_shipped_baselines():
  envelope = default_envelope()
  assert len(envelope) > 5
  v = envelope.velocity_mps.to_numpy()
  assert np.isfinite(envelope_power_at(v[len(v) // 2]))


def test_unknown_table_is_named():
  with pytest.raises(ValueError, match='Unknown baseline table'):
    tables.load_baseline_table('ppo')


def test_export_writes_where_the_package_reads(tmp_path, monkeypatch):
  """`export` ships finished search folders into the folder `shipped`
  reads (it once wrote beside its own module instead)."""
  t = tables
  grid_dir, bo_dir = tmp_path / 'grid', tmp_path / 'bo'
  grid_dir.mkdir()
  bo_dir.mkdir()
  t.load_baseline_table('grid').head(5).to_csv(grid_dir / 'grid_results.csv',
                                               index=False)
  for name in ('bayesopt', 'bayesopt_best'):
    shutil.copyfile(t.shipped(t.TABLES[name]), bo_dir / t.TABLES[name])
  meta = t.baseline_metadata()
  for folder, kind in ((grid_dir, 'grid'), (bo_dir, 'bayesopt')):
    (folder / 'manifest.json').write_text(json.dumps(
        {'kind': kind, 'settings': meta[kind]['settings']}))
    (folder / 'runs.json').write_text(json.dumps(
        meta[kind]['invocations']))
  package = tmp_path / 'package'
  monkeypatch.setattr(t, 'shipped', lambda name: package / name)
  written = t.export(str(grid_dir), str(bo_dir), 'grid cmd', 'bo cmd')
  assert (package / t.METADATA).exists()
  assert len(t.read_table(package / t.TABLES['grid'])) == 5
  assert written['grid']['command'] == 'grid cmd'
  assert written['versions'] == versions.environment()
