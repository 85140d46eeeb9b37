"""N copies of a registered task, stepped together: physics in C threads.

    from snake_suite.wrappers import vector
    venv = vector.make('snake', 'track_velocity', num_envs=16,
                       task_kwargs={'target_velocity': 0.15}, seed=0)
    batch = venv.reset()
    batch = venv.step(actions)  # actions: (16, 8)
    venv.close()

Copy `i` is a real `suite.load(domain, task, task_kwargs={...,
'random': seed_i})` environment, so its task, reward, power integration and
observations are exactly the single environment's: for the same seed and
actions the copy's trajectory equals a single env's (tests/vector_test.py).
The speed comes from running the physics of all copies in a
`concurrent.futures.ThreadPoolExecutor` of `nthread` threads (MuJoCo's
`mj_step` releases the GIL) and keeping the Python beside it short. Two
modes:
  'batched': the copies are `snake_suite.core.Core.over(envs)`: one
      array-first step for all of them (action to ctrl, the velocities,
      power, reward and observation over the copy axis), only the
      substeps per copy, in the pool. It steps the tasks that declare
      `STEPS_ON_CORE` with their default observation; for any other, mode
      'batched' is refused with the reason (`core.unsupported`).
  'step': each copy's whole `env.step` in the pool (a task the core does
      not step: one with hooks of its own, a noisy observable).
The default, 'auto', is 'batched' where `core.unsupported` accepts every
copy and 'step' otherwise, fixed when the vector env is built
(`VectorEnv.mode` says which was taken). The numbers are the same either
way. In mode 'batched' the step's figures come from
the core's `State.metrics`; the copies' tasks (`envs[i].task.step_count`,
`last_velocity`, ...) are brought up to date when `envs` is read.
`benchmarks/vector_speed.py` compares them with bare `mujoco.rollout`.

Auto-reset, the Gymnasium/SB3 way: when copy i's step ends its episode, the
returned batch reports step_type[i] = LAST with that step's reward and
discount, `final_observation[i]` holds the LAST observation, and the copy
has already been reset: `observation[i]` is the first observation of its
next episode, the one the next action acts on. (A single dm_env would
instead return LAST, then FIRST from the next `step`, ignoring its action;
the vector env skips that empty step.) Where step_type is not LAST,
`final_observation` equals `observation`.

Divergence: a copy whose physics diverges (MuJoCo flags a bad state; the
single env raises `SimulationDivergedError`), or whose observation holds a
NaN or inf, raises `VectorDivergedError` naming the copy indices (the
vector env must then be `reset()`), or with on_divergence='reset' ends that
copy's episode (LAST, reward 0, discount 0, `diverged[i]` True), resets it
and carries on; `observation[i]` and `final_observation[i]` then both hold
the new episode's first observation, since the diverged state means
nothing. A NaN observation is never returned.
"""

from __future__ import annotations

import concurrent.futures
from typing import Any, NamedTuple, Sequence

import dm_env
import numpy as np
from dm_control.rl import control

from snake_suite import core, suite
from snake_suite.tasks import snake

__all__ = ['MODES', 'AUTO', 'INFO_PROPERTIES', 'ON_DIVERGENCE', 'VectorStep', 'VectorDivergedError',
    'VectorEnv', 'make', 'flatten_observations']

MODES = ('batched', 'step')
AUTO = 'auto'  # 'batched' where the core steps every copy, else 'step'.
# Task properties reported per step in `VectorStep.info`, by info key (in
# mode 'batched', the core's `State.metrics` of the same names as the keys).
INFO_PROPERTIES = {'target_velocity': 'target_velocity',
                   'velocity': 'last_velocity', 'power': 'last_power'}
ON_DIVERGENCE = ('raise', 'reset')

FIRST = int(dm_env.StepType.FIRST)
MID = int(dm_env.StepType.MID)
LAST = int(dm_env.StepType.LAST)


class VectorStep(NamedTuple):
  """One batched step; leading axis N (the copies) everywhere.

  Attributes:
    step_type: (N,) int dm_env StepType values (0 FIRST, 1 MID, 2 LAST).
    reward: (N,) float64; 0 at FIRST (the reset batch).
    discount: (N,) float64; 1 at FIRST.
    observation: dict of (N, ...) arrays in the env's observation_spec key
      order, `snake.OBSERVATION_KEYS` first: what the next action acts on.
    final_observation: dict like `observation`: the LAST observation where
      step_type is LAST, `observation` elsewhere.
    diverged: (N,) bool: the copy diverged this step and was reset
      (on_divergence='reset' only).
    info: dict of (N,) float arrays: the step's figures the tasks report
      (`INFO_PROPERTIES` the task has: the target velocity, the step's
      velocity and power), read before a copy resets; NaN where a copy
      diverged. Empty at reset.
  """
  step_type: np.ndarray
  reward: np.ndarray
  discount: np.ndarray
  observation: dict
  final_observation: dict
  diverged: np.ndarray
  info: dict

  def first(self) -> np.ndarray:
    return self.step_type == FIRST

  def mid(self) -> np.ndarray:
    return self.step_type == MID

  def last(self) -> np.ndarray:
    return self.step_type == LAST


class VectorDivergedError(control.PhysicsError):
  """Some copies diverged; `copies` holds their indices. A PhysicsError."""

  def __init__(self, message: str, copies: Sequence[int]):
    super().__init__(message)
    self.copies = tuple(int(i) for i in copies)


def flatten_observations(observation: dict,
                         keys: Sequence[str] = snake.OBSERVATION_KEYS
                         ) -> np.ndarray:
  """(N, size): a batched observation's `keys` (the paper's 26 values, or
  `snake.policy_observation_keys` of the task), concatenated per copy."""
  return np.concatenate(
      [np.asarray(observation[k]).reshape(len(observation[k]), -1)
       for k in keys], axis=1)


def _is_int(value) -> bool:
  return (isinstance(value, (int, np.integer))
          and not isinstance(value, (bool, np.bool_)))


def _seeds_of(seed, num_envs: int) -> list[int]:
  """Copy i's seed: seed + i for an int, seed[i] for a sequence."""
  if _is_int(seed):
    return [int(seed) + i for i in range(num_envs)]
  if isinstance(seed, (str, bytes)) or not isinstance(
      seed, (Sequence, np.ndarray)):
    raise ValueError(f'seed must be an int or a sequence of {num_envs} ints, '
                     f'got {seed!r}.')
  seeds = list(seed)
  if len(seeds) != num_envs:
    raise ValueError(f'seed must hold num_envs = {num_envs} seeds, got '
                     f'{len(seeds)}.')
  if not all(_is_int(s) and s >= 0 for s in seeds):
    raise ValueError(f'seed entries must be ints >= 0, got {seeds!r}.')
  return [int(s) for s in seeds]


def make(domain: str, task: str, num_envs: int,
         task_kwargs: dict[str, Any] | None = None,
         seed: int | Sequence[int] = 0, nthread: int = 2,
         on_divergence: str = 'raise', mode: str = AUTO,
         environment_kwargs: dict[str, Any] | None = None) -> 'VectorEnv':
  """`num_envs` copies of `suite.load(domain, task, ...)`, stepped together.

  Args:
    domain: Suite domain, e.g. 'snake'.
    task: Task of the domain, e.g. 'track_velocity'.
    num_envs: Number of copies N >= 1.
    task_kwargs: The task's keyword arguments (without 'random': `seed`
      seeds the copies), the same for every copy.
    seed: An int (copy i gets seed + i) or a sequence of N ints.
    nthread: Threads stepping the physics (at most num_envs are used); 1
      steps it in the calling thread, without a pool.
    on_divergence: 'raise' (VectorDivergedError naming the copies) or
      'reset' (the copy's episode ends and it resets).
    mode: 'auto' (default: 'batched' where the core steps the task, else
      'step'), 'batched' (`core.Core`: the step batched, the physics in
      threads; ValueError for a task it does not step) or 'step' (each
      copy's whole `env.step` in threads).
    environment_kwargs: `composer.Environment` arguments of every copy.

  Raises:
    ValueError: A bad argument, named; an unknown domain, task or task kwarg.
  """
  if not _is_int(num_envs) or num_envs < 1:
    raise ValueError(f'num_envs must be an integer >= 1, got {num_envs!r}.')
  if not _is_int(nthread) or nthread < 1:
    raise ValueError(f'nthread must be an integer >= 1, got {nthread!r}.')
  if on_divergence not in ON_DIVERGENCE:
    raise ValueError(f'on_divergence must be one of {ON_DIVERGENCE}, got '
                     f'{on_divergence!r}.')
  if mode not in MODES + (AUTO,):
    raise ValueError(f'mode must be one of {MODES + (AUTO,)}, got {mode!r}.')
  task_kwargs = dict(task_kwargs or {})
  if 'random' in task_kwargs:
    raise ValueError("pass the seeds as seed=..., not task_kwargs['random'].")
  seeds = _seeds_of(seed, int(num_envs))
  envs = []
  try:
    for s in seeds:
      envs.append(suite.load(domain, task,
                             task_kwargs={**task_kwargs, 'random': s},
                             environment_kwargs=environment_kwargs))
  except Exception:
    for env in envs:
      env.close()
    raise
  return VectorEnv(envs, nthread=int(nthread), on_divergence=on_divergence,
                   mode=mode)


class VectorEnv:
  """Steps N environments together (see the module docstring); use `make`.

  Args:
    envs: The copies: `SnakeEnvironment`s with equal specs (`make` builds
      them; they belong to the VectorEnv, which closes them).
    nthread, on_divergence, mode: As `make`'s.
  """

  def __init__(self, envs: Sequence[dm_env.Environment], nthread: int = 2,
               on_divergence: str = 'raise', mode: str = AUTO):
    if not envs:
      raise ValueError('envs must hold at least one environment.')
    if mode not in MODES + (AUTO,):
      raise ValueError(f'mode must be one of {MODES + (AUTO,)}, got '
                       f'{mode!r}.')
    self._envs = list(envs)
    self._n = len(self._envs)
    self._on_divergence = on_divergence
    if mode == AUTO:
      mode = 'batched' if all(core.unsupported(env) is None
                              for env in self._envs) else 'step'
    self._mode = mode
    # Mode 'batched': the core, its state, and which copies' tasks have
    # not yet been told of the core's last step (`envs`).
    self._core = core.Core.over(self._envs) if mode == 'batched' else None
    self._state: core.State | None = None
    self._unsynced = np.zeros(self._n, bool)
    spec = self._envs[0].observation_spec()
    first = [k for k in snake.OBSERVATION_KEYS if k in spec]
    self._keys = tuple(first + [k for k in spec if k not in first])
    self._obs_spec = {k: spec[k] for k in self._keys}
    self._action_spec = self._envs[0].action_spec()
    task = getattr(self._envs[0], 'task', None)
    self._info = {key: name for key, name in INFO_PROPERTIES.items()
                  if hasattr(task, name)}
    self._nthread = min(int(nthread), self._n)
    self._pool = (concurrent.futures.ThreadPoolExecutor(
        self._nthread, thread_name_prefix='snake-vector')
        if self._nthread > 1 else None)
    # Copies split as evenly as possible into one chunk per thread.
    self._chunks = [c.tolist() for c in np.array_split(
        np.arange(self._n), self._nthread) if len(c)]
    self._needs_reset = True
    self._closed = False

  # --- What agents read ----------------------------------------------------

  @property
  def num_envs(self) -> int:
    return self._n

  @property
  def envs(self) -> tuple[dm_env.Environment, ...]:
    """The copies (read them; stepping one by hand desynchronises it).

    In mode 'batched' their tasks' step figures are first set from the
    core's last step (`TrackVelocity.record_step`).
    """
    self._sync_tasks()
    return tuple(self._envs)

  def _sync_tasks(self) -> None:
    if self._state is None or not self._unsynced.any():
      return
    state = self._state
    metrics = state.metrics
    for i in np.flatnonzero(self._unsynced):
      self._envs[i].task.record_step(
          state.step[i], metrics['velocity'][i], metrics['head_progress'][i],
          metrics['authors_velocity'][i], metrics['joint_power'][i],
          metrics['target_point'][i])
    self._unsynced[:] = False

  @property
  def state(self) -> core.State | None:
    """The core's state after the last step or reset (mode 'batched';
    None in the other modes)."""
    return self._state

  @property
  def nthread(self) -> int:
    return self._nthread

  @property
  def mode(self) -> str:
    """The mode taken: 'batched' or 'step' ('auto' resolved)."""
    return self._mode

  @property
  def batched(self) -> bool:
    """Whether the copies step on the core (mode 'batched')."""
    return self._core is not None

  @property
  def closed(self) -> bool:
    return self._closed

  def observation_spec(self) -> dict:
    """One copy's observation spec, in the batch's key order."""
    return dict(self._obs_spec)

  def action_spec(self):
    """One copy's action spec; `step` takes (N, *shape)."""
    return self._action_spec

  # --- Stepping ------------------------------------------------------------

  def _new_obs(self) -> dict:
    return {k: np.empty((self._n,) + tuple(s.shape), s.dtype)
            for k, s in self._obs_spec.items()}

  def _write(self, batch: dict, i: int, observation) -> bool:
    """Writes copy i's observation; whether it is all finite."""
    finite = True
    for k in self._keys:
      value = np.asarray(observation[k])
      batch[k][i] = value.reshape(batch[k].shape[1:])
      if value.dtype.kind in 'fc' and not np.isfinite(value).all():
        finite = False
    return finite

  def _check_open(self) -> None:
    if self._closed:
      raise RuntimeError('this VectorEnv is closed.')

  def reset(self) -> VectorStep:
    """Resets every copy; a batch of FIRST steps (reward 0, discount 1)."""
    self._check_open()
    observation = self._new_obs()
    if self._core is not None:
      self._unsynced[:] = False
      self._state = self._core.reset()
      self._check_reset(self._state.observation, range(self._n))
      for k in self._keys:
        observation[k][:] = self._state.observation[k]
    else:
      for i, env in enumerate(self._envs):
        if not self._write(observation, i, env.reset().observation):
          raise VectorDivergedError(
              f'copy {i} returned a non-finite observation at reset.', [i])
    self._needs_reset = False
    n = self._n
    return VectorStep(
        np.full(n, FIRST, np.int32), np.zeros(n), np.ones(n), observation,
        {k: v.copy() for k, v in observation.items()}, np.zeros(n, bool), {})

  def resume(self) -> None:
    """Steps on from the copies' current state, without a reset.

    For a caller that has put every copy's state in place itself (a
    checkpoint restored into each environment, after its own reset): the
    next `step` continues from there.
    """
    self._check_open()
    self._needs_reset = False
    if self._core is not None:
      self._unsynced[:] = False
      self._state = self._core.observe()

  def _check_reset(self, observation: dict, copies) -> None:
    """VectorDivergedError for a copy whose reset observation is not
    finite."""
    for i in copies:
      if not all(np.isfinite(observation[k][i]).all() for k in self._keys):
        self._needs_reset = True
        raise VectorDivergedError(
            f'copy {i} returned a non-finite observation at reset.', [i])

  def _check_actions(self, actions) -> np.ndarray:
    shape = (self._n,) + tuple(self._action_spec.shape)
    array = np.asarray(actions)
    if array.dtype.kind not in 'biuf':
      raise ValueError(f'actions must be real numbers, got dtype '
                       f'{array.dtype}.')
    array = array.astype(np.float64)
    if array.shape != shape:
      raise ValueError(f'actions must have shape {shape}, got {array.shape}.')
    finite = np.isfinite(array).reshape(self._n, -1).all(axis=1)
    if not finite.all():
      raise ValueError(f'actions of copies {np.flatnonzero(~finite).tolist()} '
                       'have non-finite entries; no copy was stepped.')
    return array

  def _map(self, function) -> None:
    """function(chunk) for every chunk of copies, in the pool if any."""
    if self._pool is None:
      for chunk in self._chunks:
        function(chunk)
      return
    for future in [self._pool.submit(function, c) for c in self._chunks]:
      future.result()

  def step(self, actions) -> VectorStep:
    """Steps every copy with its row of `actions`, shape (N, *action shape).

    Returns:
      The batch; copies whose episode ended are already reset (see the
      module docstring).

    Raises:
      ValueError: Bad actions (no copy is stepped).
      VectorDivergedError: A copy diverged, with on_divergence='raise'.
      RuntimeError: Closed, or not reset (first step, or after a
        VectorDivergedError).
    """
    self._check_open()
    if self._needs_reset:
      raise RuntimeError('call reset() before step() (first step, or after '
                         'a VectorDivergedError).')
    actions = self._check_actions(actions)
    n = self._n
    errors: list[BaseException | None] = [None] * n
    step_type = np.full(n, MID, np.int32)
    diverged = np.zeros(n, bool)
    if self._core is not None:
      state = self._core.step(self._state, actions, self._map)
      final = {k: state.observation[k] for k in self._keys}
      reward, discount = state.reward.copy(), state.discount.copy()
      errors = list(state.errors)
      finite = np.ones(n, bool)
      for k in self._keys:
        finite &= np.isfinite(final[k]).reshape(n, -1).all(axis=1)
      for i in range(n):
        if errors[i] is None and not finite[i]:
          errors[i] = ValueError('a non-finite observation')
      diverged = np.array([e is not None for e in errors])
      step_type[state.last | diverged] = LAST
      self._state = state
      self._unsynced[:] = True
      if diverged.any() and self._on_divergence == 'raise':
        self._unsynced[:] = False  # the copies' figures mean nothing.
    else:
      final = self._new_obs()
      reward, discount = self._env_steps(actions, errors, final, step_type,
                                          diverged)
    if diverged.any():
      copies = np.flatnonzero(diverged).tolist()
      if self._on_divergence == 'raise':
        self._needs_reset = True
        details = '; '.join(f'copy {i}: {self._named(i, errors[i])}'
                            for i in copies)
        raise VectorDivergedError(
            f'copies {copies} of {n} diverged ({details}); call reset(), '
            "or make(..., on_divergence='reset').", copies)
      step_type[diverged] = LAST
      reward[diverged] = 0.0
      discount[diverged] = 0.0
    if self._core is not None:
      info = {key: np.array(self._state.metrics[key], np.float64)
              for key in self._info}
    else:
      info = {key: np.array([getattr(env.task, name) for env in self._envs],
                            np.float64) for key, name in self._info.items()}
    for values in info.values():
      values[diverged] = np.nan
    # Copies that ended their episode start the next one; the others' next
    # observation is the step's.
    observation = {k: v.copy() for k, v in final.items()}
    ended = np.flatnonzero(step_type == LAST)
    if self._core is not None and len(ended):
      self._unsynced[ended] = False  # their reset sets their tasks.
      self._state = self._core.reset(self._state, ended)
      self._check_reset(self._state.observation, ended)
      for k in self._keys:
        observation[k][ended] = self._state.observation[k][ended]
    elif len(ended):
      for i in ended:
        if not self._write(observation, i,
                           self._envs[i].reset().observation):
          self._needs_reset = True
          raise VectorDivergedError(
              f'copy {i} returned a non-finite observation at reset.', [i])
    for i in ended:
      if diverged[i]:
        for k in self._keys:
          final[k][i] = observation[k][i]
    return VectorStep(step_type, reward, discount, observation, final,
                      diverged, info)

  def _named(self, i: int, error: BaseException) -> str:
    """Copy i's error, with its episode's drawn robot parameters."""
    parameters = getattr(self._envs[i].task, 'episode_parameters', None)
    if not parameters or 'in an episode with' in str(error):
      return str(error)
    return (f'{error} in an episode with '
            f'{snake.format_parameters(parameters)}')

  def _env_steps(self, actions: np.ndarray, errors: list, final: dict,
                  step_type: np.ndarray,
                  diverged: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mode 'step': each copy's own `env.step`, in the pool.

    Fills `errors`, `final`, `step_type` and `diverged`; returns (reward,
    discount). A copy that raised or returned a non-finite observation is
    reset by the caller (its environment's `reset`).
    """
    n = self._n
    envs = self._envs
    timesteps: list[dm_env.TimeStep | None] = [None] * n

    def run(chunk):
      for i in chunk:
        try:
          timesteps[i] = envs[i].step(actions[i])
        except control.PhysicsError as e:
          errors[i] = e

    self._map(run)
    reward, discount = np.zeros(n), np.ones(n)
    for i, timestep in enumerate(timesteps):
      if errors[i] is not None:
        diverged[i] = True
        continue
      if not self._write(final, i, timestep.observation):
        diverged[i] = True
        errors[i] = ValueError('a non-finite observation')
        continue
      reward[i] = timestep.reward
      discount[i] = timestep.discount
      if timestep.last():
        step_type[i] = LAST
    return reward, discount

  # --- Lifetime ------------------------------------------------------------

  def close(self) -> None:
    """Shuts the thread pool down and closes the copies; idempotent."""
    if self._closed:
      return
    self._closed = True
    if self._pool is not None:
      self._pool.shutdown(wait=True)
    for env in self._envs:
      env.close()

  def __enter__(self) -> 'VectorEnv':
    return self

  def __exit__(self, *exc_info) -> None:
    self.close()
