"""`snake-suite evaluate CONTROLLER --out DIR`: the paper's section 6.

CONTROLLER is a spec (`ppo:pretrained`, `ppo:PATH`, `gait:...`,
`module:attribute`); a bare `pretrained` or policy file also works. Each
target velocity 0.025, 0.030, ..., 0.25 m/s runs the shared protocol.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys

import pandas as pd

from snake_suite.agents import controllers
from snake_suite.cli import arguments
from snake_suite.experiments import ppo_report
from snake_suite.protocol import evaluation, tables, unavailable
from snake_suite.protocol.envelope import lower_envelope
from snake_suite.utils import fileio
from snake_suite.visualisation import figures, ppo_figures


def add_arguments(parser: argparse.ArgumentParser) -> None:
  parser.add_argument('controller', metavar='CONTROLLER',
                      help="a controller spec, or 'pretrained' / a PPO file")
  parser.add_argument('--out', required=True, type=arguments.output_folder,
                      help='result folder')
  parser.add_argument('--targets', type=arguments.target_velocity_list,
                      default=None,
                      help='comma-separated target velocities (default: '
                           "the paper's 0.025:0.005:0.25)")
  parser.add_argument('--grid', help='grid-search table (default: shipped)')
  parser.add_argument('--bayesopt', help='BO table (default: shipped)')
  parser.add_argument('--seed', type=int, default=0,
                      help='environment seed of the protocol')
  arguments.add_task_arguments(parser)


def _reasons(table: pd.DataFrame, envelope: pd.DataFrame | None
             ) -> dict[str, pd.Series]:
  """Why each row's figures or envelope columns could not be computed."""
  diverged = table['diverged'].astype(bool)
  why_diverged = 'the simulation diverged, so the episode has no figures'
  if envelope is None or not len(envelope):
    outside = pd.Series('no baseline table (grid or BO) to draw the gait '
                        'envelope from', index=table.index)
  else:
    lo, hi = (float(envelope['velocity_mps'].min()),
              float(envelope['velocity_mps'].max()))
    outside = table['velocity_mps'].map(
        lambda v: f'the achieved velocity {v:.4f} m/s lies outside the gait '
                  f"envelope's range [{lo:.4f}, {hi:.4f}] m/s (it is never "
                  'extrapolated)')
  envelope_reason = outside.where(~diverged, why_diverged)
  figure_reason = pd.Series(why_diverged, index=table.index).where(
      diverged, 'undefined for this episode (its inputs give no number)')
  reasons = {c: figure_reason for c in evaluation.metric_columns(
      evaluation.table_joints(table.columns))}
  reasons['velocity_error_mps'] = figure_reason
  reasons['envelope_power_w'] = envelope_reason
  reasons['power_over_envelope'] = envelope_reason
  return reasons


def run(args: argparse.Namespace) -> int:
  out = pathlib.Path(args.out)
  controller = controllers.resolve(args.controller)
  policy = controller.make()
  grid, bayesopt = ppo_report.baseline_tables(args.grid, args.bayesopt)
  known = [t for t in (grid, bayesopt) if t is not None]
  envelope = (lower_envelope(pd.concat(known, ignore_index=True))
              if known else None)
  targets = args.targets or ppo_report.TARGET_VELOCITIES
  table = ppo_report.evaluate_policy(policy, controller.spec, targets,
                                     envelope, args.seed,
                                     task=arguments.task_spec(args))
  written, notes = unavailable.mark(table, _reasons(table, envelope))
  tables.write_table(written, out / ppo_report.RESULTS_CSV)
  for line in notes:
    print(f'snake-suite evaluate: {line}', file=sys.stderr)
  figures.save_figure(ppo_figures.figure3(table, grid, bayesopt),
                      str(out / 'figure3'))
  ppo_row = table.loc[(table['target_velocity_mps']
                       - ppo_figures.FIGURE5_VELOCITY).abs().idxmin()]
  gait_row = None
  if known:
    gait_row = ppo_figures.most_efficient_at(
        pd.concat(known, ignore_index=True), ppo_row['velocity_mps'])
  figures.save_figure(ppo_figures.figure5(ppo_row, gait_row),
                      str(out / 'figure5'))
  summary = ppo_report.summarise(table)
  summary['baselines'] = [n for n, t in (('grid', grid),
                                         ('bayesopt', bayesopt)) if t is not None]
  fileio.write_text(out / 'summary.json', json.dumps(summary, indent=2) + '\n')
  columns = ['target_velocity_mps', 'velocity_mps', 'velocity_error_mps',
             'power_w', 'envelope_power_w', 'power_over_envelope',
             'p_over_floor']
  print(table[columns].to_string(index=False, float_format='%.4f',
                                 na_rep=unavailable.NOT_AVAILABLE))
  print(json.dumps(summary, indent=2))
  return 0
