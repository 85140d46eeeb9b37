"""`snake-suite model-check`: the evidence behind the model constants."""

from __future__ import annotations

import argparse
import pathlib

from snake_suite.agents import controllers
from snake_suite.cli import CommandError, arguments
from snake_suite.experiments import energy_audit, model_check, validation
from snake_suite.protocol import tables
from snake_suite.utils import fileio


def add_arguments(parser: argparse.ArgumentParser) -> None:
  parser.add_argument('--against-authors', action='store_true',
                      help="run the authors' BO protocol (bands 0, 3, 4, 8; "
                           '10 + 100 evaluations; maximised velocity) and '
                           'compare with their logs')
  parser.add_argument('--per-set-only', action='store_true',
                      help='with --against-authors: only the per-set '
                           'validation of their seeded initial points '
                           '(4 bands x 10 sets x K replicates), not their '
                           'BO protocol')
  parser.add_argument('--out', default='runs/authors_check',
                      help='folder of the --against-authors run (resumable)')
  parser.add_argument('--steps', type=arguments.positive_int, default=600,
                      help='control steps per episode (>= 50)')
  parser.add_argument('--gaits', type=arguments.positive_int, default=16,
                      help='Table-1 gaits in the rank correlation (>= 3)')
  parser.add_argument('--seed', type=int, default=0)
  parser.add_argument('--energy-audit', metavar='SPEC', action='append',
                      default=[],
                      help='instead: where a controller\'s power goes '
                           '(wheel dampers, wheel-floor friction, sub-Coulomb '
                           'sliding, wheel loads) in one protocol episode, '
                           'report replicate --seed; repeatable')
  parser.add_argument('--replicates', type=arguments.positive_int,
                      default=1,
                      help='with --energy-audit: the first K report '
                           'replicates, each figure with its 95 %% CI '
                           '(default 1: replicate --seed alone)')
  parser.add_argument('--target', type=arguments.target_velocity,
                      default=0.2,
                      help='with --energy-audit: v_t, m/s (default 0.2)')


def run(args: argparse.Namespace) -> int:
  if args.energy_audit:
    for spec in args.energy_audit:
      controller = controllers.resolve(spec)
      if args.replicates == 1:
        print(energy_audit.format_audit(spec, energy_audit.audit(
            controller.make(), args.target, seed=args.seed)))
      else:
        print(energy_audit.format_replicates(spec, energy_audit.audit_replicates(
            controller.make, args.target, args.replicates)))
    return 0
  if args.against_authors:
    out = pathlib.Path(args.out)
    sets, bands = validation.per_set(out_dir=out / 'per_set')
    tables.write_table(sets, out / 'per_set.csv')
    print('Per set (their BO\'s seeded initial points, replicated, in '
          'their velocity reading):')
    print(validation.format_per_set(bands))
    fileio.write_text(out / 'per_set_bands.md',
                      validation.format_per_set(bands) + '\n')
    if args.per_set_only:
      return 0
    table = validation.run(str(out / 'bo'))
    if table is None:
      print(f'partial BO run saved in {out / "bo"}; rerun to resume.')
      return 0
    print('\nPer band (their BO protocol on this model, fastest gaits):')
    print(validation.format_table(table))
    return 0
  if args.steps < 50 or args.gaits < 3:
    raise CommandError('--steps must be >= 50 and --gaits >= 3.')
  print(model_check.format_report(model_check.run(args.steps, args.gaits,
                                                  args.seed)))
  return 0
