"""`snake-suite list`: the registered tasks, from the registry."""

from __future__ import annotations

import argparse

from snake_suite import suite


def add_arguments(parser: argparse.ArgumentParser) -> None:
  del parser  # no options


def run(args: argparse.Namespace) -> int:
  del args
  print(suite.format_task_table())
  return 0
