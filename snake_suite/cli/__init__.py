"""`snake-suite`: a thin command-line shell over the library.

Each command lives in the module that holds its library code and registers
itself through an `add_subparser(subparsers)` function that sets
`func(args) -> int` as the parser default.
"""

from __future__ import annotations

import argparse
import importlib
import sys

# Modules that contribute a subcommand, in the order `--help` lists them.
_COMMAND_MODULES = (
    'snake_suite.cli.demo',
    'snake_suite.benchmarks.env_speed',
    'snake_suite.benchmarks.model_check',
    'snake_suite.reporting.reproduce',
    'snake_suite.agents.gait_engine',
    'snake_suite.agents.search',
    'snake_suite.agents.bayesopt',
    'snake_suite.reporting.figures',
    'snake_suite.reporting.replay',
    'snake_suite.agents.ppo.train',
    'snake_suite.reporting.ppo_report',
    'snake_suite.benchmarks.ppo_speed',
)


def build_parser() -> argparse.ArgumentParser:
  parser = argparse.ArgumentParser(
      prog='snake-suite',
      description='Energy-efficient slithering gaits for a wheeled snake '
                  '(Bing et al., IJCAI 2019).')
  subparsers = parser.add_subparsers(dest='command', metavar='COMMAND')
  for name in _COMMAND_MODULES:
    importlib.import_module(name).add_subparser(subparsers)
  return parser


def main(argv: list[str] | None = None) -> int:
  parser = build_parser()
  args = parser.parse_args(argv)
  if not getattr(args, 'func', None):
    parser.print_help()
    return 2
  try:
    return int(args.func(args) or 0)
  except (ValueError, FileNotFoundError) as e:
    print(f'snake-suite {args.command}: error: {e}', file=sys.stderr)
    return 2


if __name__ == '__main__':
  sys.exit(main())
