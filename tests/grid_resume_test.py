"""Grid resume trusts only chunks that check out; corrupt JSON is named.

A chunk file is written atomically, so a bad one was damaged later (a full
disk, a partial copy). Each case damages one chunk of a finished run's
copy, resumes, and expects a warning naming the file, that chunk alone
recomputed, and the grid's table equal, byte for byte, to the run's.
"""

import os
import shutil
import warnings

import numpy as np
import pytest

from snake_suite.agents import search
from snake_suite.protocol import evaluation, tables

TINY = {'omega': (1.0, 2.5), 'y': (0.2,), 'amplitude_deg': (60.0, 120.0),
        'lambda_deg': (50.0, 90.0)}  # 8 sets: chunks of 3, 3 and 2.
KW = dict(values=TINY, steps=60, skip=10, chunk_size=3, progress=False)
DAMAGED = 1  # the chunk each case damages.


@pytest.fixture(scope='module')
def finished(tmp_path_factory):
  out = tmp_path_factory.mktemp('grid') / 'run'
  search.grid_search(str(out), **KW)
  return out


def _chunk(out, index=DAMAGED):
  return out / search.CHUNK_FOLDER / f'chunk_{index:05d}.csv'


def _truncated(path):
  data = path.read_bytes()
  last = data.rstrip(b'\n').rsplit(b'\n', 1)[1]
  path.write_bytes(data[:len(data) - len(last) // 2])  # a short last row.


def _last_row_lost(path):
  lines = path.read_bytes().splitlines(keepends=True)
  path.write_bytes(b''.join(lines[:-1]))  # whole lines: parses cleanly.


def _garbage(path):
  path.write_bytes(np.random.default_rng(0).bytes(path.stat().st_size))


def _empty(path):
  path.write_bytes(b'')


def _nan_power(path):
  table = tables.read_table(path)
  assert not table.diverged.any()
  table.loc[1, 'power_w'] = np.nan
  tables.write_table(table, path)


def _text_in_velocity(path):
  table = tables.read_table(path)
  table['velocity_mps'] = table['velocity_mps'].astype(object)
  table.loc[0, 'velocity_mps'] = 'x'
  tables.write_table(table, path)


def _diverged_garbled(path):
  table = tables.read_table(path)
  table['diverged'] = table['diverged'].astype(object)
  table.loc[2, 'diverged'] = 'maybe'
  tables.write_table(table, path)


def _column_lost(path):
  tables.write_table(tables.read_table(path).drop(columns='cot'),
                     path)


def _other_chunk(path):
  shutil.copy(_chunk(path.parent.parent, 0), path)  # same shape, wrong sets.


DAMAGES = {  # damage -> what the warning must say.
    'truncated': (_truncated, r'the row of grid_index 5 is cut short'),
    'last_row_lost': (_last_row_lost, r'2 rows, expected 3'),
    'garbage': (_garbage, r'unreadable \(|not a chunk table \('),
    'empty': (_empty, r'unreadable \(EmptyDataError'),
    'nan_power': (_nan_power, r'power_w is nan in the non-diverged row of '
                              r'grid_index 4'),
    'text_in_velocity': (_text_in_velocity, r'velocity_mps is x'),
    'diverged_garbled': (_diverged_garbled, r'diverged is not True or '
                                            r'False in every row'),
    'column_lost': (_column_lost, r"columns missing: \['cot'\]"),
    'other_chunk': (_other_chunk, r"another chunk's grid_index"),
}


@pytest.mark.parametrize('damage', DAMAGES)
def test_damaged_chunk_is_recomputed(finished, tmp_path, damage):
  out = tmp_path / 'run'
  shutil.copytree(finished, out)
  os.remove(out / search.GRID_TABLE)
  damaged = _chunk(out)
  spoil, reason = DAMAGES[damage]
  spoil(damaged)
  kept = {i: _chunk(out, i).stat().st_mtime_ns for i in (0, 2)}
  with pytest.warns(UserWarning, match=rf'chunk_0000{DAMAGED}\.csv: '
                                       rf'.*({reason}).*; recomputing it') as w:
    table = search.grid_search(str(out), **KW)
  assert len(w) == 1
  assert {i: _chunk(out, i).stat().st_mtime_ns for i in (0, 2)} == kept
  assert search.read_run_log(out)[-1]['chunks_computed'] == 1
  assert damaged.read_bytes() == _chunk(finished).read_bytes()
  assert (out / search.GRID_TABLE).read_bytes() == (
      finished / search.GRID_TABLE).read_bytes()
  assert len(table) == 8 and np.isfinite(table.power_w).all()


def test_damaged_chunk_is_dropped_even_when_not_recomputed(finished,
                                                           tmp_path):
  """A run stopped before recomputing it must not report the grid done."""
  out = tmp_path / 'run'
  shutil.copytree(finished, out)
  os.remove(out / search.GRID_TABLE)
  os.remove(_chunk(out, 0))
  _truncated(_chunk(out))
  with pytest.warns(UserWarning, match='chunk_00001'):
    assert search.grid_search(str(out), max_chunks=1, **KW) is None
  assert _chunk(out, 0).exists() and not _chunk(out).exists()
  with warnings.catch_warnings():
    warnings.simplefilter('error')  # a missing chunk is no damage.
    search.grid_search(str(out), **KW)
  assert (out / search.GRID_TABLE).read_bytes() == (
      finished / search.GRID_TABLE).read_bytes()


def test_sound_chunks_are_kept_silently(finished, tmp_path):
  """Diverged rows' NaN figures are results, not damage."""
  out = tmp_path / 'run'
  shutil.copytree(finished, out)
  table = tables.read_table(_chunk(out))
  metrics = list(evaluation.metric_columns(evaluation.table_joints(
      table.columns)))
  table.loc[0, metrics] = np.nan
  table.loc[0, 'diverged'] = True
  tables.write_table(table, _chunk(out))
  with warnings.catch_warnings():
    warnings.simplefilter('error')
    result = search.grid_search(str(out), **KW)
  assert search.read_run_log(out)[-1]['chunks_computed'] == 0
  assert result.diverged.sum() == 1


@pytest.mark.parametrize('name', [search.MANIFEST, search.RUN_LOG])
@pytest.mark.parametrize('content', [b'{"kind": "grid_se', b'\xff\xfe',
                                     b'"a string"'])
def test_corrupt_json_is_named(finished, tmp_path, name, content):
  out = tmp_path / 'run'
  shutil.copytree(finished, out)
  (out / name).write_bytes(content)
  stamp = _chunk(out).stat().st_mtime_ns
  with pytest.raises(ValueError, match=rf'{name} is (not valid JSON|not a '
                                       r'run).*corrupt'):
    search.grid_search(str(out), **KW)
  assert _chunk(out).stat().st_mtime_ns == stamp  # refused before working.
