"""Grid search and BO: resumable, reproducible, executor-independent."""

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pandas as pd
import pytest

from snake_suite import cli
from snake_suite.agents import bayesopt, gait, search
from snake_suite.protocol import evaluation, tables

STEPS, SKIP = 24, 4
TINY = {'omega': (1.0, 2.5), 'y': (0.2,), 'amplitude_deg': (60.0, 120.0),
        'lambda_deg': (50.0, 90.0)}  # 8 sets.
TINY_KW = dict(values=TINY, steps=STEPS, skip=SKIP, chunk_size=3,
               progress=False)


def _file_bytes(path):
  with open(path, 'rb') as f:
    return f.read()


@pytest.fixture(scope='module')
def uninterrupted(tmp_path_factory):
  out = str(tmp_path_factory.mktemp('grid_full'))
  table = search.grid_search(out, **TINY_KW)
  return out, table


def test_table1_grid_is_the_authors():
  grid = search.parameter_grid()
  assert len(grid) == 6480
  columns = list(gait.PARAMETER_COLUMNS.values())
  assert not grid.duplicated(columns).any()
  assert grid.omega.is_monotonic_increasing  # omega varies slowest.
  assert grid.lambda_deg.max() == 180 and grid.amplitude_deg.max() == 120
  np.testing.assert_array_equal(grid.grid_index, np.arange(6480))


def test_grid_search_writes_every_set(uninterrupted):
  out, table = uninterrupted
  assert len(table) == 8 and table.grid_index.tolist() == list(range(8))
  assert not table.diverged.any() and (table.velocity_mps > 0).all()
  assert sorted(os.listdir(os.path.join(out, 'chunks'))) == [
      'chunk_00000.csv', 'chunk_00001.csv', 'chunk_00002.csv']
  pd.testing.assert_frame_equal(
      tables.read_table(os.path.join(out, search.GRID_TABLE)), table)


def test_resumed_grid_equals_uninterrupted(uninterrupted, tmp_path):
  out_full, _ = uninterrupted
  out = str(tmp_path / 'grid')
  assert search.grid_search(out, max_chunks=1, **TINY_KW) is None  # "killed"
  first = os.path.join(out, 'chunks', 'chunk_00000.csv')
  stamp = os.stat(first).st_mtime_ns
  # A write torn by the kill leaves only a temporary file: never read.
  torn = os.path.join(out, 'chunks', '.chunk_00001.csv.x.tmp')
  with open(torn, 'w') as f:
    f.write('grid_index,velo')
  table = search.grid_search(out, **TINY_KW)
  assert not os.path.exists(torn)
  assert os.stat(first).st_mtime_ns == stamp  # not recomputed.
  assert [r['chunks_computed'] for r in search.read_run_log(out)] == [1, 2]
  assert _file_bytes(os.path.join(out, search.GRID_TABLE)) == _file_bytes(
      os.path.join(out_full, search.GRID_TABLE))
  assert len(table) == 8
  search.grid_search(out, **TINY_KW)  # finished: computes nothing.
  assert search.read_run_log(out)[-1]['chunks_computed'] == 0


def test_grid_survives_sigkill(tmp_path):
  values = {**TINY, 'omega': (1.0, 1.5, 2.5)}  # 12 sets, one per chunk.
  kwargs = dict(values=values, steps=400, skip=SKIP, chunk_size=1,
                progress=False)
  out = str(tmp_path / 'killed')
  command = [sys.executable, '-m', 'snake_suite.cli', 'grid-search', '--out',
             out, '--omega', '1,1.5,2.5', '--y', '0.2', '--amplitude',
             '60,120', '--lambda', '50,90', '--steps', '400', '--skip',
             str(SKIP), '--chunk-size', '1', '--threads', '1',
             '--no-progress']
  process = subprocess.Popen(command, stdout=subprocess.DEVNULL,
                             stderr=subprocess.DEVNULL)
  first = os.path.join(out, 'chunks', 'chunk_00000.csv')
  deadline = time.monotonic() + 60
  while not os.path.exists(first) and time.monotonic() < deadline:
    time.sleep(0.002)
  process.send_signal(signal.SIGKILL)
  process.wait()
  finished = len(os.listdir(os.path.join(out, 'chunks')))
  assert 1 <= finished < 12  # killed mid-run.
  resumed = search.grid_search(out, **kwargs)
  reference = search.grid_search(str(tmp_path / 'whole'), **kwargs)
  pd.testing.assert_frame_equal(resumed, reference)


def test_grid_refuses_other_settings(uninterrupted):
  out, _ = uninterrupted
  with pytest.raises(ValueError, match='steps: 24 there, 30 now'):
    search.grid_search(out, **{**TINY_KW, 'steps': 30})
  code = cli.main(['grid-search', '--out', out, '--steps', '30',
                   '--no-progress'])
  assert code == 2


def test_grid_refuses_a_foreign_folder(tmp_path):
  (tmp_path / 'notes.txt').write_text('mine')
  with pytest.raises(ValueError, match='not empty'):
    search.grid_search(str(tmp_path), **TINY_KW)


def test_grid_cli(tmp_path, capsys):
  out = str(tmp_path / 'cli')
  code = cli.main(['grid-search', '--out', out, '--omega', '1.5', '--y',
                   '0.3', '--amplitude', '70,80', '--lambda', '60',
                   '--steps', '12', '--skip', '2', '--no-progress'])
  assert code == 0
  assert '2 sets (0 diverged)' in capsys.readouterr().out
  with open(os.path.join(out, search.MANIFEST)) as f:
    settings = json.load(f)['settings']
  assert settings['values']['amplitude_deg'] == [70.0, 80.0]
  assert len(settings['model_sha256']) == 64


def test_ray_executor_matches_local(uninterrupted, tmp_path):
  pytest.importorskip('ray', reason='Ray is optional: pip install '
                                    "'snake-suite[ray]' to test its executor")
  out_full, _ = uninterrupted
  out = str(tmp_path / 'ray')
  search.grid_search(out, executor='ray', nthread=2, **TINY_KW)
  assert _file_bytes(os.path.join(out, search.GRID_TABLE)) == _file_bytes(
      os.path.join(out_full, search.GRID_TABLE))


# --- Bayesian optimisation ---------------------------------------------------

BO_KW = dict(bands=(4, 8), n_startup=3, n_guided=2, steps=STEPS,
             skip=SKIP, progress=False)


@pytest.fixture(scope='module')
def bo_uninterrupted(tmp_path_factory):
  out = str(tmp_path_factory.mktemp('bo_full'))
  return out, bayesopt.bayesopt(out, **BO_KW)


def test_bayesopt_records_every_evaluation(bo_uninterrupted):
  _, table = bo_uninterrupted
  assert len(table) == 2 * 5
  assert table.groupby('study').size().tolist() == [5, 5]
  assert table.phase.tolist().count('startup') == 6
  assert set(table.columns) >= set(evaluation.RESULT_COLUMNS)
  for band, rows in table.groupby('band'):
    for name, (lo, hi) in bayesopt.band_bounds(band, 'authors').items():
      assert rows[gait.PARAMETER_COLUMNS[name]].between(lo, hi).all(), name
  assert table.omega[table.band == 4].between(1.0, 1.25).all()
  moving = table.velocity_mps >= bayesopt.MIN_PROGRESS_MPS
  np.testing.assert_allclose(table.objective_value[moving],
                             table.appv_j_per_m[moving])
  best = bayesopt.best_per_study(table)
  assert best.band.tolist() == [4, 8]
  for _, row in best.iterrows():
    assert row.objective_value == table[
        table.study == row.study].objective_value.min()


def test_bayesopt_resumes_killed_run_identically(bo_uninterrupted, tmp_path,
                                                  monkeypatch):
  out_full, full = bo_uninterrupted
  out = str(tmp_path / 'bo')
  assert bayesopt.bayesopt(out, max_rounds=2, **BO_KW) is None
  calls = []

  def killed_mid_round(runner, params):
    calls.append(len(params))
    raise KeyboardInterrupt  # trials were asked, never told.

  original = search.run_batch
  monkeypatch.setattr(search, 'run_batch', killed_mid_round)
  with pytest.raises(KeyboardInterrupt):
    bayesopt.bayesopt(out, **BO_KW)
  monkeypatch.setattr(search, 'run_batch', original)
  assert calls == [2]
  resumed = bayesopt.bayesopt(out, **BO_KW)
  pd.testing.assert_frame_equal(resumed, full)
  assert _file_bytes(os.path.join(out, bayesopt.RESULTS_TABLE)) == (
      _file_bytes(os.path.join(out_full, bayesopt.RESULTS_TABLE)))


def test_bayesopt_seed_changes_the_search(bo_uninterrupted, tmp_path):
  _, full = bo_uninterrupted
  other = bayesopt.bayesopt(str(tmp_path), seed=1,
                            **{**BO_KW, 'n_guided': 0})
  assert not np.allclose(other.y, full[full.phase == 'startup'].y)
  with pytest.raises(ValueError, match='seed: 1 there, 0 now'):
    bayesopt.bayesopt(str(tmp_path), seed=0, **{**BO_KW, 'n_guided': 0})


def test_objective_penalises_gaits_that_do_not_progress():
  row = {'appv_j_per_m': 40.0, 'velocity_mps': 0.1, 'diverged': False}
  assert bayesopt.objective_value(row, 'appv') == 40.0
  assert bayesopt.objective_value({**row, 'velocity_mps': 0.001},
                                  'appv') == bayesopt.PENALTY['appv']
  assert bayesopt.objective_value({**row, 'appv_j_per_m': np.inf},
                                  'appv') == bayesopt.PENALTY['appv']
  assert bayesopt.objective_value({**row, 'diverged': True,
                                   'velocity_mps': np.nan},
                                  'appv') == bayesopt.PENALTY['appv']
  with pytest.raises(ValueError, match='objective'):
    bayesopt.bayesopt('/nonexistent', objective='speed')
  with pytest.raises(ValueError, match='omega band'):
    bayesopt.bayesopt('/nonexistent', bands=(12,))
  with pytest.raises(ValueError, match='repeat'):
    bayesopt.bayesopt('/nonexistent', bands=(3, 3))


def test_velocity_objective_is_the_authors_maximised_head_progress(tmp_path):
  row = {'head_progress_mps': 0.12, 'velocity_mps': 0.1, 'diverged': False}
  assert bayesopt.objective_value(row, 'velocity') == 0.12
  assert bayesopt.objective_value({**row, 'diverged': True}, 'velocity') == 0
  assert bayesopt.study_value(0.12, 'velocity') == -0.12
  table = bayesopt.bayesopt(str(tmp_path), **{**BO_KW, 'bands': (4,),
                                              'objective': 'velocity'})
  best = bayesopt.best_per_study(table)
  assert best.objective_value.iloc[0] == table.head_progress_mps.max()
