"""The reference results of the suite's tasks beyond the paper's.

`snake-suite reproduce --tasks all` runs these stages after the paper's
comparison, on the shipped artefacts, each point on the protocol's K
replicate episodes (`REPLICATES`: seeds 0..7, joint angles perturbed by
1e-3 rad), because one episode of this robot is one draw from a wide
distribution:

  tracking     tracking error on the five `follow_*` tracks (1000 steps)
               of the steering-gait baseline (`distance_keeping`) and of
               the shipped tracking policy (`ppo:follow_random`) when this
               installation has it; on `follow_random` each replicate
               seed draws its own track;
  robustness   `robustness.write_report` (the shipped velocity policy and
               gaits chosen among the replicated envelope's candidates on
               changed friction, mass and a locked joint);
  wheelless    the small gait-equation grid on `track_velocity_wheelless`
               and its most efficient gaits beside the wheeled snake's
               replicated envelope, and the friction-ratio validation
               against Hu et al.'s model (small budget).

Each stage's table holds one row per point with each figure's mean and
95 % interval (`replicates.summarise_table`); the per-replicate rows are
written beside it (`<table>_replicates.csv`). The tables are compared with
those shipped in `snake_suite/pretrained/` (`REFERENCE`), as `reproduce`
compares the paper's figures: under the versions the shipped tables were
made with (`tasks_meta.json`, `utils.versions`) every figure must be bit
for bit the same ('reproduced'); under others, or without the metadata
('versions unknown'), each mean must lie within the shipped 95 % interval
('reproduced within CI'); anything else 'differs', with the figure named.
"""

from __future__ import annotations

import dataclasses
import json
import pathlib
from typing import Callable

import numpy as np
import pandas as pd

from snake_suite.agents import steering
from snake_suite.agents.ppo import checkpoints
from snake_suite.experiments import replicated, robustness, slithering
from snake_suite.protocol import replicates, tables
from snake_suite.utils import fileio, versions

__all__ = ['STAGES', 'REFERENCE', 'METADATA', 'REPLICATES',
    'TRACKING_CONTROLLERS', 'tracking_table', 'robustness_table',
    'wheeled_envelope', 'wheelless_tables_from', 'wheelless_tables', 'run_stages', 'ship', 'write_metadata', 'compare',
    'format_comparison', 'format_summary']

STAGES = ('tracking', 'robustness', 'wheelless')
# Stage table -> the shipped reference's file name (snake_suite/pretrained).
REFERENCE = {'tracking': 'tasks_tracking.csv',
             'robustness': 'tasks_robustness.csv',
             'wheelless_grid': 'tasks_wheelless_grid.csv',
             'slithering': 'tasks_slithering.csv'}
METADATA = 'tasks_meta.json'  # versions and protocol of the shipped tables.
REPLICATES = replicates.REPORT
TRACKING_CONTROLLERS = ('snake_suite.agents.steering:distance_keeping',
                        'ppo:follow_random')
_TRACKING_POINT = ('track', 'controller', 'steps')
_TRACKING_FIGURES = ('mean_tracking_error', 'max_tracking_error',
                     'mean_distance', 'mean_reward', 'mean_power',
                     'target_travel')
_SLITHERING_FIGURES = ('mujoco_speed_mps', 'mujoco_velocity_mps',
                       'mujoco_power_w', 'hu_model_speed_mps',
                       'hu_model_speed_mu_b_mps', 'max_dissipation_speed_mps')
_CI = ('_ci_low', '_ci_high')
# Per table: the columns that name a row, and the figures `format_summary`
# shows with their intervals.
_SHOWN = {
    'tracking': (('controller', 'track'), ('mean_tracking_error',
                                           'mean_power')),
    'robustness': (('controller', 'spec', 'variant', 'value',
                    'target_velocity_mps'), ('velocity_mps', 'power_w')),
    'wheelless_grid': (('omega', 'y', 'amplitude_deg', 'lambda_deg'),
                       ('velocity_mps', 'wheelless_power_w',
                        'wheelless_p_over_floor', 'wheeled_power_w',
                        'wheeled_p_over_floor')),
    'slithering': (('friction_ratio',), ('mujoco_speed_mps',
                                         'hu_model_speed_mps',
                                         'hu_model_speed_mu_b_mps')),
}


def _available(spec: str) -> bool:
  """A `ppo:NAME` variant is optional (an install may lack its file)."""
  if not spec.startswith('ppo:') or spec == 'ppo:pretrained':
    return True
  return spec[len('ppo:'):] in checkpoints.shipped_variants()


def tracking_table(steps: int = 1000, report: replicates.Replicates = (
    REPLICATES)) -> tuple[pd.DataFrame, pd.DataFrame]:
  """(tracking figures per controller and track with 95 % intervals, the
  per-replicate rows)."""
  rows = []
  for spec in TRACKING_CONTROLLERS:
    if _available(spec):
      for seed in report.seeds:
        rows += steering.evaluate_tracking(spec, episode_steps=steps,
                                           seed=seed,
                                           task_kwargs=report.task_kwargs())
  runs = pd.DataFrame(rows)
  return (replicates.summarise_table(runs, _TRACKING_POINT,
                                     _TRACKING_FIGURES), runs)


def robustness_table(out: pathlib.Path, workers: int = 2,
                     report: replicates.Replicates = REPLICATES
                     ) -> tuple[pd.DataFrame, pd.DataFrame]:
  """(`robustness.summarise` of the full report, its per-replicate rows)."""
  settings = dataclasses.replace(robustness.FULL, replicates=report)
  runs, summary = robustness.write_report(out / 'robustness', settings,
                                          workers=workers)
  return summary, runs


def wheelless_tables_from(runs: pd.DataFrame) -> pd.DataFrame:
  """The wheel-less grid table from its per-replicate rows."""
  return slithering.grid_table(runs, wheeled=wheeled_envelope())


def wheeled_envelope() -> pd.DataFrame:
  """The wheeled snake's shipped replicated envelope (true scale): the
  chosen gaits' means on the report replicates, which the wheel-less gaits
  are set beside."""
  return tables.read_shipped_table('replicated_envelope_true.csv',
                                   ('velocity_mps', 'power_w'),
                                   kind='replicated envelope')


def wheelless_tables(out: pathlib.Path,
                     report: replicates.Replicates = REPLICATES
                     ) -> dict[str, tuple[pd.DataFrame, pd.DataFrame]]:
  """The wheel-less grid's envelope beside the wheeled replicated envelope,
  and the friction-ratio validation; each (summary, per-replicate rows)."""
  runs = slithering.gait_grid('small', report=report)
  grid = wheelless_tables_from(runs)
  validation = slithering.validate(out / 'slithering.png', 'small',
                                   report=report)
  summary = replicates.summarise_table(validation, ('friction_ratio', 'mu_f',
                                                    'mu_t'),
                                       _SLITHERING_FIGURES)
  return {'wheelless_grid': (grid, runs), 'slithering': (summary, validation)}


def run_stages(out: str | pathlib.Path, stages=STAGES,
               log: Callable[[str], None] = print,
               report: replicates.Replicates = REPLICATES
               ) -> dict[str, pd.DataFrame]:
  """Runs `stages`; writes OUT/tasks/<table>.csv (means and intervals) and
  <table>_replicates.csv; returns the summary tables."""
  out = pathlib.Path(out) / 'tasks'
  out.mkdir(parents=True, exist_ok=True)
  unknown = sorted(set(stages) - set(STAGES))
  if unknown:
    raise ValueError(f'unknown stages {unknown}; valid: {list(STAGES)}.')
  found = {}
  for stage in stages:
    log(f'reproduce: {stage} ({report.k} replicates per point) ...')
    if stage == 'tracking':
      found['tracking'] = tracking_table(report=report)
    elif stage == 'robustness':
      found['robustness'] = robustness_table(out, report=report)
    else:
      found.update(wheelless_tables(out, report))
  for name, (summary, runs) in found.items():
    tables.write_table(summary, out / f'{name}.csv')
    tables.write_table(runs, out / f'{name}_replicates.csv')
  return {name: summary for name, (summary, _) in found.items()}


def write_metadata(folder: str | pathlib.Path,
                   report: replicates.Replicates = REPLICATES) -> dict:
  """Writes `METADATA` beside shipped tables: the versions they were made
  under and the replicates' protocol, which `compare` reads."""
  meta = {'versions': versions.environment(), 'replicates': report.as_dict(),
          'command': 'snake-suite reproduce --tasks all',
          'tables': REFERENCE}
  fileio.write_text(pathlib.Path(folder) / METADATA,
                    json.dumps(meta, indent=2, sort_keys=True) + '\n')
  return meta


def ship(out: str | pathlib.Path, folder: str | pathlib.Path,
         report: replicates.Replicates = REPLICATES) -> list[str]:
  """Copies a finished `run_stages(out)`'s summary tables into `folder`
  (the package's `pretrained/`) under their `REFERENCE` names, with the
  metadata; returns the names written.

  Raises:
    FileNotFoundError: A stage's table is missing (nothing is written).
  """
  source = pathlib.Path(out) / 'tasks'
  found = {name: tables.read_table(source / f'{name}.csv')
           for name in REFERENCE}  # all read first: no partial ship.
  for name, table in found.items():
    tables.write_table(table, pathlib.Path(folder) / REFERENCE[name])
  write_metadata(folder, report)
  return [*REFERENCE.values(), METADATA]


def _shipped_versions() -> dict | None:
  try:
    return json.loads(tables.shipped(METADATA).read_text()).get('versions')
  except FileNotFoundError:
    return None


def compare(name: str, table: pd.DataFrame,
            reference: pd.DataFrame | None = None,
            recorded: dict | None | str = 'shipped') -> dict:
  """How summary table `name` compares with its shipped reference.

  Args:
    name: A key of `REFERENCE`.
    table: The fresh summary table.
    reference: The reference; default the shipped one.
    recorded: The versions the reference was made under; default those of
      the shipped `METADATA` (None: unknown).

  Returns:
    {'table', 'status' ('reproduced', 'reproduced within CI', 'differs',
     'no reference'), 'versions', 'max_rel_diff', 'outside' (figures whose
     mean left the shipped interval), 'rows'}.
  """
  if reference is None:
    try:
      reference = tables.read_shipped_table(REFERENCE[name], required=(),
                                            kind='reference table')
    except FileNotFoundError:
      return {'table': name, 'status': 'no reference', 'versions': None,
              'max_rel_diff': None, 'outside': [], 'rows': len(table)}
  verdict, _ = versions.compare(_shipped_versions() if recorded == 'shipped'
                                else recorded)
  columns = [c for c in reference.columns
             if c in table.columns and c != 'wall_s'
             and pd.api.types.is_numeric_dtype(reference[c])]
  result = {'table': name, 'status': replicated.DIFFERS,
            'versions': verdict, 'max_rel_diff': None, 'outside': [],
            'rows': len(table)}
  if len(reference) != len(table) or not columns:
    return result
  ours = table[columns].to_numpy(dtype=float)
  theirs = reference[columns].to_numpy(dtype=float)
  both_nan = np.isnan(ours) & np.isnan(theirs)
  with np.errstate(invalid='ignore', divide='ignore'):
    rel = np.abs(ours - theirs) / np.maximum(np.abs(theirs), 1e-300)
  rel = np.where(both_nan, 0.0, np.where(ours == theirs, 0.0, rel))
  result['max_rel_diff'] = float(np.nanmax(np.where(np.isnan(rel), np.inf,
                                                    rel)))
  if verdict == versions.SAME:
    if result['max_rel_diff'] == 0.0:
      result['status'] = replicated.REPRODUCED
    return result
  # Other versions: each figure's mean within the shipped interval.
  figures = [c for c in columns if all(f'{c}{e}' in reference for e in _CI)]
  outside = []
  for figure in figures:
    fresh = table[figure].to_numpy(float)
    low, high = (reference[f'{figure}{e}'].to_numpy(float) for e in _CI)
    inside = (np.isnan(fresh) & np.isnan(low)) | ((low <= fresh) &
                                                  (fresh <= high))
    if not inside.all():
      outside.append(figure)
  result['outside'] = outside
  if figures and not outside:
    result['status'] = replicated.WITHIN_CI
  return result


def format_comparison(results: list[dict]) -> str:
  lines = ['| table | rows | against the shipped reference |',
           '|---|---|---|']
  for r in results:
    detail = r['status']
    if r['outside']:
      detail += f" (outside the shipped interval: {', '.join(r['outside'])})"
    elif r['max_rel_diff'] is not None and r['status'] == 'differs':
      detail += f" (largest relative difference {r['max_rel_diff']:.2g})"
    lines.append(f"| {r['table']} | {r['rows']} | {detail} |")
  return '\n'.join(lines)


def format_summary(name: str, table: pd.DataFrame) -> str:
  """A summary table as Markdown: its naming columns, then each shown
  figure as `mean [low, high]` (the 95 % interval) where it has one."""
  keys, shown = _SHOWN[name]
  shown = [f for f in shown if f in table]
  lines = ['| ' + ' | '.join([*keys, *shown]) + ' |',
           '|' + '---|' * (len(keys) + len(shown))]
  for _, row in table.iterrows():
    cells = ['' if pd.isna(row[k]) else f'{row[k]:g}'
             if isinstance(row[k], (int, float, np.number)) else str(row[k])
             for k in keys]
    for figure in shown:
      value = row[figure]
      text = 'n/a' if pd.isna(value) else f'{value:.4g}'
      if all(f'{figure}{e}' in row for e in _CI) and not pd.isna(value):
        text += (f' [{row[figure + _CI[0]]:.4g}, '
                 f'{row[figure + _CI[1]]:.4g}]')
      cells.append(text)
    lines.append('| ' + ' | '.join(cells) + ' |')
  return '\n'.join(lines)
