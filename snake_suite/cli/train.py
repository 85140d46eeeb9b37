"""`snake-suite train --out DIR`: PPO on a snake task, resumable.

One flag per `PPOConfig` field (`--learning-rate`), documented by the
docstring under the field, as CleanRL's `Args`. A flag left out keeps the
field's default on a fresh run and the saved value on resume.
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import inspect
import json
import shlex
import sys

from snake_suite.agents import ppo
from snake_suite.cli import CommandError, arguments


def field_docs(cls) -> dict[str, str]:
  """The docstring under each dataclass field (CleanRL's Args style)."""
  tree = ast.parse(inspect.getsource(cls))
  body = tree.body[0].body
  docs = {}
  for node, following in zip(body, body[1:]):
    if (isinstance(node, ast.AnnAssign) and isinstance(following, ast.Expr)
        and isinstance(following.value, ast.Constant)):
      docs[node.target.id] = following.value.value
  return docs


def _parse_bool(text: str) -> bool:
  if text.lower() in ('1', 'true', 'yes', 'on'):
    return True
  if text.lower() in ('0', 'false', 'no', 'off'):
    return False
  raise argparse.ArgumentTypeError(f'expected true/false, got {text!r}')


def _parse_optional_float(text: str) -> float | None:
  return None if text.lower() == 'none' else arguments.finite_float(text)


def _parse_optional_str(text: str) -> str | None:
  return None if text.lower() == 'none' else text


def _parse_ints(text: str) -> tuple[int, ...]:
  return tuple(arguments.positive_int(p) for p in text.split(','))


# Field type (as written in PPOConfig) -> argparse type. Ranges are checked
# by PPOConfig itself, so the API and the CLI refuse the same values.
_PARSERS = {'int': int, 'float': arguments.finite_float, 'bool': _parse_bool,
            'float | None': _parse_optional_float,
            'tuple[int, ...]': _parse_ints,
            'tuple[float, ...]': arguments.positive_float_list,
            'str': str, 'str | None': _parse_optional_str,
            'dict': arguments.json_object}


def add_config_arguments(parser: argparse.ArgumentParser) -> None:
  """One flag per PPOConfig field (`--learning-rate`), default = unset."""
  docs = field_docs(ppo.PPOConfig)
  for f in dataclasses.fields(ppo.PPOConfig):
    # A mutable default (task_kwargs' dict) comes from its factory: f.default
    # is then dataclasses.MISSING, which would print as an object's repr.
    default = (f.default_factory() if f.default is dataclasses.MISSING
               else f.default)
    shown = json.dumps(default) if isinstance(default, dict) else default
    parser.add_argument('--' + f.name.replace('_', '-'), dest=f.name,
                        type=_PARSERS[f.type], default=None,
                        help=f'{docs.get(f.name, "")} (default: {shown})')


def config_from_args(args: argparse.Namespace):
  """(PPOConfig, the explicitly set fields) from parsed flags.

  Raises:
    ValueError: A field out of its range (the message names the flag).
  """
  overrides = {f.name: getattr(args, f.name)
               for f in dataclasses.fields(ppo.PPOConfig)
               if getattr(args, f.name, None) is not None}
  return ppo.PPOConfig(**overrides), overrides


def add_arguments(parser: argparse.ArgumentParser) -> None:
  parser.description = ("Train PPO on snake/track_velocity with the paper's "
                        'schedule. Rerun with the same --out to resume.')
  parser.add_argument('--out', required=True, type=arguments.output_folder,
                      help='run folder')
  parser.add_argument('--quiet', action='store_true', help='no progress bar')
  parser.add_argument('--tensorboard', action='store_true',
                      help='also log every update to OUT/tensorboard with '
                           "CleanRL's tags (needs `pip install tensorboard`)")
  add_config_arguments(parser)


def run(args: argparse.Namespace) -> int:
  config, overrides = config_from_args(args)
  command = 'snake-suite ' + ' '.join(shlex.quote(a) for a in sys.argv[1:])
  if args.tensorboard and (problem := ppo.train.tensorboard_problem()):
    raise CommandError(problem)
  trainer = ppo.train.run(config, args.out, overrides,
                          progress=not args.quiet, command=command,
                          tensorboard=args.tensorboard)
  print(json.dumps(ppo.train.log_summary(trainer.log), indent=2))
  return 0
