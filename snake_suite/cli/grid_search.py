"""`snake-suite grid-search --out DIR`: the gait equation's Table 1 grid."""

from __future__ import annotations

import argparse
import os

from snake_suite.agents import gait, gait_engine, search
from snake_suite.cli import arguments, search_arguments


def add_arguments(parser: argparse.ArgumentParser) -> None:
  search_arguments.add_search_arguments(parser)
  parser.add_argument('--chunk-size', type=arguments.positive_int,
                      default=gait_engine.DEFAULT_CHUNK,
                      help='parameter sets per chunk file')
  for name, flag in (('omega', '--omega'), ('y', '--y'),
                     ('amplitude_deg', '--amplitude'),
                     ('lambda_deg', '--lambda')):
    parser.add_argument(flag, dest=name, type=arguments.float_list,
                        default=None,
                        help=f'comma-separated {name} values (default: '
                             "the convention's Table 1)")
  parser.add_argument('--max-chunks', type=arguments.positive_int,
                      default=None,
                      help='stop after this many chunks (resume later)')


def run(args: argparse.Namespace) -> int:
  grid = gait.GRID_VALUES[args.convention]
  values = {name: (getattr(args, name) or grid[name])
            for name in gait.PARAMETERS}
  table = search.grid_search(
      args.out, values=values, convention=args.convention, steps=args.steps,
      skip=args.skip, seed=args.seed, chunk_size=args.chunk_size,
      nthread=args.threads, executor=args.executor, address=args.address,
      task_kwargs=args.task_kwargs or None, progress=not args.no_progress,
      max_chunks=args.max_chunks)
  if table is None:
    print(f'partial run saved in {args.out}; rerun the same command to '
          'resume.')
    return 0
  print(f'{len(table)} sets ({int(table.diverged.sum())} diverged) -> '
        f'{os.path.join(args.out, search.GRID_TABLE)}')
  return 0
