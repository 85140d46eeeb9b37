"""One controller spec for every tool: `policy(timestep) -> action` by name.

    gait:OMEGA,Y,A,LAMBDA      the gait equation (A, LAMBDA in degrees);
                               `gait:...:paper` for the printed convention
    wave:H:V1,V2,...           the shaped travelling wave (`wave_gait`),
                               H harmonics, its flat parameter vector
    ppo:pretrained             the shipped PPO policy
    ppo:NAME                   a shipped variant (`ppo.shipped_variants()`)
    ppo:PATH                   a PPO checkpoint or exported policy file
    module:attribute           your own code, e.g. `mylab.gaits:wave`

For `module:attribute`, the attribute may be the policy itself (a callable
taking one timestep), a class or zero-argument factory that returns one.
A bare `pretrained` or an existing `.pt` path still mean PPO, as the
commands always accepted.

`resolve(spec)` returns a `Controller`, whose `make()` builds a fresh
policy for each episode (policies may keep state, e.g. the gait's clock).

An exception raised inside a `module:attribute` controller (its factory or
the policy itself) is the user's code failing, not this project: it comes
out as a `UserControllerError` (a ValueError, one line on the command line)
naming the spec, chained to the original for a traceback in Python.
"""

from __future__ import annotations

import dataclasses
import importlib
import inspect
import os
from typing import Any, Callable

from snake_suite.agents import gait, wave_gait

__all__ = ['KINDS', 'GAIT_FIELDS', 'ControllerUnavailableError',
    'UserControllerError', 'UserPolicy', 'Controller',
    'parse_gait', 'gait_controller', 'wave_controller', 'ppo_controller',
    'user_controller', 'resolve']

Policy = Callable[[Any], Any]
KINDS = ('gait', 'wave', 'ppo')
GAIT_FIELDS = ('omega', 'y', 'amplitude_deg', 'lambda_deg')


class ControllerUnavailableError(ValueError):
  """A spec names code that cannot be imported here: the message says why."""


class UserControllerError(ValueError):
  """A `module:attribute` controller raised: its spec and error, in a line."""


def _user_error(spec: str, stage: str, error: Exception) -> UserControllerError:
  reason = ' '.join((str(error) or '(no message)').split())
  return UserControllerError(
      f'the controller {spec} raised {type(error).__name__} {stage}: '
      f'{reason}. This is an error in that code, not in snake_suite.')


class UserPolicy:
  """A user's policy, whose exceptions name its spec (`UserControllerError`).

  A class at module level (not a closure) so that the evaluation workers
  can pickle it whenever the wrapped policy pickles.
  """

  def __init__(self, policy: Policy, spec: str):
    self.policy, self.spec = policy, spec

  def __call__(self, timestep):
    try:
      return self.policy(timestep)
    except Exception as e:  # anything the user's code raises.
      raise _user_error(self.spec, 'when called with a timestep', e) from e


@dataclasses.dataclass(frozen=True)
class Controller:
  """A named way to build a fresh policy, and what to record about it."""

  name: str  # short label: 'ppo', 'gait', or the user's attribute name.
  spec: str  # the spec it was resolved from.
  make: Callable[[], Policy]
  metadata: dict[str, Any]


def parse_gait(text: str) -> dict[str, float]:
  """'OMEGA,Y,A,LAMBDA' -> {'omega': .., 'y': .., ...}.

  Raises:
    ValueError: Not four comma-separated finite numbers.
  """
  try:
    values = [float(p) for p in text.split(',')]
  except ValueError:
    values = []
  if len(values) != len(GAIT_FIELDS) or not all(
      abs(v) < float('inf') for v in values):
    raise ValueError(f'a gait takes four numbers OMEGA,Y,A,LAMBDA (A and '
                     f'LAMBDA in degrees), got {text!r}.')
  return dict(zip(GAIT_FIELDS, values))


def gait_controller(params: dict[str, float], convention: str | None = None,
                    **metadata: Any) -> Controller:
  """The gait equation with `params` (see `parse_gait`), checked now."""
  convention = convention or gait.DEFAULT_CONVENTION
  values = tuple(params[k] for k in GAIT_FIELDS)
  gait.GaitEquation(*values, convention=convention)  # validates
  spec = 'gait:' + ','.join(f'{v:g}' for v in values)
  return Controller(
      name='gait', spec=spec,
      make=lambda: gait.GaitEquation(*values, convention=convention),
      metadata=dict(controller='gait_equation', parameters=dict(params),
                    convention=convention, **metadata))


def wave_controller(harmonics: int, parameters, **metadata: Any
                    ) -> Controller:
  """The shaped travelling wave (`wave_gait.WaveGait`), checked now."""
  vector = tuple(float(v) for v in parameters)
  wave_gait.WaveGait(vector, harmonics)  # validates
  spec = f'wave:{harmonics}:' + ','.join(repr(v) for v in vector)
  return Controller(
      name='wave', spec=spec,
      make=lambda: wave_gait.WaveGait(vector, harmonics),
      metadata=dict(controller='wave_gait', harmonics=int(harmonics),
                    parameters=list(vector), **metadata))


def _parse_wave(rest: str) -> Controller:
  """'H:V1,V2,...' -> the wave controller; ValueError on a malformed one."""
  head, sep, values = rest.partition(':')
  try:
    harmonics = int(head)
    vector = [float(v) for v in values.split(',')]
  except ValueError:
    raise ValueError(f'a wave gait is wave:H:V1,V2,... (H harmonics, then '
                     f'its parameters), got wave:{rest!r}.') from None
  if not sep:
    raise ValueError(f'a wave gait is wave:H:V1,V2,..., got wave:{rest!r}.')
  return wave_controller(harmonics, vector)


def ppo_controller(source: str) -> Controller:
  """The shipped PPO policy ('pretrained'), a shipped variant by name, or a
  checkpoint file."""
  # Local: a `ppo:` spec is the only one that needs PPO and torch (seconds
  # to import); `gait:` and `module:function` specs resolve without them.
  try:
    from snake_suite.agents import ppo
  except ImportError as e:
    raise ControllerUnavailableError(
        f'ppo:{source} needs snake_suite.agents.ppo ({e}).') from e
  variants = ppo.shipped_variants()
  if source != 'pretrained' and source not in variants and not (
      os.path.isfile(source)):
    raise FileNotFoundError(f'No PPO policy file at {source} (nor a shipped '
                            f'variant: {sorted(variants)}).')
  if source == 'pretrained':
    make, checkpoint = ppo.load_pretrained, 'pretrained'
  elif source in variants and not os.path.isfile(source):
    make = lambda: ppo.load_variant(source)
    checkpoint = f'variant {source}'
  else:
    path = os.path.abspath(source)
    make, checkpoint = (lambda: ppo.load_policy(path)), path
  return Controller(name='ppo', spec=f'ppo:{source}', make=make,
                    metadata=dict(controller='ppo', checkpoint=checkpoint))


def user_controller(module_name: str, attribute: str) -> Controller:
  """`module:attribute`: a policy, or a class / factory that makes one."""
  try:
    module = importlib.import_module(module_name)
  except ImportError as e:
    raise ControllerUnavailableError(
        f'cannot import {module_name!r} for the controller '
        f'{module_name}:{attribute} ({e}).') from e
  try:
    target = getattr(module, attribute)
  except AttributeError:
    raise ControllerUnavailableError(
        f'{module_name} has no attribute {attribute!r}.') from None
  if not callable(target):
    raise ValueError(f'{module_name}:{attribute} is a '
                     f'{type(target).__name__}, not a policy or a factory.')
  spec = f'{module_name}:{attribute}'
  if inspect.isclass(target) or _required_args(target) == 0:
    make = _checked_factory(target, spec)
  else:
    make = lambda: UserPolicy(target, spec)
  return Controller(name=attribute, spec=spec,
                    make=make, metadata=dict(controller=f'{module_name}:'
                                             f'{attribute}'))


def _required_args(function) -> int | None:
  try:
    parameters = inspect.signature(function).parameters.values()
  except (TypeError, ValueError):
    return None
  return sum(p.default is p.empty and p.kind in (p.POSITIONAL_ONLY,
                                                 p.POSITIONAL_OR_KEYWORD)
             for p in parameters)


def _checked_factory(factory, spec: str) -> Callable[[], Policy]:
  def make() -> Policy:
    try:
      policy = factory()
    except Exception as e:  # the user's factory failed.
      raise _user_error(spec, 'when called to make a policy', e) from e
    if not callable(policy):
      raise UserControllerError(
          f'{spec}() returned a {type(policy).__name__}, not a '
          'policy(timestep) -> action callable.')
    return UserPolicy(policy, spec)
  return make


def resolve(spec: str) -> Controller:
  """The controller a spec names (see the module docstring).

  Raises:
    ValueError: A malformed spec or gait parameters out of range.
    FileNotFoundError: A PPO file that does not exist.
    ControllerUnavailableError: A module that cannot be imported.
  """
  if not isinstance(spec, str) or not spec.strip():
    raise ValueError(f'empty controller spec {spec!r}; use gait:..., '
                     'ppo:pretrained, ppo:PATH or module:attribute.')
  spec = spec.strip()
  if spec == 'pretrained' or (spec.endswith('.pt') and ':' not in spec):
    return ppo_controller(spec)
  kind, sep, rest = spec.partition(':')
  if not sep or not rest:
    raise ValueError(f'controller spec {spec!r} is not KIND:VALUE; use '
                     'gait:OMEGA,Y,A,LAMBDA, ppo:pretrained, ppo:PATH or '
                     'module:attribute.')
  if kind == 'gait':
    values, _, convention = rest.partition(':')
    return gait_controller(parse_gait(values), convention or None)
  if kind == 'wave':
    return _parse_wave(rest)
  if kind == 'ppo':
    return ppo_controller(rest)
  return user_controller(kind, rest)
