"""Result tables: written, read and checked here; and the shipped baselines.

`write_table` writes a results table (`results_table` of the protocol's
rows) atomically, and `read_table` reads it back exactly, refusing a
damaged or unusable file by name (`check_results_table`).

The shipped gait-equation baselines are grid search and BO result tables:

    from snake_suite.protocol import tables
    grid = tables.load_baseline_table('grid')

The tables were produced by `snake-suite grid-search` and `snake-suite
bayesopt` on the default model; `baseline_metadata()` holds the commands,
versions, settings and wall times. Users compare against them without
recomputing (about half an hour on two cores).
"""

from __future__ import annotations

import csv
import importlib.resources
import json
import os
import platform
import shutil
import tarfile
import zipfile
import zlib
from typing import Iterable, Mapping, Sequence

import numpy as np
import pandas as pd

import snake_suite
from snake_suite.protocol import evaluation
from snake_suite.utils import fileio, versions

__all__ = ['results_table', 'write_table', 'read_table', 'RESULTS_REQUIRED',
    'check_results_table', 'PACKAGE_FOLDER', 'TABLES', 'REQUIRED',
    'METADATA', 'shipped', 'read_shipped_table', 'read_shipped_json',
    'load_baseline_table', 'table_or_shipped', 'baseline_metadata', 'export']


# --- Result tables -----------------------------------------------------------

def results_table(rows: Iterable[Mapping],
                  leading: tuple[str, ...] = ()) -> pd.DataFrame:
  """Rows to a DataFrame: `leading` columns, the result columns, the rest.

  The result columns are `evaluation.result_columns` of the rows' snake, so
  every joint's power sits in the profile whatever the snake's size.
  """
  table = pd.DataFrame(list(rows))
  order = leading + evaluation.result_columns(
      evaluation.table_joints(table.columns))
  known = [c for c in order if c in table.columns]
  extra = [c for c in table.columns if c not in known]
  return table[known + extra]


def write_table(table: pd.DataFrame, path: str | os.PathLike) -> None:
  """Writes CSV (gzip for a .gz path) atomically, floats round-tripping.

  The file appears complete or not at all (`fileio.atomic_path`).
  """
  path = os.fspath(path)
  # mtime=0: the same table gives the same bytes.
  compression = ({'method': 'gzip', 'mtime': 0} if path.endswith('.gz')
                 else None)
  with fileio.atomic_path(path) as tmp:
    table.to_csv(tmp, index=False, compression=compression)


# The columns a results table needs to be of any use (figures, envelopes,
# replays); callers that need more (a BO table's `study`) ask for them.
RESULTS_REQUIRED = ('velocity_mps', 'power_w')
# Columns that hold numbers wherever a table has them: the figures, the
# protocol's settings, the gait parameters and the searches' bookkeeping.
_NUMERIC_COLUMNS = ('target_velocity_mps', 'steps', 'skip', 'seed',
                    'grid_index', 'omega', 'y', 'amplitude_deg', 'lambda_deg',
                    'band', 'trial', 'objective_value')
# What a damaged file raises while it is decompressed or parsed (pandas'
# parser errors and undecodable bytes are ValueErrors, a bad gzip header
# an OSError, a truncated gzip stream an EOFError).
_UNREADABLE = (OSError, EOFError, ValueError, zlib.error, zipfile.BadZipFile,
               tarfile.TarError)
try:
  import lzma
  _UNREADABLE += (lzma.LZMAError,)
except ImportError:  # Python built without lzma: pandas cannot read .xz.
  pass
_MISSING_FILE = (FileNotFoundError, IsADirectoryError, NotADirectoryError,
                 PermissionError)


def _source(path_or_buffer) -> str:
  """How messages name a table: its path, else the buffer's name."""
  if isinstance(path_or_buffer, (str, os.PathLike)):
    return os.fspath(path_or_buffer)
  return str(getattr(path_or_buffer, 'name', 'the table'))


def read_table(path_or_buffer, required: Sequence[str] | None = None, *,
               kind: str = 'results table') -> pd.DataFrame:
  """Reads a table written by `write_table` (floats exactly).

  A good file reads exactly as `pd.read_csv` reads it. With `required`,
  the table is validated on load: a damaged file raises a ValueError that
  names it instead of a zlib, gzip or pandas error, and the table must be
  a usable results table (`check_results_table`). Without, the file is
  only read, with pandas' own errors (the resumable searches check their
  chunk files themselves, `search.chunk_problem`).

  Args:
    path_or_buffer: A CSV file (gzip etc. inferred from the name) or buffer.
    required: Columns the table must have (`RESULTS_REQUIRED` at least,
      for anything drawn or compared); None only reads it.
    kind: What the table is, for the messages ('BO table').

  Raises:
    FileNotFoundError, IsADirectoryError, PermissionError: As `open`.
    ValueError: With `required`: the file is empty, truncated (a row has
      fewer fields than the header), not CSV or badly compressed, or not a
      usable results table. The message names it (and the row or column).
  """
  if required is None:
    return pd.read_csv(path_or_buffer, compression='infer')
  source = _source(path_or_buffer)
  start = (path_or_buffer.tell() if hasattr(path_or_buffer, 'seekable') and
           path_or_buffer.seekable() else None)
  try:
    table = pd.read_csv(path_or_buffer, compression='infer')
  except _MISSING_FILE:
    raise
  except pd.errors.EmptyDataError:
    raise ValueError(f'{source} is empty (not even a header row): it is not '
                     f'a {kind}; regenerate it or restore a copy.') from None
  except _UNREADABLE as e:
    reason = ' '.join((str(e) or type(e).__name__).split())
    raise ValueError(f'{source} is not a readable {kind} '
                     f'({type(e).__name__}: {reason}); the file is truncated '
                     'or corrupt: regenerate it or restore a copy.') from e
  short = _short_row(path_or_buffer, len(table.columns), start)
  if short is not None:
    row, found = short
    raise ValueError(f'{source}: row {row} has {found} of the header\'s '
                     f'{len(table.columns)} fields: the table is cut short '
                     f'(truncated mid-row) or damaged, and is not a usable '
                     f'{kind}; regenerate it or restore a copy.')
  return check_results_table(table, source, required, kind=kind)


def _short_row(path_or_buffer, n_fields: int, start: int | None
               ) -> tuple[int, int] | None:
  """(row, fields) of the first data row with fewer fields than the header.

  pandas fills a short row's missing fields with NaN, so a file cut
  mid-row (a full disk, a partial copy) would read as a valid last row
  with NaN figures. The file is read a second time, each line as one text
  field (pandas decompresses it as before; `sep` is a byte CSV files do not
  hold), and every line's fields are counted by the `csv` module. A buffer
  that cannot seek back to `start`, where the first read began, is not
  checked.
  """
  if not isinstance(path_or_buffer, (str, os.PathLike)):
    if start is None:
      return None
    path_or_buffer.seek(start)
  lines = pd.read_csv(path_or_buffer, compression='infer', header=None,
                      sep='\x1f', quoting=csv.QUOTE_NONE, dtype=str,
                      na_filter=False, skip_blank_lines=True,
                      keep_default_na=False).iloc[:, 0].tolist()
  for row, fields in enumerate(csv.reader(lines[1:]), start=1):
    if len(fields) < n_fields:
      return row, len(fields)
  return None


def _first_bad(column: pd.Series, ok: np.ndarray) -> str:
  """'VALUE in row N' for the first row where `ok` is False (1-based)."""
  i = int(np.flatnonzero(~ok)[0])
  return f'{column.iloc[i]!r} in row {i + 1}'


# Powers, >= 0 by definition (P = sum_j |tau_j dphi_j|), wherever a table
# has them (the profile columns are added per table).
_POWER_COLUMNS = ('power_w',)


def check_results_table(table: pd.DataFrame, source: str = 'the table',
                        required: Sequence[str] = RESULTS_REQUIRED, *,
                        kind: str = 'results table') -> pd.DataFrame:
  """Checks that `table` is a results table a baseline can be drawn from.

  It must have rows and the `required` columns; its number columns (the
  figures, protocol settings and gait parameters it has) must hold numbers,
  its powers none below 0, and `diverged` True or False in every row (a
  row cut short has none); and at least one row that did not diverge
  must have finite velocity_mps and power_w. (A few NaN rows are results:
  sets that stood still; a table of nothing else is damage or a failed run.)

  Args:
    table: As read by `read_table`.
    source: Its file, for the messages.
    required: Columns it must have.
    kind: What it is, for the messages ('BO table').

  Returns:
    `table`, unchanged.

  Raises:
    ValueError: The first problem found, naming `source` and the column.
  """
  if not len(table):
    raise ValueError(f'{source} has a header but no rows: it is not a usable '
                     f'{kind} (an interrupted or emptied file?); regenerate '
                     'it or restore a copy.')
  missing = [c for c in required if c not in table.columns]
  if missing:
    raise ValueError(f'{source} lacks the column'
                     f'{"s" if len(missing) > 1 else ""} '
                     f'{", ".join(missing)}: it is not a {kind}.')
  numeric = (*evaluation.metric_columns(
      evaluation.table_joints(table.columns)), *_NUMERIC_COLUMNS)
  for name in dict.fromkeys(numeric):
    if name not in table.columns:
      continue
    column = table[name]
    if pd.api.types.is_bool_dtype(column):
      raise ValueError(f'{source}: column {name} holds True/False, not '
                       f'numbers: it is not a {kind}.')
    ok = (pd.to_numeric(column, errors='coerce').notna() |
          column.isna()).to_numpy(bool)
    if not ok.all():
      raise ValueError(f'{source}: column {name} holds non-numbers '
                       f'({_first_bad(column, ok)}); the file is damaged or '
                       f'not a {kind}.')
  for name in (*_POWER_COLUMNS, *evaluation.profile_columns(
      evaluation.table_joints(table.columns))):
    if name not in table.columns:
      continue
    values = pd.to_numeric(table[name]).to_numpy(np.float64)
    ok = ~(values < 0)  # NaN is not negative: a set that stood still.
    if not ok.all():
      raise ValueError(f'{source}: column {name} holds a negative power '
                       f'({_first_bad(table[name], ok)}); power is the sum '
                       'of |torque x joint speed| and never negative, so the '
                       f'file is damaged or not a {kind}.')
  diverged = np.zeros(len(table), bool)
  if 'diverged' in table.columns:
    column = table['diverged']
    ok = np.ones(len(table), bool) if pd.api.types.is_bool_dtype(
        column) else np.array([
            isinstance(v, (bool, np.bool_)) or
            (isinstance(v, (int, float, np.number)) and v in (0, 1))
            for v in column.tolist()], bool)
    if not ok.all():
      raise ValueError(f'{source}: column diverged must be True or False in '
                       f'every row, found {_first_bad(column, ok)} (a row cut '
                       'short?); the file is damaged.')
    diverged = column.astype(bool).to_numpy()
  if all(c in table.columns for c in RESULTS_REQUIRED):
    figures = [pd.to_numeric(table[c]).to_numpy(np.float64)
               for c in RESULTS_REQUIRED]
    finite = np.logical_and.reduce([np.isfinite(f) for f in figures])
    if not (finite & ~diverged).any():
      raise ValueError(
          f'{source} has no finite rows: {" and ".join(RESULTS_REQUIRED)} '
          f'are NaN or infinite in every one of its {len(table)} rows that '
          f'did not diverge ({int(diverged.sum())} diverged), so it cannot '
          f'serve as a {kind}; regenerate it.')
  return table


# --- The shipped tables ------------------------------------------------------

PACKAGE_FOLDER = 'pretrained'
TABLES = {
    'grid': 'grid_results.csv.gz',  # the 6480 Table 1 sets.
    'bayesopt': 'bayesopt_results.csv',  # every BO evaluation.
    'bayesopt_best': 'bayesopt_best.csv',  # the best set per omega.
}
METADATA = 'baselines_meta.json'
# The columns each kind of table must have: every results table the figures
# and envelopes need; a BO table also its studies and objective, from
# which the best set per study is picked.
_BO_REQUIRED = RESULTS_REQUIRED + ('study', 'objective_value')
REQUIRED = {'grid': RESULTS_REQUIRED, 'bayesopt': _BO_REQUIRED,
            'bayesopt_best': _BO_REQUIRED}
_KINDS = {'grid': 'grid-search table', 'bayesopt': 'BO table',
          'bayesopt_best': 'BO table'}


def shipped(name: str):
  """A file shipped in the package's `pretrained/` folder (may not exist)."""
  return importlib.resources.files('snake_suite').joinpath(PACKAGE_FOLDER,
                                                            name)


def read_shipped_table(name: str, required: tuple[str, ...] =
                       RESULTS_REQUIRED,
                       kind: str = 'results table') -> pd.DataFrame:
  """A shipped results table, validated like any other (`read_table`).

  Raises:
    FileNotFoundError: The package was installed without it.
    ValueError: It is damaged (the message names it).
  """
  with importlib.resources.as_file(shipped(name)) as path:
    if not path.exists():
      raise FileNotFoundError(f'{path} is missing: it was not shipped with '
                              'this installation.')
    return read_table(path, required, kind=kind)


def read_shipped_json(name: str) -> dict:
  """A shipped JSON file (metadata of the shipped runs)."""
  resource = shipped(name)
  if not resource.is_file():
    raise FileNotFoundError(f'{resource} is missing: it was not shipped '
                            'with this installation.')
  return json.loads(resource.read_text(encoding='utf-8'))


def load_baseline_table(name: str) -> pd.DataFrame:
  """One shipped baseline table, in the shared result format.

  Args:
    name: 'grid', 'bayesopt' or 'bayesopt_best'.

  Raises:
    ValueError: Unknown name, or a damaged table.
    FileNotFoundError: The package was installed without its tables.
  """
  if name not in TABLES:
    raise ValueError(f'Unknown baseline table {name!r}; valid: '
                     f'{sorted(TABLES)}.')
  return read_shipped_table(TABLES[name], REQUIRED[name], _KINDS[name])


def table_or_shipped(path: str | os.PathLike | None, name: str
                     ) -> pd.DataFrame:
  """The table at `path`, or the shipped baseline `name` if path is None.

  Either is validated as a table of its kind (`read_table` with
  `REQUIRED[name]`): a damaged, empty or all-NaN file is refused by name
  rather than drawn as an empty baseline.

  Raises:
    FileNotFoundError: `path` does not exist (it is never silently
      replaced by the shipped table).
    ValueError: Unknown name; the table is unreadable, has no rows, lacks
      a column of its kind, holds text in a number column or has no
      finite row (the message names the file and the column).
  """
  if name not in TABLES:
    raise ValueError(f'Unknown baseline table {name!r}; valid: '
                     f'{sorted(TABLES)}.')
  if path is None:
    return load_baseline_table(name)
  if not os.path.isfile(path):
    raise FileNotFoundError(f'No results table at {path}.')
  return read_table(path, REQUIRED[name], kind=_KINDS[name])


def baseline_metadata() -> dict:
  """Commands, versions, settings and wall times of the shipped runs."""
  return read_shipped_json(METADATA)


def _run_record(out_dir: str, command: str) -> dict:
  """Command, settings and wall time of a finished search folder."""
  with open(os.path.join(out_dir, 'manifest.json'), encoding='utf-8') as f:
    manifest = json.load(f)
  with open(os.path.join(out_dir, 'runs.json'), encoding='utf-8') as f:
    runs = json.load(f)
  return {'command': command, 'kind': manifest['kind'],
          'settings': manifest['settings'],
          'invocations': runs,
          'wall_s_total': sum(r['wall_s'] for r in runs)}


def export(grid_dir: str, bayesopt_dir: str, grid_command: str,
           bayesopt_command: str, package_dir: str | None = None) -> dict:
  """Copies finished runs' tables into the package, with their metadata.

  Args:
    grid_dir, bayesopt_dir: Finished `grid-search` and `bayesopt` folders.
    grid_command, bayesopt_command: The command lines that produced them.
    package_dir: Destination; default the package's `pretrained` folder.

  Returns:
    The metadata written to `baselines_meta.json`.
  """
  package_dir = package_dir or str(shipped(''))  # where `shipped` reads.
  os.makedirs(package_dir, exist_ok=True)
  grid = read_table(os.path.join(grid_dir, 'grid_results.csv'),
                    REQUIRED['grid'], kind=_KINDS['grid'])
  write_table(grid, os.path.join(package_dir, TABLES['grid']))
  for name in ('bayesopt', 'bayesopt_best'):
    # Checked first: a damaged table is never shipped.
    read_table(os.path.join(bayesopt_dir, TABLES[name]), REQUIRED[name],
               kind=_KINDS[name])
    shutil.copyfile(os.path.join(bayesopt_dir, TABLES[name]),
                    os.path.join(package_dir, TABLES[name]))
  meta = {
      'snake_suite_version': snake_suite.__version__,
      'machine': {'cpus': os.cpu_count(), 'processor': platform.processor(),
                  'python': platform.python_version()},
      # What `reproduce` compares: bit-exact only under the same versions.
      'versions': versions.environment(),
      'grid': {**_run_record(grid_dir, grid_command), 'n_sets': len(grid),
               'n_diverged': int(grid['diverged'].sum())},
      'bayesopt': _run_record(bayesopt_dir, bayesopt_command),
      'tables': TABLES,
  }
  with open(os.path.join(package_dir, METADATA), 'w', encoding='utf-8') as f:
    json.dump(meta, f, indent=2, sort_keys=True)
    f.write('\n')
  return meta
