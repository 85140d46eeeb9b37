"""Task registry and `load`, mirroring `dm_control.suite`.

A domain is a `dm_control.utils.containers.TaggedTasks` of task factories:
the package's own live in `snake_suite.tasks` (the module name is the
domain name), and `register_domain` adds a user's. `TaskSpec` names one
task with its kwargs, checked against the registry, so every tool can take
any registered task (`--domain`, `--task`, `--task-kwargs`).
"""

from __future__ import annotations

import collections
import dataclasses
import importlib.resources
import inspect
import json
from typing import Any

import dm_env
import numpy as np

# tracking adds its follow_* tasks to snake.SUITE when imported, wheelless
# its track_velocity_wheelless.
from snake_suite.tasks import snake, tracking, wheelless  # noqa: F401

__all__ = ['DEFAULT_DOMAIN', 'DEFAULT_TASK', 'ALL_TASKS', 'BENCHMARKING',
    'TASKS_BY_DOMAIN', 'load', 'valid_task_kwargs', 'register_domain',
    'unregister_domain', 'registered_tasks', 'TaskSpec', 'task_table',
    'format_task_table', 'REFERENCE_RESULTS_FILE']

# Domain name -> its TaggedTasks. The package's domains are the modules of
# snake_suite.tasks that define a SUITE.
_DOMAINS = {name: module.SUITE for name, module in {'snake': snake}.items()
            if hasattr(module, 'SUITE')}
_BUILTIN = frozenset(_DOMAINS)
DEFAULT_DOMAIN = 'snake'
DEFAULT_TASK = 'track_velocity'  # the paper's task.


def _get_tasks(tag: str | None) -> tuple[tuple[str, str], ...]:
  result = []
  for domain_name in sorted(_DOMAINS):
    tasks = _DOMAINS[domain_name]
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
         environment_kwargs: dict | None = None,
         visualize_reward: bool = False) -> dm_env.Environment:
  """Returns an environment from a domain name and a task name.

  Args:
    domain_name: A domain, e.g. 'snake'.
    task_name: A task of that domain, e.g. 'track_velocity'.
    task_kwargs: Keyword arguments of the task (for the snake domain's, the
      fields of its config, `snake_suite.tasks.config`), a snake `preset`
      ('bing2019', the default, or 'light') and snake constants on top of
      it (see `SnakeConfig`); each task names the ones it takes
      (`valid_task_kwargs`). A `random` entry seeds the environment: an
      int, a `numpy.random.RandomState`, or None for a random seed.
    environment_kwargs: Keyword arguments of `composer.Environment`.
    visualize_reward: dm_control's argument, accepted so that tools written
      against `dm_control.suite.load` (shimmy's registration, for one) call
      this one unchanged. dm_control tints its bodies by the reward; the
      snake has no such materials, so it changes nothing: frames and
      results are the same either way.

  Returns:
    A `dm_env.Environment`.

  Raises:
    ValueError: Unknown domain, task or keyword argument, or a
      visualize_reward that is not a bool.
  """
  if not isinstance(visualize_reward, (bool, np.bool_)):
    raise ValueError(f'visualize_reward must be True or False, got '
                     f'{visualize_reward!r}.')
  if domain_name not in _DOMAINS:
    raise ValueError(f'Unknown domain {domain_name!r}; valid domains: '
                     f'{sorted(_DOMAINS)}.')
  domain = _DOMAINS[domain_name]
  if task_name not in domain:
    raise ValueError(f'Unknown task {task_name!r} of domain {domain_name!r}; '
                     f'valid tasks: {sorted(domain)}.')
  task_kwargs = dict(task_kwargs or {})
  random = task_kwargs.pop('random', None)
  factory = domain[task_name]
  _check_kwargs(factory, task_name, task_kwargs)
  return factory(random=random, environment_kwargs=environment_kwargs,
                 **task_kwargs)


# Arguments `load` passes itself, never through task_kwargs.
_LOAD_ARGUMENTS = frozenset({'random', 'environment_kwargs'})


def valid_task_kwargs(factory) -> frozenset[str] | None:
  """The task_kwargs a task factory accepts, or None if it cannot tell.

  A factory declares them in a `valid_task_kwargs` attribute (the snake
  domain's do, from their task's config); otherwise they are its named
  parameters, unless it takes **kwargs, which could be anything.
  """
  declared = getattr(factory, 'valid_task_kwargs', None)
  if declared is not None:
    return frozenset(declared)
  parameters = inspect.signature(factory).parameters.values()
  if any(p.kind is p.VAR_KEYWORD for p in parameters):
    return None
  return frozenset(p.name for p in parameters if p.kind in (
      p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)) - _LOAD_ARGUMENTS


def _check_kwargs(factory, task_name: str, task_kwargs: dict) -> None:
  """Names the unknown keys before any model is built.

  Each task is checked against its own arguments, so tasks of one domain
  may take different ones.
  """
  valid = valid_task_kwargs(factory)
  if valid is None:
    return  # the factory raises TypeError itself.
  unknown = set(task_kwargs) - valid
  if unknown:
    raise ValueError(f'Unknown task_kwargs {sorted(unknown)} of task '
                     f'{task_name!r}; valid: {sorted(valid)}.')


def register_domain(name: str, tasks) -> None:
  """Adds a domain: a `TaggedTasks` (or a module with a `SUITE`).

  Raises:
    ValueError: `name` is taken, or `tasks` holds no task factories.
  """
  tasks = getattr(tasks, 'SUITE', tasks)
  if not isinstance(name, str) or not name:
    raise ValueError(f'a domain name must be a non-empty string, got '
                     f'{name!r}.')
  if name in _DOMAINS:
    raise ValueError(f'domain {name!r} is already registered.')
  if not hasattr(tasks, 'tagged') or not len(tasks):
    raise ValueError(f'domain {name!r} needs a non-empty '
                     'containers.TaggedTasks of task factories.')
  _DOMAINS[name] = tasks


def unregister_domain(name: str) -> None:
  """Removes a domain added by `register_domain` (not a built-in one)."""
  if name in _BUILTIN:
    raise ValueError(f'domain {name!r} is built in.')
  _DOMAINS.pop(name, None)


def registered_tasks(tag: str | None = None) -> tuple[tuple[str, str], ...]:
  """(domain, task) pairs now registered, user domains included."""
  return _get_tasks(tag)


@dataclasses.dataclass(frozen=True)
class TaskSpec:
  """One task with its kwargs, as the tools pass it around.

  Checked on creation: the domain and task must be registered and the
  kwargs known to that task (values are checked when it is built).
  """

  domain: str = DEFAULT_DOMAIN
  task: str = DEFAULT_TASK
  task_kwargs: dict[str, Any] = dataclasses.field(default_factory=dict)

  def __post_init__(self):
    if self.domain not in _DOMAINS:
      raise ValueError(f'Unknown domain {self.domain!r}; valid domains: '
                       f'{sorted(_DOMAINS)}.')
    tasks = _DOMAINS[self.domain]
    if self.task not in tasks:
      raise ValueError(f'Unknown task {self.task!r} of domain '
                       f'{self.domain!r}; valid tasks: {sorted(tasks)}.')
    kwargs = dict(self.task_kwargs)
    kwargs.pop('random', None)
    _check_kwargs(tasks[self.task], self.task, kwargs)

  @property
  def name(self) -> str:
    return f'{self.domain}/{self.task}'

  def load(self, **extra_kwargs) -> dm_env.Environment:
    """The environment, with `extra_kwargs` over the spec's task_kwargs."""
    return load(self.domain, self.task, {**self.task_kwargs, **extra_kwargs})


# One line of reference results per task, shipped beside the artefacts
# that produced them (README, "Tasks"; `reproduce --tasks all` recomputes
# them).
REFERENCE_RESULTS_FILE = 'task_references.json'


def _reference_results() -> dict[str, str]:
  resource = importlib.resources.files('snake_suite').joinpath(
      'pretrained', REFERENCE_RESULTS_FILE)
  return json.loads(resource.read_text()) if resource.is_file() else {}


def task_table() -> list[dict[str, Any]]:
  """One row per registered task: name, tags, sizes, docstring line and
  reference results ('-' where none are shipped)."""
  references = _reference_results()
  rows = []
  for domain_name, task_name in registered_tasks():
    tasks = _DOMAINS[domain_name]
    env = load(domain_name, task_name, {'random': 0})
    observation = env.observation_spec()
    name = f'{domain_name}/{task_name}'
    rows.append({
        'task': name,
        'tags': ','.join(sorted(tag for tag in tasks.tags()
                                if task_name in tasks.tagged(tag))),
        'observation_size': int(sum(np.prod(s.shape)
                                    for s in observation.values())),
        'policy_input_size': int(sum(
            np.prod(observation[k].shape)
            for k in snake.policy_observation_keys(env))),
        'action_size': int(np.prod(env.action_spec().shape)),
        'about': (inspect.getdoc(tasks[task_name]) or '').split('\n')[0],
        'reference': references.get(name, '-')})
    env.close()
  return rows


def format_task_table() -> str:
  """`task_table()` as Markdown, as `snake-suite list` prints it."""
  lines = ['| task | tags | observation (policy input) | action | about | '
           'reference results |', '|---|---|---|---|---|---|']
  lines += [f"| `{r['task']}` | {r['tags']} | {r['observation_size']} "
            f"({r['policy_input_size']}) | {r['action_size']} | {r['about']} "
            f"| {r['reference']} |" for r in task_table()]
  return '\n'.join(lines)
