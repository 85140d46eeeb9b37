"""The flags `grid-search` and `bayesopt` share: protocol and executor.

A module of its own because its defaults come from the gait engine and the
search: every other command imports `cli.arguments`, and would otherwise
load them (and scipy) for nothing.
"""

from __future__ import annotations

import argparse

from snake_suite.agents import gait, gait_engine, search
from snake_suite.cli import arguments
from snake_suite.protocol import evaluation


def add_search_arguments(parser: argparse.ArgumentParser) -> None:
  """What `grid-search` and `bayesopt` share: protocol and executor."""
  parser.add_argument('--out', required=True, type=arguments.output_folder,
                      help='output folder')
  parser.add_argument('--steps', type=arguments.episode_steps,
                      default=evaluation.EPISODE_STEPS,
                      help='control steps per evaluation (at most '
                           f'{arguments.MAX_EPISODE_STEPS})')
  parser.add_argument('--skip', type=arguments.non_negative_int,
                      default=evaluation.SKIP_STEPS,
                      help='leading steps left out')
  parser.add_argument('--seed', type=int, default=0)
  parser.add_argument('--threads', type=arguments.positive_int,
                      default=gait_engine.DEFAULT_THREADS,
                      help='rollout threads (local) or local Ray CPUs')
  parser.add_argument('--executor', choices=search.EXECUTORS, default='local')
  parser.add_argument('--address', default=None,
                      help='address of a running Ray cluster (with '
                           '--executor ray only; refused otherwise)')
  parser.add_argument('--no-progress', action='store_true',
                      help='hide the progress bar')
  parser.add_argument('--convention', choices=gait.CONVENTIONS,
                      default=gait.DEFAULT_CONVENTION,
                      help="gait equation: the authors' code (default) or "
                           'the printed equation')
  parser.add_argument('--task-kwargs', type=arguments.task_kwargs_object,
                      default={}, metavar='JSON',
                      help='task or snake constants of the searched robot, '
                           'e.g. \'{"n_modules": 12}\' (the gait engine runs '
                           'the velocity task)')
