"""`snake-suite figure4`: the paper's Figure 4 from grid and BO tables."""

from __future__ import annotations

import argparse

from snake_suite.cli import arguments
from snake_suite.protocol import tables
from snake_suite.protocol.envelope import DEFAULT_BINS
from snake_suite.visualisation import figures


def add_arguments(parser: argparse.ArgumentParser) -> None:
  parser.add_argument('--grid', help='grid table (default: shipped)')
  parser.add_argument('--bayesopt', help='BO table (default: shipped)')
  parser.add_argument('--bins', type=arguments.positive_int,
                      default=DEFAULT_BINS)
  parser.add_argument('--out', default='docs/figure4', type=arguments.output_file,
                      help='output path without extension')


def run(args: argparse.Namespace) -> int:
  grid = tables.table_or_shipped(args.grid, 'grid')
  bayesopt = tables.table_or_shipped(args.bayesopt, 'bayesopt')
  for path in figures.save_figure(figures.figure4(grid, bayesopt, args.bins),
                                  args.out):
    print(path)
  return 0
