"""`snake-suite`: a thin command-line shell over the library.

One module per command under `snake_suite/cli/`, each with `HELP`,
`add_arguments(parser)` and `run(args) -> int`. Only the command being run
is imported, so `snake-suite demo` never loads torch, rerun or matplotlib;
`--help` lists the commands from the table below without importing any.

Expected failures (bad flags, missing or corrupt files, unusable folders)
end with one line `snake-suite: error: ...` and exit code 2. Anything else
is a bug and keeps its traceback, with a line asking to report it.
"""

from __future__ import annotations

import argparse
import importlib
import os
import re
import sys
import traceback

from snake_suite.utils import fileio

# command -> (module under snake_suite.cli, one-line help). The order is the
# order `--help` lists them in.
COMMANDS: dict[str, tuple[str, str]] = {
    'list': ('list_tasks', 'the registered tasks with their sizes'),
    'demo': ('demo', 'run one short gait-equation episode; print speed and '
                     'power'),
    'evaluate': ('evaluate', "evaluate a controller at the paper's 46 "
                             'target velocities; Figures 3 and 5'),
    'replay': ('replay', 'record episodes of controllers to Rerun, a video '
                         'or a montage'),
    'reproduce': ('reproduce', "reproduce the paper's comparison, claims "
                               'and figures'),
    'replicates': ('replicates', 'the comparison and claims on replicate '
                                 'episodes, with confidence intervals '
                                 '(resumable)'),
    'robustness': ('robustness', 'the controllers on changed robots: '
                                 'friction, mass, a locked joint'),
    'grid-search': ('grid_search', "grid search over the gait equation's "
                                   'Table 1 (resumable)'),
    'bayesopt': ('bayesopt', 'Bayesian optimisation of the gait equation '
                             'per omega band (resumable)'),
    'wave-search': ('wave_search', 'CMA-ES over the shaped wave gait: '
                                   'least power at a tracked speed '
                                   '(resumable)'),
    'frontier': ('frontier', 'every controller against the power floor at '
                             'five targets, with intervals (no simulation)'),
    'train': ('train', 'train the PPO gait controller (resumable)'),
    'figure4': ('figure4', "the paper's Figure 4: power against velocity "
                           'of the grid search and BO'),
    'model-check': ('model_check', 'timestep convergence, wheel slip and '
                                   "ground contact; or the authors' check"),
    'bench': ('bench', 'speed benchmarks: env, grid, ppo, record, vector; '
                       'versions (the claims under this MuJoCo)'),
}

REPORT_LINE = ('This is a bug in snake_suite; please report it with the '
               'command line and the traceback above.')


class CommandError(ValueError):
  """An expected failure of a command: printed as one line, exit code 2."""


def command_module(name: str):
  """The module of command `name`, imported now."""
  return importlib.import_module(f'snake_suite.cli.{COMMANDS[name][0]}')


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
  """The parser; only `command`'s arguments are defined (and imported)."""
  parser = argparse.ArgumentParser(
      prog='snake-suite',
      description='Energy-efficient slithering gaits for a wheeled snake '
                  '(Bing et al., IJCAI 2019).')
  subparsers = parser.add_subparsers(dest='command', metavar='COMMAND')
  for name, (_, help_text) in COMMANDS.items():
    sub = subparsers.add_parser(name, help=help_text, description=help_text)
    if name == command:
      module = command_module(name)
      module.add_arguments(sub)
      sub.set_defaults(func=module.run)
  return parser


def _requested_command(argv: list[str]) -> str | None:
  for arg in argv:
    if not arg.startswith('-'):
      return arg if arg in COMMANDS else None
  return None


def expected_errors() -> tuple[type[BaseException], ...]:
  """Failures a user can cause and fix, reported without a traceback."""
  errors: list[type[BaseException]] = [CommandError, ValueError, OSError]
  # Libraries' own error types, where they are already loaded (importing
  # them here would defeat the lazy imports).
  for module, name in (('optuna.exceptions', 'OptunaError'),
                       ('sqlalchemy.exc', 'SQLAlchemyError'),
                       ('pandas.errors', 'ParserError'),
                       ('pandas.errors', 'EmptyDataError'),
                       ('zlib', 'error'), ('gzip', 'BadGzipFile'),
                       ('pickle', 'UnpicklingError'),
                       ('json', 'JSONDecodeError')):
    loaded = sys.modules.get(module)
    if loaded is not None and hasattr(loaded, name):
      errors.append(getattr(loaded, name))
  return tuple(errors)


def main(argv: list[str] | None = None) -> int:
  argv = list(sys.argv[1:] if argv is None else argv)
  command = _requested_command(argv)
  try:
    parser = build_parser(command)
  except KeyboardInterrupt:  # Ctrl-C while the command's modules import.
    print(f"snake-suite{' ' + command if command else ''}: interrupted.",
          file=sys.stderr)
    return 130
  args = parser.parse_args(argv)
  if not getattr(args, 'func', None):
    parser.print_help()
    return 2
  try:
    return int(args.func(args) or 0)
  except KeyboardInterrupt:
    print(f'snake-suite {args.command}: interrupted.', file=sys.stderr)
    return 130
  except expected_errors() as e:
    print(f'snake-suite: error: {args.command}: {_describe(e)}',
          file=sys.stderr)
    return 2
  except Exception:
    traceback.print_exc()
    print(REPORT_LINE, file=sys.stderr)
    return 1


def _describe(error: BaseException) -> str:
  """One line: the message, and the file an OSError is about."""
  if isinstance(error, OSError) and error.filename:
    if (isinstance(error, FileExistsError) and
        os.path.lexists(error.filename) and not os.path.isdir(
            error.filename)):
      # makedirs met a file where a folder of the path should be.
      return f'{error.filename} is a file, where a folder is needed'
    return f'{error.strerror or error}: {_destination(error.filename)}'
  return ' '.join((str(error) or type(error).__name__).split())


def _destination(filename) -> str:
  """The file the user named, where an OSError names its temporary file.

  `fileio.atomic_path` writes `DIR/NAME` through `DIR/.NAME.XXXXXXXX.tmp`;
  the user gave DIR/NAME (`--save`, `--out`), so that is the culprit.
  """
  path = os.fsdecode(filename) if isinstance(filename, (str, bytes,
                                                        os.PathLike)) else (
      str(filename))
  folder, name = os.path.split(path)
  match = re.fullmatch(r'\.(.+)\.[A-Za-z0-9_]{8}' + re.escape(
      fileio.TMP_SUFFIX), name)
  if not match:
    return path
  return (f'{os.path.join(folder, match.group(1))} (writing its temporary '
          f'file {name})')


if __name__ == '__main__':
  sys.exit(main())
