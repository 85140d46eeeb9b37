"""`snake-suite robustness --out DIR`: controllers on changed robots.

The shipped PPO policy (or `--controller`) and the most efficient
gait-equation set among the shipped envelope's candidates (or `--grid`'s
sets) at each target, on the nominal robot, at several floor frictions and mass scales
and with a locked joint, K replicate episodes per point
(`snake_suite.experiments.robustness`). A few minutes on 2 cores by
default; `--quick` takes seconds. Explicit flags override `--quick`'s
values.
"""

from __future__ import annotations

import argparse
import dataclasses

from snake_suite.cli import arguments
from snake_suite.experiments import robustness
from snake_suite.protocol import tables


def add_arguments(parser: argparse.ArgumentParser) -> None:
  full = robustness.FULL
  parser.add_argument('--out', required=True, type=arguments.output_folder,
                      help='result folder')
  parser.add_argument('--quick', action='store_true',
                      help=f'one target, the ranges\' ends, '
                           f'{robustness.QUICK.steps}-step episodes')
  parser.add_argument('--targets', type=arguments.target_velocity_list,
                      help='comma-separated target velocities, m/s '
                           f'(default {_text(full.targets)})')
  parser.add_argument('--frictions', type=arguments.positive_float_list,
                      help='wheel-floor sliding frictions > 0 (default '
                           f'{_text(full.frictions)}; nominal 1.25; on a '
                           'frictionless floor every episode diverges)')
  parser.add_argument('--mass-scales', type=arguments.positive_float_list,
                      help='mass and inertia factors (default '
                           f'{_text(full.mass_scales)})')
  parser.add_argument('--locked-joints', type=arguments.int_list,
                      help='joints locked from the start, one variant each, '
                           f'head joint 1 (default {_text(full.locked_joints)})')
  parser.add_argument('--steps', type=arguments.episode_steps,
                      help=f'control steps per episode (default {full.steps})')
  parser.add_argument('--skip', type=arguments.non_negative_int,
                      help=f'leading steps left out (default {full.skip})')
  parser.add_argument('--controller', default='ppo:pretrained',
                      metavar='SPEC',
                      help='the learned controller (default ppo:pretrained)')
  parser.add_argument('--grid', help='grid-search table the gait sets are '
                                     'picked from (default: the shipped '
                                     "envelope's candidates, by their "
                                     'selection-replicate means)')
  parser.add_argument('--replicates', type=arguments.positive_int,
                      help='K, episodes per point (default '
                           f'{full.replicates.k}; --quick '
                           f'{robustness.QUICK.replicates.k})')
  parser.add_argument('--seed', type=arguments.non_negative_int, default=0,
                      help='seed of replicate 0; replicate r uses seed + r')
  parser.add_argument('--workers', type=arguments.positive_int, default=2,
                      help='evaluation processes (default 2)')
  parser.add_argument('--quiet', action='store_true', help='no progress bar')


def _text(values) -> str:
  return ','.join(f'{v:g}' for v in values)


def settings_of(args: argparse.Namespace) -> robustness.Settings:
  """The flags given, over `--quick`'s or the full defaults."""
  base = robustness.QUICK if args.quick else robustness.FULL
  chosen = {field: getattr(args, field) for field in (
      'targets', 'frictions', 'mass_scales', 'locked_joints', 'steps',
      'skip')}
  report = dataclasses.replace(
      base.replicates, first_seed=args.seed,
      k=base.replicates.k if args.replicates is None else args.replicates)
  return robustness.Settings(replicates=report, **{
      field: getattr(base, field) if value is None else value
      for field, value in chosen.items()})


def run(args: argparse.Namespace) -> int:
  settings = settings_of(args)
  grid = (robustness.gait_table() if args.grid is None
          else tables.table_or_shipped(args.grid, 'grid'))
  _, summary = robustness.write_report(args.out, settings, args.controller,
                                      grid, args.workers,
                                      progress=not args.quiet)
  columns = ['controller', 'variant', 'value', 'target_velocity_mps',
             'replicates', 'velocity_mps', 'velocity_mps_ci_low',
             'velocity_mps_ci_high', 'power_w', 'power_w_ci_low',
             'power_w_ci_high']
  print(summary[columns].to_string(index=False, float_format='%.4f'))
  print(f'Wrote {args.out}/{robustness.RESULTS_CSV} (one row per '
        f'replicate), {robustness.SUMMARY_CSV} (means, 95 % intervals) and '
        f'{robustness.FIGURE_STEM}.png')
  return 0
