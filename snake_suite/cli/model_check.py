"""`snake-suite model-check`: the evidence behind the model constants."""

from __future__ import annotations

import argparse

from snake_suite.benchmarks import model_check
from snake_suite.cli import CommandError, arguments


def add_arguments(parser: argparse.ArgumentParser) -> None:
  parser.add_argument('--against-authors', action='store_true',
                      help="run the authors' BO protocol (bands 0, 3, 4, 8; "
                           '10 + 100 evaluations; maximised velocity) and '
                           'compare with their logs')
  parser.add_argument('--out', default='runs/authors_check',
                      help='folder of the --against-authors run (resumable)')
  parser.add_argument('--steps', type=arguments.positive_int, default=600,
                      help='control steps per episode (>= 50)')
  parser.add_argument('--gaits', type=arguments.positive_int, default=16,
                      help='Table-1 gaits in the rank correlation (>= 3)')
  parser.add_argument('--seed', type=int, default=0)


def run(args: argparse.Namespace) -> int:
  if args.against_authors:
    from snake_suite.benchmarks import validation
    table = validation.run(args.out)
    if table is None:
      print(f'partial run saved in {args.out}; rerun to resume.')
      return 0
    print(validation.format_table(table))
    return 0
  if args.steps < 50 or args.gaits < 3:
    raise CommandError('--steps must be >= 50 and --gaits >= 3.')
  print(model_check.format_report(model_check.run(args.steps, args.gaits,
                                                  args.seed)))
  return 0
