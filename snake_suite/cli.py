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
    'snake_suite.demo',
    'snake_suite.bench',
    'snake_suite.model_check',
    'snake_suite.reproduce',
    'snake_suite.batched',
    'snake_suite.agents.search',
    'snake_suite.agents.bayesopt',
    'snake_suite.figures',
    'snake_suite.replay',
    'snake_suite.agents.ppo_train',
    'snake_suite.ppo_eval',
    'snake_suite.ppo_bench',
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
