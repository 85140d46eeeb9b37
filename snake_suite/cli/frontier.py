"""`snake-suite frontier --out DIR`: every controller against the power
floor at the five targets, with intervals (`experiments.frontier`).

Reads per-replicate rows only (nothing is simulated): the shipped ones by
default, finished wave-search runs with `--wave-run`, and any controller's
rows (e.g. a `snake-suite replicates` run's policy rows) with `--rows`."""

from __future__ import annotations

import argparse
import pathlib

from snake_suite.cli import arguments
from snake_suite.experiments import frontier


def rows_argument(text: str) -> tuple[str, str, str]:
  """FAMILY:NAME=FILE -> (family, name, file)."""
  head, sep, path = text.partition('=')
  family, colon, name = head.partition(':')
  families = [f for f in frontier.FAMILIES if f != 'envelope']
  if not (sep and colon and name and path) or family not in families:
    raise argparse.ArgumentTypeError(
        f'expected FAMILY:NAME=FILE with FAMILY one of {families}, got '
        f'{text!r}.')
  return family, name, path


def add_arguments(parser: argparse.ArgumentParser) -> None:
  parser.add_argument('--out', required=True, type=arguments.output_folder,
                      help='folder for frontier.csv, frontier_best.csv, '
                           'frontier.md and the figure')
  parser.add_argument('--wave-run', action='append', default=[],
                      metavar='DIR',
                      help='a finished `wave-search` run folder, one per '
                           'target (repeat); replaces the shipped CMA-ES '
                           'rows')
  parser.add_argument('--rows', action='append', default=[],
                      type=rows_argument, metavar='FAMILY:NAME=FILE',
                      help="a controller's per-replicate rows at the "
                           'targets (repeat), e.g. lagrangian:lagr1='
                           'runs/rep/policies/lagr1/rows.csv; replaces a '
                           'shipped controller of the same name')
  parser.add_argument('--targets', type=arguments.target_velocity_list,
                      default=frontier.TARGETS,
                      help='target velocities (default: 0.05,...,0.25)')


def run(args: argparse.Namespace) -> int:
  controllers, missing = frontier.load_controllers(args.wave_run, args.rows)
  for name in missing:
    print(f'not shipped, left out: {name}')
  table, winners = frontier.write_report(args.out, controllers,
                                         targets=args.targets)
  print((pathlib.Path(args.out) / 'frontier.md').read_text(), end='')
  return 0
