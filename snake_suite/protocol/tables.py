"""The shipped gait-equation baselines: grid search and BO result tables.

    from snake_suite.protocol import tables
    grid = tables.load_baseline_table('grid')

The tables were produced by `snake-suite grid-search` and `snake-suite
bayesopt` on the default model; `baseline_metadata()` holds the commands,
versions, settings and wall times. Users compare against them without
recomputing (about half an hour on two cores).
"""

from __future__ import annotations

import importlib.resources
import json
import os
import platform
import shutil

import pandas as pd

import snake_suite
from snake_suite.protocol import evaluation

__all__ = ['PACKAGE_FOLDER', 'TABLES', 'REQUIRED', 'METADATA', 'shipped',
    'read_shipped_table', 'read_shipped_json', 'load_baseline_table',
    'table_or_shipped', 'baseline_metadata', 'export']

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
_BO_REQUIRED = evaluation.RESULTS_REQUIRED + ('study', 'objective_value')
REQUIRED = {'grid': evaluation.RESULTS_REQUIRED, 'bayesopt': _BO_REQUIRED,
            'bayesopt_best': _BO_REQUIRED}
_KINDS = {'grid': 'grid-search table', 'bayesopt': 'BO table',
          'bayesopt_best': 'BO table'}


def shipped(name: str):
  """A file shipped in the package's `pretrained/` folder (may not exist)."""
  return importlib.resources.files('snake_suite').joinpath(PACKAGE_FOLDER,
                                                            name)


def read_shipped_table(name: str, required: tuple[str, ...] =
                       evaluation.RESULTS_REQUIRED,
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
    return evaluation.read_table(path, required, kind=kind)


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

  Either is validated as a table of its kind (`evaluation.read_table`
  with `REQUIRED[name]`): a damaged, empty or all-NaN file is refused by
  name rather than drawn as an empty baseline.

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
  return evaluation.read_table(path, REQUIRED[name], kind=_KINDS[name])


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
  package_dir = package_dir or os.path.join(
      os.path.dirname(os.path.abspath(__file__)), PACKAGE_FOLDER)
  os.makedirs(package_dir, exist_ok=True)
  grid = evaluation.read_table(os.path.join(grid_dir, 'grid_results.csv'),
                               REQUIRED['grid'], kind=_KINDS['grid'])
  evaluation.write_table(grid, os.path.join(package_dir, TABLES['grid']))
  for name in ('bayesopt', 'bayesopt_best'):
    # Checked first: a damaged table is never shipped.
    evaluation.read_table(os.path.join(bayesopt_dir, TABLES[name]),
                          REQUIRED[name], kind=_KINDS[name])
    shutil.copyfile(os.path.join(bayesopt_dir, TABLES[name]),
                    os.path.join(package_dir, TABLES[name]))
  meta = {
      'snake_suite_version': snake_suite.__version__,
      'machine': {'cpus': os.cpu_count(), 'processor': platform.processor(),
                  'python': platform.python_version()},
      'grid': {**_run_record(grid_dir, grid_command), 'n_sets': len(grid),
               'n_diverged': int(grid['diverged'].sum())},
      'bayesopt': _run_record(bayesopt_dir, bayesopt_command),
      'tables': TABLES,
  }
  with open(os.path.join(package_dir, METADATA), 'w', encoding='utf-8') as f:
    json.dump(meta, f, indent=2, sort_keys=True)
    f.write('\n')
  return meta
