"""A thin Gymnasium view of the snake tasks (optional: `pip install gymnasium`).

    import gymnasium
    import snake_suite.wrappers.gym_env  # registers the SnakeSuite/... ids
    env = gymnasium.make('SnakeSuite/TrackVelocity-v0', target_velocity=0.15,
                         render_mode='rgb_array')
    obs, info = env.reset(seed=0)
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    frame = env.render()  # (240, 320, 3) uint8, from a camera tracking the snake

Every suite task has an id (`ENV_IDS`): `SnakeSuite/` plus the task name
in CamelCase, `-v0`. Importing this module registers them (Gymnasium >= 1.0
has no plugin entry points), and `gymnasium.make('snake_suite.wrappers.
gym_env:SnakeSuite/TrackVelocity-v0')` imports it for you. Keyword
arguments of `make` and `make_vec` are the task's kwargs (or a
`task_kwargs` dict), `render_mode`, `width` and `height`; unknown ones
raise `ValueError` naming the valid ones. `make_vec` builds the fast
`gym_vector.SnakeGymVectorEnv` (its `vector_entry_point`) unless
`vectorization_mode='sync'` or `'async'` is asked for. The version suffix
is `ID_VERSION`: a change that alters results (a model constant, the
reward, the observation) bumps it, as Gymnasium's own ids do.

`SnakeGymEnv(config)` with one dict (RLlib's and Ray Tune's env-creator
signature; an RLlib `EnvContext` is a dict) takes the same names as keys.

Observations are the task's policy input (`snake.policy_observation_keys`:
the paper's 26 values for the velocity tasks, 28 with the target's bearing
and distance for the tracking tasks), as float32 in an unbounded Box; actions are the 8 servo targets in a
[-1.5, 1.5] Box. dm_env's time-limit end (LAST with discount 1) becomes
`truncated=True, terminated=False`, so Gymnasium libraries bootstrap it as
they should; LAST with discount 0 would be `terminated=True`. `info` holds
the step's `velocity` (m/s), `power` (W) and `target_velocity` (m/s).

The task picks each episode's target itself, from its task_kwargs
(`target_velocity`, or `schedule` with `warmup_episodes` and
`warmup_velocity`); copy `i` of `n` vectorised copies follows PPO's global
schedule with `task_kwargs=ppo.workers.TargetSchedule().task_kwargs(i, n)`.

`render_mode='rgb_array'` renders the current state offscreen from
`rendering.tracking_camera` (no camera is added to the model: see
`visualisation/rendering.py`); it needs OpenGL (`MUJOCO_GL=egl` headless) and
raises `rendering.RenderingUnavailableError` saying what to install where
none works. `close()` may be called any number of times.
"""

from __future__ import annotations

from typing import Any, Mapping

import numpy as np

try:
  import gymnasium as gym
  from gymnasium import spaces
except ImportError as e:  # pragma: no cover - depends on the installation
  raise ImportError(
      'snake_suite.wrappers.gym_env needs gymnasium; install it with '
      '`pip install snake-suite[gym]` (or `pip install gymnasium`).') from e

from snake_suite import suite
from snake_suite.tasks import snake
from snake_suite.visualisation import rendering

__all__ = ['SnakeGymEnv', 'ENV_IDS', 'ID_NAMESPACE', 'ID_VERSION',
           'RENDER_MODES', 'env_id', 'register_envs']

ID_NAMESPACE = 'SnakeSuite'
# Bump when a change alters what an id simulates or rewards (Gymnasium's
# convention: Ant-v4 -> Ant-v5), so results quoted with an id stay true.
ID_VERSION = 0
RENDER_MODES = ('rgb_array',)
# Constructor arguments that are not task kwargs (the config dict's keys).
_OWN_ARGUMENTS = ('domain_name', 'task_name', 'task_kwargs', 'render_mode',
                  'width', 'height')


def env_id(domain_name: str, task_name: str) -> str:
  """The Gymnasium id of a suite task, e.g. 'SnakeSuite/TrackVelocity-v0'.

  The default domain's tasks take the bare namespace; another registered
  domain's are prefixed with its CamelCase name ('SnakeSuite/MySnake...').
  """
  camel = lambda name: ''.join(part.capitalize() for part in name.split('_'))
  prefix = '' if domain_name == suite.DEFAULT_DOMAIN else camel(domain_name)
  return f'{ID_NAMESPACE}/{prefix}{camel(task_name)}-v{ID_VERSION}'


def register_envs() -> dict[str, tuple[str, str]]:
  """Registers an id for every registered suite task; returns id -> task.

  Idempotent: ids already registered are left alone, so calling it again
  after `suite.register_domain` adds only the new domain's tasks.
  """
  ids = {}
  for domain_name, task_name in suite.registered_tasks():
    name = env_id(domain_name, task_name)
    ids[name] = (domain_name, task_name)
    if name not in gym.registry:
      gym.register(
          id=name, entry_point='snake_suite.wrappers.gym_env:SnakeGymEnv',
          vector_entry_point=(
              'snake_suite.wrappers.gym_vector:SnakeGymVectorEnv'),
          kwargs={'domain_name': domain_name, 'task_name': task_name})
  ENV_IDS.update(ids)
  return ids


ENV_IDS: dict[str, tuple[str, str]] = {}


def split_arguments(domain_name: str, task_name: str,
                    task_kwargs: dict[str, Any] | None,
                    extra: dict[str, Any]) -> dict[str, Any]:
  """task_kwargs and loose keyword arguments as one dict, checked.

  Raises:
    ValueError: An unknown domain, task or keyword, naming the valid ones
      (the task's kwargs and the adapter's own arguments).
  """
  merged = {**dict(task_kwargs or {}), **extra}
  if 'random' in merged:
    raise ValueError("pass the seed to reset(seed=...), not task_kwargs"
                     "['random'].")
  try:
    suite.TaskSpec(domain_name, task_name, merged)
  except ValueError as e:
    if 'task_kwargs' not in str(e):
      raise
    raise ValueError(f'{e} The adapter itself takes {list(_OWN_ARGUMENTS)}.'
                     ) from None
  return merged


def check_render_mode(render_mode: str | None) -> str | None:
  if render_mode is not None and render_mode not in RENDER_MODES:
    raise ValueError(f'render_mode must be None or one of '
                     f'{list(RENDER_MODES)}, got {render_mode!r}.')
  return render_mode


class SnakeGymEnv(gym.Env):
  """Gymnasium adapter of `suite.load(domain_name, task_name, ...)`.

  Args:
    domain_name: Suite domain, or a dict of all the arguments (RLlib's
      `env_creator(config)`; its keys are the names below and task kwargs).
    task_name: Suite task.
    task_kwargs: Task keyword arguments (without 'random': `reset(seed=)`
      seeds the environment), the target schedule and its warm-up
      included.
    render_mode: None or 'rgb_array' (`render()` returns a frame).
    width, height: Frame size in px.
    **kwargs: More task keyword arguments (how `gymnasium.make` passes
      them), over `task_kwargs`.

  Raises:
    ValueError: An unknown domain, task, keyword, config key or render
      mode, naming the valid ones.
  """

  metadata = {'render_modes': list(RENDER_MODES), 'render_fps': 20}

  def __init__(self, domain_name: str | Mapping[str, Any] = 'snake',
               task_name: str = 'track_velocity',
               task_kwargs: dict[str, Any] | None = None,
               render_mode: str | None = None, width: int = rendering.WIDTH,
               height: int = rendering.HEIGHT, **kwargs: Any):
    self._closed = True  # until built: close() then has nothing to do.
    if isinstance(domain_name, Mapping):
      # env_creator(config): one dict, nothing beside it.
      if kwargs or task_kwargs is not None or task_name != 'track_velocity':
        raise ValueError('give SnakeGymEnv either one config dict or '
                         'keyword arguments, not both.')
      config = dict(domain_name)
      own = {k: config.pop(k) for k in _OWN_ARGUMENTS if k in config}
      own.setdefault('task_kwargs', {})
      own['task_kwargs'] = {**dict(own['task_kwargs'] or {}), **config}
      self.__init__(**own)
      return
    if not isinstance(domain_name, str):
      raise ValueError(f'SnakeGymEnv takes a domain name or a config dict, '
                       f'got {type(domain_name).__name__} {domain_name!r}.')
    self._domain_name, self._task_name = domain_name, task_name
    self._task_kwargs = split_arguments(domain_name, task_name, task_kwargs,
                                        kwargs)
    self.render_mode = check_render_mode(render_mode)
    self._size = (int(width), int(height))
    self._env = self._make(seed=None)
    self._renderer = rendering.TrackingRenderer(self._env, *self._size)
    self._closed = False
    self.metadata = {**self.metadata,
                     'render_fps': round(1.0 / self._env.control_timestep())}
    spec = self._env.action_spec()
    bound = lambda x: np.broadcast_to(x, spec.shape).astype(np.float32)
    self.action_space = spaces.Box(low=bound(spec.minimum),
                                   high=bound(spec.maximum), dtype=np.float32)
    self._keys = snake.policy_observation_keys(self._env)
    size = sum(int(np.prod(self._env.observation_spec()[k].shape))
               for k in self._keys)
    self.observation_space = spaces.Box(-np.inf, np.inf, shape=(size,),
                                        dtype=np.float32)

  def _make(self, seed):
    return suite.load(self._domain_name, self._task_name,
                      task_kwargs={**self._task_kwargs, 'random': seed})

  @property
  def dm_env(self):
    """The wrapped dm_env environment."""
    return self._env

  def _flat(self, timestep) -> np.ndarray:
    return snake.flatten_observation(timestep.observation,
                                     self._keys).astype(np.float32)

  def reset(self, *, seed: int | None = None,
            options: dict[str, Any] | None = None):
    """Starts an episode at the task's target for it.

    `options={'target_velocity': v}` commands v instead for this episode
    (the task's `set_target_velocity`); the task's schedule goes on. Any
    other key raises ValueError before anything is reset, as the vector
    adapter does: an option silently ignored would be a wrong experiment.
    """
    if options is not None and not isinstance(options, dict):
      raise ValueError(f'options must be a dict, got {options!r}.')
    unknown = sorted(set(options or {}) - {'target_velocity'}, key=str)
    if unknown:
      raise ValueError(f"unknown reset options {unknown}; known: "
                       "['target_velocity'].")
    super().reset(seed=seed)
    if seed is not None:
      # A seeded reset starts over: fresh random state and schedule position.
      self._env.close()
      self._env = self._make(seed)
      self._renderer.close()
      self._renderer = rendering.TrackingRenderer(self._env, *self._size)
    timestep = self._env.reset()
    target = (options or {}).get('target_velocity')
    if target is not None:
      self._env.task.set_target_velocity(target)
      # The reset observation was taken at the task's own target.
      timestep.observation['target_velocity'] = np.array([target])
    return self._flat(timestep), {
        'target_velocity': self._env.task.target_velocity}

  def step(self, action):
    target = self._env.task.target_velocity
    timestep = self._env.step(np.asarray(action, dtype=np.float64))
    last = timestep.last()
    terminated = bool(last and timestep.discount == 0.0)
    truncated = bool(last and not terminated)
    info = {'velocity': self._env.task.last_velocity,
            'power': self._env.task.last_power, 'target_velocity': target}
    return (self._flat(timestep), float(timestep.reward), terminated,
            truncated, info)

  def render(self) -> np.ndarray | None:
    """The current state from the tracking camera, (height, width, 3) uint8,
    with render_mode='rgb_array'; None without a render mode (Gymnasium's
    contract).

    Raises:
      rendering.RenderingUnavailableError: No OpenGL backend works.
    """
    if self.render_mode is None:
      gym.logger.warn('render() without a render_mode: pass '
                      "render_mode='rgb_array' to make or SnakeGymEnv.")
      return None
    return self._renderer.render()

  def close(self):
    """Frees the environment and the renderer; a second call does nothing."""
    if self._closed:
      return
    self._closed = True
    self._renderer.close()
    self._env.close()


register_envs()
