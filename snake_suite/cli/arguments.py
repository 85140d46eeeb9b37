"""Argument types shared by the commands, validated where they are parsed.

argparse turns the `ArgumentTypeError` these raise into a usage line that
names the flag, with exit code 2, before any work starts.
"""

from __future__ import annotations

import argparse
import json
import math
import os
from typing import Callable

from snake_suite import suite


def _number(text: str, cast: Callable[[str], float]) -> float:
  try:
    return cast(text)
  except ValueError:
    raise argparse.ArgumentTypeError(f'not a number: {text!r}') from None


# Upper bounds where a huge value can only be a typo and would not fail but
# run for ever. Episodes: 100 times the protocol's 1000 steps (83 minutes of
# simulated time at the 50 ms control step). Target velocities: 1 m/s, three
# times the fastest any gait of the shipped grid and BO tables reaches
# (0.33 and 0.39 m/s), four times the paper's fastest target (0.25 m/s).
MAX_EPISODE_STEPS = 100_000
MAX_TARGET_VELOCITY = 1.0


def positive_int(text: str) -> int:
  """An integer >= 1 (counts, steps, workers)."""
  value = int(_number(text, int))
  if value < 1:
    raise argparse.ArgumentTypeError(f'must be >= 1, got {value}')
  return value


def episode_steps(text: str) -> int:
  """Control steps of an episode: in [1, MAX_EPISODE_STEPS]."""
  value = positive_int(text)
  if value > MAX_EPISODE_STEPS:
    raise argparse.ArgumentTypeError(
        f'must be <= {MAX_EPISODE_STEPS} (MAX_EPISODE_STEPS, 100 times the '
        f"protocol's episode), got {value}")
  return value


def target_velocity(text: str) -> float:
  """A target velocity in m/s: in (0, MAX_TARGET_VELOCITY]."""
  value = positive_float(text)
  if value > MAX_TARGET_VELOCITY:
    raise argparse.ArgumentTypeError(
        f'must be <= {MAX_TARGET_VELOCITY:g} m/s (MAX_TARGET_VELOCITY: no '
        f'gait of the shipped tables reaches 0.4 m/s), got {value:g}')
  return value


def target_velocity_list(text: str) -> tuple[float, ...]:
  """Comma-separated target velocities, each as `target_velocity`."""
  values = positive_float_list(text)
  for part in text.split(','):
    target_velocity(part)
  return values


def non_negative_int(text: str) -> int:
  value = int(_number(text, int))
  if value < 0:
    raise argparse.ArgumentTypeError(f'must be >= 0, got {value}')
  return value


def finite_float(text: str) -> float:
  value = float(_number(text, float))
  if not math.isfinite(value):
    raise argparse.ArgumentTypeError(f'must be finite, got {text!r}')
  return value


def positive_float(text: str) -> float:
  value = finite_float(text)
  if value <= 0:
    raise argparse.ArgumentTypeError(f'must be > 0, got {value:g}')
  return value


def unit_interval(text: str) -> float:
  """A value in (0, 1], such as a discount or GAE lambda."""
  value = finite_float(text)
  if not 0 < value <= 1:
    raise argparse.ArgumentTypeError(f'must lie in (0, 1], got {value:g}')
  return value


def float_list(text: str, *, positive: bool = False) -> tuple[float, ...]:
  """Comma-separated finite numbers: non-empty, no duplicates."""
  parts = [p.strip() for p in text.split(',')]
  if not text.strip() or any(not p for p in parts):
    raise argparse.ArgumentTypeError(
        f'expected comma-separated numbers, got {text!r}')
  values = tuple(positive_float(p) if positive else finite_float(p)
                 for p in parts)
  if len(set(values)) != len(values):
    raise argparse.ArgumentTypeError(f'duplicate values in {text!r}')
  return values


def positive_float_list(text: str) -> tuple[float, ...]:
  return float_list(text, positive=True)


def int_list(text: str) -> tuple[int, ...]:
  """Comma-separated integers >= 0: non-empty, no duplicates."""
  parts = [p.strip() for p in text.split(',')]
  if not text.strip() or any(not p for p in parts):
    raise argparse.ArgumentTypeError(
        f'expected comma-separated integers, got {text!r}')
  values = tuple(non_negative_int(p) for p in parts)
  if len(set(values)) != len(values):
    raise argparse.ArgumentTypeError(f'duplicate values in {text!r}')
  return values


def json_object(text: str) -> dict:
  """A JSON object, e.g. --task-kwargs '{"n_modules": 12}'."""
  try:
    value = json.loads(text)
  except json.JSONDecodeError as e:
    raise argparse.ArgumentTypeError(f'not JSON ({e.msg}): {text!r}') from None
  if not isinstance(value, dict):
    raise argparse.ArgumentTypeError(f'expected a JSON object, got {text!r}')
  return value


def task_kwargs_object(text: str) -> dict:
  """--task-kwargs: a JSON object without 'random'.

  The commands seed the environment themselves (from --seed, or the
  searches' protocol), overwriting any 'random' entry: it would be
  silently ignored, so it is refused.
  """
  value = json_object(text)
  if 'random' in value:
    raise argparse.ArgumentTypeError(
        "'random' is the environment's seed, which the command sets itself: "
        'drop it from --task-kwargs (use --seed where the command has it)')
  return value


def _writable_place(text: str, path: str) -> None:
  """Raises ArgumentTypeError unless `path` could be created or written."""
  parent = path
  while not os.path.lexists(parent):
    parent = os.path.dirname(parent)
  if not os.path.isdir(parent):
    raise argparse.ArgumentTypeError(f'{text} lies under the file {parent}, '
                                     'not a folder')
  if not os.access(parent, os.W_OK | os.X_OK):
    raise argparse.ArgumentTypeError(f'{text} cannot be written: {parent} is '
                                     'not writable')


def output_folder(text: str) -> str:
  """A folder a command creates or writes into, checked before any work.

  Refuses an empty path, a file, a path under a file and one whose nearest
  existing folder is not writable; the folder itself is made later.
  """
  if not text.strip():
    raise argparse.ArgumentTypeError('empty path')
  path = os.path.abspath(text)
  if os.path.exists(path) and not os.path.isdir(path):
    raise argparse.ArgumentTypeError(f'{text} is a file, not a folder')
  _writable_place(text, path)
  return text


def output_file(text: str) -> str:
  """A file a command writes (or a path stem such as figure4's --out)."""
  if not text.strip():
    raise argparse.ArgumentTypeError('empty path')
  path = os.path.abspath(text)
  if os.path.isdir(path):
    raise argparse.ArgumentTypeError(f'{text} is a folder, not a file')
  _writable_place(text, os.path.dirname(path))
  return text


def add_task_arguments(parser: argparse.ArgumentParser) -> None:
  """--domain, --task and --task-kwargs: which environment a tool uses."""
  parser.add_argument('--domain', default=suite.DEFAULT_DOMAIN,
                      help=f'suite domain (default {suite.DEFAULT_DOMAIN})')
  parser.add_argument('--task', default=suite.DEFAULT_TASK,
                      help=f'task of the domain (default {suite.DEFAULT_TASK};'
                           ' `snake-suite list` shows them all)')
  parser.add_argument('--task-kwargs', type=task_kwargs_object, default={},
                      metavar='JSON',
                      help='task or snake constants as a JSON object, e.g. '
                           '\'{"preset": "light"}\'')


def task_spec(args: argparse.Namespace):
  """The `suite.TaskSpec` the task flags name, checked against the registry."""
  return suite.TaskSpec(args.domain, args.task, dict(args.task_kwargs))
