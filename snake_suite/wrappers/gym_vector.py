"""A Gymnasium `VectorEnv` view of `vector.make` (optional: snake-suite[gym]).

    from snake_suite.wrappers import gym_vector
    envs = gym_vector.SnakeGymVectorEnv(num_envs=8, task_kwargs={
        'target_velocity': 0.15})
    obs, infos = envs.reset(seed=0)         # copy i seeded 0 + i
    obs, rewards, terminations, truncations, infos = envs.step(
        envs.action_space.sample())
    envs.close()

It follows `gym_env.SnakeGymEnv` copy by copy: observations are the
task's policy input (`snake.policy_observation_keys`: the paper's 26
values for the velocity tasks) as float32, shape (N, 26), in an unbounded
Box; actions are (N, 8) servo targets in
[-1.5, 1.5]. dm_env's time-limit end (LAST, discount 1) is
`truncations[i]`, LAST with discount 0 (a diverged copy under
on_divergence='reset') is `terminations[i]`. Rewards are (N,) float64.

Auto-reset: both of Gymnasium's modes (`autoreset_mode=`, declared in
`metadata['autoreset_mode']`, which Gymnasium's vector wrappers read).
  NEXT_STEP (the default, as Gymnasium's): a copy whose episode ended this
      step returns its last observation; its next `step` ignores its
      action (as `gymnasium.vector.SyncVectorEnv` does) and returns its
      next episode's first observation with reward 0 and both flags False.
      The underlying vector env has reset the copy already, so when every
      copy ends together (fixed-length episodes) that step simulates
      nothing; copies that end at different steps (a diverged copy) step
      the others one by one for that step.
  SAME_STEP (the underlying vector env's own way): a copy whose episode
      ended this step is already reset, `obs[i]` is its next episode's
      first observation, and, as `SyncVectorEnv` does in that mode,
      `infos['final_obs']` (an object array, None where the copy did not
      end) holds the last observation and `infos['final_info']` its step
      info, with the masks `infos['_final_obs']` and `infos['_final_info']`.
Step infos are those of SyncVectorEnv over SnakeGymEnv copies: `velocity`,
`power` and `target_velocity` (the step's target) for copies that
stepped; a copy that was reset reports only its new `target_velocity` (in
SAME_STEP its step's values are in `final_info`). Each key `k` comes with its mask `_k`. A
diverged copy's step info also holds `diverged=True`; its last observation
is then the new first observation (the diverged state means nothing).

`call(name, ...)`, `get_attr(name)` and `set_attr(name, values)` act on the
copies' dm_env environments (`vector_env.envs`), as SyncVectorEnv's act on
its sub-environments. `gymnasium.make_vec('SnakeSuite/TrackVelocity-v0',
num_envs=8)` builds this class (`gym_env.register_envs`).

Seeding: the constructor's `seed` (an int: copy i gets seed + i; a
sequence of N ints; None: a random int) seeds the copies, and so does
`reset(seed=...)` with the same forms: since a copy's random state is fixed
when it is built, a seeded reset closes the underlying `vector.VectorEnv`
and builds a new one (model compilation included: a second or so per copy),
which also starts the task's target schedule over, as SnakeGymEnv's
seeded reset does. `reset()` without a seed resets every copy and goes on.
So copy i of `SnakeGymVectorEnv(...).reset(seed=s)` runs exactly the
trajectory of `SnakeGymEnv(...).reset(seed=s + i)` under the same actions
(tests/gym_vector_test.py).
"""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np

try:
  import gymnasium as gym
  from gymnasium import spaces
  from gymnasium.vector import AutoresetMode
  from gymnasium.vector.utils import batch_space
except ImportError as e:  # pragma: no cover - depends on the installation
  raise ImportError(
      'snake_suite.wrappers.gym_vector needs gymnasium >= 1.0; install it '
      'with `pip install snake-suite[gym]` (or `pip install gymnasium`).'
  ) from e

from dm_control.rl import control

from snake_suite.tasks import snake
from snake_suite.wrappers import gym_env, vector

__all__ = ['SnakeGymVectorEnv']

_OPTIONS = ('target_velocity',)


_AUTORESET_MODES = (AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP)


def check_autoreset_mode(mode: AutoresetMode | str) -> AutoresetMode:
  """An `AutoresetMode` from itself or its value ('NextStep', 'SameStep')."""
  for known in _AUTORESET_MODES:
    if mode == known or mode == known.value:
      return known
  raise ValueError(f'autoreset_mode must be one of '
                   f'{[m.value for m in _AUTORESET_MODES]} (AutoresetMode), '
                   f'got {mode!r}.')


class SnakeGymVectorEnv(gym.vector.VectorEnv):
  """Gymnasium vector adapter of `vector.make(domain, task, num_envs, ...)`.

  Args:
    num_envs: Number of copies N >= 1.
    domain_name: Suite domain.
    task_name: Suite task.
    task_kwargs: Task keyword arguments of every copy (without 'random':
      the seeds seed the copies), the target schedule included.
    seed: The copies' seeds until a seeded reset: an int (copy i gets
      seed + i), a sequence of N ints >= 0, or None (a random int).
    autoreset_mode: `AutoresetMode.NEXT_STEP` (default) or `SAME_STEP`.
    nthread, on_divergence, mode, environment_kwargs: As `vector.make`'s
      ('auto' by default: the core's batched step where it steps the
      task, 'step' otherwise, with the same results).
    render_mode: None only (render single copies with `gym_env`).
    **kwargs: More task keyword arguments (how `gymnasium.make_vec` passes
      them), over `task_kwargs`.

  Raises:
    ValueError: A bad argument, named.
  """

  def __init__(self, num_envs: int, domain_name: str = 'snake',
               task_name: str = 'track_velocity',
               task_kwargs: dict[str, Any] | None = None,
               seed: int | Sequence[int] | None = None, nthread: int = 2,
               on_divergence: str = 'raise', mode: str = vector.AUTO,
               environment_kwargs: dict[str, Any] | None = None,
               autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
               render_mode: str | None = None, **kwargs: Any):
    self.closed = True  # until built: close() then has nothing to do.
    if render_mode is not None:
      raise ValueError(f'SnakeGymVectorEnv renders no frames (render_mode '
                       f'must be None, got {render_mode!r}); use '
                       "gymnasium.make_vec(..., vectorization_mode='sync', "
                       "render_mode='rgb_array').")
    self.autoreset_mode = check_autoreset_mode(autoreset_mode)
    self.metadata = {'render_modes': [],
                     'autoreset_mode': self.autoreset_mode}
    task_kwargs = gym_env.split_arguments(domain_name, task_name,
                                          task_kwargs, kwargs)
    self._make_kwargs = dict(
        domain=domain_name, task=task_name, num_envs=num_envs,
        task_kwargs=task_kwargs, nthread=nthread,
        on_divergence=on_divergence, mode=mode,
        environment_kwargs=environment_kwargs)
    if seed is None:
      seed = int(np.random.SeedSequence().generate_state(1)[0] >> 1)
    self._venv = self._build(seed)
    self.closed = False
    self.num_envs = self._venv.num_envs
    spec = self._venv.action_spec()
    bound = lambda x: np.broadcast_to(x, spec.shape).astype(np.float32)
    self.single_action_space = spaces.Box(
        low=bound(spec.minimum), high=bound(spec.maximum), dtype=np.float32)
    obs_spec = self._venv.observation_spec()
    self._keys = snake.policy_observation_keys(self._venv.envs[0])
    size = sum(int(np.prod(obs_spec[k].shape)) for k in self._keys)
    self.single_observation_space = spaces.Box(
        -np.inf, np.inf, shape=(size,), dtype=np.float32)
    self.action_space = batch_space(self.single_action_space, self.num_envs)
    self.observation_space = batch_space(self.single_observation_space,
                                         self.num_envs)
    self._needs_reset = True
    # NEXT_STEP: copies whose episode ended at the last step, and the first
    # observation of their next episode (the underlying copy is reset).
    self._pending = np.zeros(self.num_envs, bool)
    self._pending_obs = np.zeros((self.num_envs, size), np.float32)

  def _build(self, seed) -> vector.VectorEnv:
    return vector.make(seed=seed, **self._make_kwargs)

  # --- What agents read ----------------------------------------------------

  @property
  def vector_env(self) -> vector.VectorEnv:
    """The wrapped `vector.VectorEnv` (rebuilt by a seeded reset)."""
    return self._venv

  def _targets(self) -> list[float]:
    return [env.task.target_velocity for env in self._venv.envs]

  def _flat(self, observation: dict) -> np.ndarray:
    return vector.flatten_observations(
        observation, self._keys).astype(np.float32)

  # --- Stepping ------------------------------------------------------------

  def _check_options(self, options) -> np.ndarray | None:
    """The per-copy target of `options`, or None."""
    if options is None:
      return None
    if not isinstance(options, dict):
      raise ValueError(f'options must be a dict, got {options!r}.')
    unknown = sorted(set(options) - set(_OPTIONS), key=str)
    if unknown:
      raise ValueError(f'unknown reset options {unknown}; known: '
                       f'{list(_OPTIONS)} (no reset_mask: every reset '
                       'resets all copies).')
    target = options.get('target_velocity')
    if target is None:
      return None
    array = np.asarray(target)
    if array.dtype.kind not in 'iuf' or array.shape not in (
        (), (self.num_envs,)):
      raise ValueError(f"options['target_velocity'] must be a number or "
                       f'{self.num_envs} numbers, got {target!r}.')
    array = np.broadcast_to(array.astype(np.float64), (self.num_envs,))
    if not np.isfinite(array).all():
      raise ValueError(f"options['target_velocity'] must be finite, got "
                       f'{target!r}.')
    return array

  def reset(self, *, seed: int | Sequence[int] | None = None,
            options: dict[str, Any] | None = None):
    """Resets every copy; `(obs (N, 26), infos)`.

    Args:
      seed: None (reset and go on), an int (copy i gets seed + i) or N
        ints: the underlying vector env is rebuilt with those seeds.
      options: `{'target_velocity': v}` (a number, or N numbers) commands v
        this episode instead of the task's target (the task's
        `set_target_velocity`); the schedule goes on.

    Raises:
      ValueError: A bad seed or option; nothing is reset.
    """
    if self.closed:
      raise RuntimeError('this SnakeGymVectorEnv is closed.')
    targets = self._check_options(options)
    if seed is not None:
      seeds = vector._seeds_of(seed, self.num_envs)
      new = self._build(seeds)
      self._venv.close()
      self._venv = new
      super().reset(seed=seeds[0])
    batch = self._venv.reset()
    observation = batch.observation
    if targets is not None:
      for i, env in enumerate(self._venv.envs):
        env.task.set_target_velocity(float(targets[i]))
      # The reset observation was taken at the task's own target.
      key = observation['target_velocity']
      key[...] = targets.reshape((-1,) + (1,) * (key.ndim - 1))
    self._needs_reset = False
    self._pending[:] = False
    infos = {}
    for i, target in enumerate(self._targets()):
      infos = self._add_info(infos, {'target_velocity': target}, i)
    return self._flat(observation), infos

  def step(self, actions):
    """Steps every copy with its row of `actions`, shape (N, 8).

    Returns:
      `(obs, rewards, terminations, truncations, infos)`, auto-reset as
      `autoreset_mode` says (see the module docstring).

    Raises:
      ValueError: Bad actions (wrong shape, not real, not finite); no copy
        is stepped.
      RuntimeError: Closed, or not reset (first step, or after a
        `vector.VectorDivergedError`).
    """
    if self.closed:
      raise RuntimeError('this SnakeGymVectorEnv is closed.')
    if self._needs_reset:
      raise RuntimeError('call reset() before step().')
    if self.autoreset_mode == AutoresetMode.SAME_STEP:
      return self._same_step(actions)
    if not self._pending.any():
      return self._next_step(actions)
    actions = self._venv._check_actions(actions)  # the same refusals.
    if self._pending.all():
      return self._reset_step()
    return self._mixed_step(actions)

  def _step_infos(self, batch, i: int) -> dict[str, Any]:
    """Copy i's step figures, read before an ended copy was reset."""
    info = {key: float(batch.info[key][i])
            for key in ('velocity', 'power', 'target_velocity')}
    if batch.diverged[i]:
      info['diverged'] = True
    return info

  def _flags(self, batch):
    last = batch.last()
    terminations = last & (batch.discount == 0.0)
    return last, terminations, last & ~terminations

  def _underlying_step(self, actions):
    try:
      return self._venv.step(actions)
    except vector.VectorDivergedError:
      self._needs_reset = True
      raise

  def _same_step(self, actions):
    batch = self._underlying_step(actions)
    last, terminations, truncations = self._flags(batch)
    obs = self._flat(batch.observation)
    final = self._flat(batch.final_observation)
    new_targets = self._targets()
    infos = {}
    for i in range(self.num_envs):
      info = self._step_infos(batch, i)
      if last[i]:
        infos = self._add_info(
            infos, {'final_obs': final[i], 'final_info': info}, i)
        info = {'target_velocity': new_targets[i]}
      infos = self._add_info(infos, info, i)
    return (obs, np.asarray(batch.reward, np.float64).copy(), terminations,
            truncations, infos)

  def _next_step(self, actions):
    """NEXT_STEP with no copy pending: one underlying step; ended copies
    return their last observation and keep their first one for later."""
    batch = self._underlying_step(actions)
    last, terminations, truncations = self._flags(batch)
    obs = self._flat(batch.final_observation)
    self._pending_obs[last] = self._flat(batch.observation)[last]
    self._pending[:] = last
    infos = {}
    for i in range(self.num_envs):
      infos = self._add_info(infos, self._step_infos(batch, i), i)
    return (obs, np.asarray(batch.reward, np.float64).copy(), terminations,
            truncations, infos)

  def _reset_step(self):
    """NEXT_STEP with every copy pending: their first observations; the
    underlying copies were reset already, so nothing is simulated."""
    self._pending[:] = False
    infos = {}
    for i, target in enumerate(self._targets()):
      infos = self._add_info(infos, {'target_velocity': target}, i)
    n = self.num_envs
    return (self._pending_obs.copy(), np.zeros(n), np.zeros(n, bool),
            np.zeros(n, bool), infos)

  def _mixed_step(self, actions: np.ndarray):
    """NEXT_STEP with some copies pending (they ended at different steps):
    the pending ones return their first observation, the others step one
    by one as the underlying vector env steps each copy, then it resumes
    from their state (`vector.VectorEnv.resume`)."""
    n = self.num_envs
    obs = self._pending_obs.copy()
    rewards = np.zeros(n)
    terminations, truncations = np.zeros(n, bool), np.zeros(n, bool)
    pending = self._pending.copy()
    self._pending[:] = False
    infos = {}
    on_divergence = self._make_kwargs['on_divergence']
    for i, env in enumerate(self._venv.envs):
      if pending[i]:
        infos = self._add_info(
            infos, {'target_velocity': env.task.target_velocity}, i)
        continue
      target = env.task.target_velocity
      try:
        timestep = env.step(actions[i])
        flat = self._flat({k: np.asarray(v)[None] for k, v in
                           timestep.observation.items()})[0]
        if not np.isfinite(flat).all():
          raise vector.VectorDivergedError('a non-finite observation', [i])
      except control.PhysicsError as e:
        if on_divergence == 'raise':
          self._needs_reset = True
          raise vector.VectorDivergedError(
              f'copy {i} of {n} diverged ({e}); call reset(), or '
              "on_divergence='reset'.", [i]) from e
        info = {'velocity': np.nan, 'power': np.nan,
                'target_velocity': target, 'diverged': True}
        terminations[i] = True
        obs[i] = self._pending_obs[i] = self._first_obs(env)
        self._pending[i] = True
      else:
        info = {'velocity': float(env.task.last_velocity),
                'power': float(env.task.last_power),
                'target_velocity': target}
        obs[i], rewards[i] = flat, timestep.reward
        if timestep.last():
          terminations[i] = timestep.discount == 0.0
          truncations[i] = not terminations[i]
          self._pending_obs[i] = self._first_obs(env)
          self._pending[i] = True
      infos = self._add_info(infos, info, i)
    self._venv.resume()
    return obs, rewards, terminations, truncations, infos

  def _first_obs(self, env) -> np.ndarray:
    observation = env.reset().observation
    return self._flat({k: np.asarray(v)[None]
                       for k, v in observation.items()})[0]

  # --- Gymnasium's sub-environment access ----------------------------------

  def call(self, name: str, *args: Any, **kwargs: Any) -> tuple[Any, ...]:
    """Each copy's `name` (a dm_env environment's attribute), called with
    the arguments where it is callable; a tuple of N results."""
    results = []
    for env in self._venv.envs:
      value = getattr(env, name)
      results.append(value(*args, **kwargs) if callable(value) else value)
    return tuple(results)

  def get_attr(self, name: str) -> tuple[Any, ...]:
    """Each copy's attribute `name`, as SyncVectorEnv's (it calls `call`)."""
    return self.call(name)

  def set_attr(self, name: str, values: Any) -> None:
    """Sets `name` on every copy: `values` is one value each (a list or
    tuple of N) or one value for all.

    Raises:
      ValueError: A list or tuple of another length than N.
    """
    if not isinstance(values, (list, tuple)):
      values = [values] * self.num_envs
    if len(values) != self.num_envs:
      raise ValueError(f'set_attr needs {self.num_envs} values, got '
                       f'{len(values)}.')
    for env, value in zip(self._venv.envs, values):
      setattr(env, name, value)

  # --- Lifetime ------------------------------------------------------------

  def close_extras(self, **kwargs: Any) -> None:
    """Closes the underlying vector env (`close()` calls it once)."""
    self._venv.close()
