"""The reference results of the suite's tasks beyond the paper's.

`snake-suite reproduce --tasks all` runs these stages after the paper's
comparison, on the shipped artefacts, each one deterministic (seed 0):

  tracking     mean tracking error on the five `follow_*` tracks (1000
               steps) of the steering-gait baseline (`distance_keeping`)
               and of the shipped tracking policy (`ppo:follow_random`)
               when this installation has it;
  robustness   `robustness.write_report` (the shipped velocity policy and
               best gaits on changed friction, mass and a locked joint);
  wheelless    the small gait-equation grid on `track_velocity_wheelless`
               and its most efficient gaits beside the wheeled snake's,
               and the friction-ratio validation against Hu et al.'s model
               (small budget).

Each stage writes its table into OUT/tasks/ and is compared with the table
shipped in `snake_suite/pretrained/` (`REFERENCE`): equal figures up to
`RTOL` (MuJoCo is deterministic on one machine; other CPUs or MuJoCo
builds may differ in the last digits) is "reproduced", and anything else
is reported with the largest difference, not hidden.
"""

from __future__ import annotations

import pathlib
from typing import Callable

import numpy as np
import pandas as pd

from snake_suite.agents import steering
from snake_suite.agents.ppo import checkpoints
from snake_suite.experiments import robustness, slithering
from snake_suite.protocol import tables

__all__ = ['STAGES', 'REFERENCE', 'RTOL', 'TRACKING_CONTROLLERS',
    'tracking_table', 'robustness_table', 'wheelless_tables', 'run_stages',
    'compare', 'format_comparison']

STAGES = ('tracking', 'robustness', 'wheelless')
# Stage table -> the shipped reference's file name (snake_suite/pretrained).
REFERENCE = {'tracking': 'tasks_tracking.csv',
             'robustness': 'tasks_robustness.csv',
             'wheelless_grid': 'tasks_wheelless_grid.csv',
             'slithering': 'tasks_slithering.csv'}
RTOL = 1e-6
TRACKING_CONTROLLERS = ('snake_suite.agents.steering:distance_keeping',
                        'ppo:follow_random')
# Columns that are not results (wall times, names) are not compared.
_NOT_COMPARED = ('wall_s', 'seconds')


def _available(spec: str) -> bool:
  """A `ppo:NAME` variant is optional (an install may lack its file)."""
  if not spec.startswith('ppo:') or spec == 'ppo:pretrained':
    return True
  return spec[len('ppo:'):] in checkpoints.shipped_variants()


def tracking_table(steps: int = 1000, seed: int = 0) -> pd.DataFrame:
  """Mean tracking error per controller and track."""
  rows = []
  for spec in TRACKING_CONTROLLERS:
    if _available(spec):
      rows += steering.evaluate_tracking(spec, episode_steps=steps, seed=seed)
  return pd.DataFrame(rows)


def robustness_table(out: pathlib.Path, workers: int = 2) -> pd.DataFrame:
  return robustness.write_report(out / 'robustness', workers=workers)


def wheelless_tables(out: pathlib.Path) -> dict[str, pd.DataFrame]:
  grid = slithering.grid_table(slithering.gait_grid('small'))
  validation = slithering.validate(out / 'slithering.png', 'small')
  return {'wheelless_grid': grid, 'slithering': validation}


def run_stages(out: str | pathlib.Path, stages=STAGES,
               log: Callable[[str], None] = print) -> dict[str, pd.DataFrame]:
  """Runs `stages`; writes OUT/tasks/<table>.csv; returns the tables."""
  out = pathlib.Path(out) / 'tasks'
  out.mkdir(parents=True, exist_ok=True)
  unknown = sorted(set(stages) - set(STAGES))
  if unknown:
    raise ValueError(f'unknown stages {unknown}; valid: {list(STAGES)}.')
  result = {}
  for stage in stages:
    log(f'reproduce: {stage} ...')
    if stage == 'tracking':
      result['tracking'] = tracking_table()
    elif stage == 'robustness':
      result['robustness'] = robustness_table(out)
    else:
      result.update(wheelless_tables(out))
  for name, table in result.items():
    tables.write_table(table, out / f'{name}.csv')
  return result


def compare(name: str, table: pd.DataFrame,
            reference: pd.DataFrame | None = None) -> dict:
  """How table `name` compares with its shipped reference.

  Returns:
    {'table', 'status' ('reproduced', 'differs', 'no reference'),
     'max_rel_diff', 'rows'}.
  """
  if reference is None:
    try:
      reference = tables.read_shipped_table(REFERENCE[name], required=(),
                                            kind='reference table')
    except FileNotFoundError:
      return {'table': name, 'status': 'no reference', 'max_rel_diff': None,
              'rows': len(table)}
  columns = [c for c in reference.columns
             if c in table.columns and c not in _NOT_COMPARED
             and pd.api.types.is_numeric_dtype(reference[c])]
  if len(reference) != len(table) or not columns:
    return {'table': name, 'status': 'differs', 'max_rel_diff': None,
            'rows': len(table)}
  ours = table[columns].to_numpy(dtype=float)
  theirs = reference[columns].to_numpy(dtype=float)
  both_nan = np.isnan(ours) & np.isnan(theirs)
  with np.errstate(invalid='ignore', divide='ignore'):
    rel = np.abs(ours - theirs) / np.maximum(np.abs(theirs), 1e-12)
  rel = np.where(both_nan, 0.0, rel)
  worst = float(np.nanmax(np.where(np.isnan(rel), np.inf, rel)))
  return {'table': name,
          'status': 'reproduced' if worst <= RTOL else 'differs',
          'max_rel_diff': worst, 'rows': len(table)}


def format_comparison(results: list[dict]) -> str:
  lines = ['| table | rows | against the shipped reference |',
           '|---|---|---|']
  for r in results:
    detail = r['status']
    if r['max_rel_diff'] is not None and r['status'] == 'differs':
      detail += f" (largest relative difference {r['max_rel_diff']:.2g})"
    lines.append(f"| {r['table']} | {r['rows']} | {detail} |")
  return '\n'.join(lines)
