"""Task registry and `load`, mirroring `dm_control.suite`.

Every module of this package that defines a `SUITE` (a
`dm_control.utils.containers.TaggedTasks`) is a domain; its name is the
module name.
"""

from __future__ import annotations

import collections
import inspect

import dm_env

from snake_suite.tasks import snake

_DOMAINS = {name: module for name, module in {'snake': snake}.items()
            if hasattr(module, 'SUITE')}


def _get_tasks(tag: str | None) -> tuple[tuple[str, str], ...]:
  result = []
  for domain_name in sorted(_DOMAINS):
    tasks = _DOMAINS[domain_name].SUITE
    tasks = tasks if tag is None else tasks.tagged(tag)
    result.extend((domain_name, task_name) for task_name in tasks.keys())
  return tuple(result)


def _by_domain(tasks) -> dict[str, tuple[str, ...]]:
  result = collections.defaultdict(list)
  for domain_name, task_name in tasks:
    result[domain_name].append(task_name)
  return {k: tuple(v) for k, v in result.items()}


ALL_TASKS = _get_tasks(tag=None)
BENCHMARKING = _get_tasks('benchmarking')
TASKS_BY_DOMAIN = _by_domain(ALL_TASKS)


def load(domain_name: str, task_name: str, task_kwargs: dict | None = None,
         environment_kwargs: dict | None = None) -> dm_env.Environment:
  """Returns an environment from a domain name and a task name.

  Args:
    domain_name: A domain, e.g. 'snake'.
    task_name: A task of that domain, e.g. 'track_velocity'.
    task_kwargs: Keyword arguments of the task (see `TrackVelocity`), a snake
      `preset` ('bing2019', the default, or 'light') and snake constants on
      top of it (see `SnakeConfig`). A `random` entry seeds the environment:
      an int, a `numpy.random.RandomState`, or None for a random seed.
    environment_kwargs: Keyword arguments of `composer.Environment`.

  Returns:
    A `dm_env.Environment`.

  Raises:
    ValueError: Unknown domain, task or keyword argument.
  """
  if domain_name not in _DOMAINS:
    raise ValueError(f'Unknown domain {domain_name!r}; valid domains: '
                     f'{sorted(_DOMAINS)}.')
  domain = _DOMAINS[domain_name]
  if task_name not in domain.SUITE:
    raise ValueError(f'Unknown task {task_name!r} of domain {domain_name!r}; '
                     f'valid tasks: {sorted(domain.SUITE)}.')
  task_kwargs = dict(task_kwargs or {})
  random = task_kwargs.pop('random', None)
  _check_kwargs(task_kwargs)
  return domain.SUITE[task_name](random=random,
                                 environment_kwargs=environment_kwargs,
                                 **task_kwargs)


def _check_kwargs(task_kwargs: dict) -> None:
  """Names the unknown keys before any model is built."""
  valid = set(inspect.signature(snake.TrackVelocity.__init__).parameters)
  valid |= set(snake.SNAKE_KWARGS)
  valid -= {'self'}
  unknown = set(task_kwargs) - valid
  if unknown:
    raise ValueError(f'Unknown task_kwargs {sorted(unknown)}; valid: '
                     f'{sorted(valid)}.')
