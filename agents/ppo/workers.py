"""Parallel rollouts: copies of a dm_env environment stepped in worker processes.

`RolloutWorkers` holds `num_workers * envs_per_worker` environments. Each
worker process steps its `envs_per_worker` copies together in a
`wrappers.vector.VectorEnv` (`EnvGroup`: the batched step, physics in
`nthread` threads), so the learner evaluates its policy once per step for
all copies (one batched forward pass) and pays one pipe round trip per
worker rather than per copy. With `num_workers=0` the copies live in the
calling process (tests, and the baseline of the worker-count measurement).
`ray_rollouts` runs the same groups as Ray actors.

Episodes never end early in the snake task, so every copy ends its episodes
at the same step. Copy `i` of `n` numbers its `j`-th episode
`first_episode + j * n + i`; `TargetSchedule` maps that global index to the
episode's target velocity, so the paper's "iterate over the schedule, one
value per episode" (after its warm-up episodes) holds across all copies
together and a rollout sees every target velocity at once. The task picks
each target itself: `TargetSchedule.task_kwargs` gives copy `i` the
warm-up length and the order of the schedule (task options `schedule`,
`warmup_episodes`, `warmup_velocity`) under which its own episodes take
those global targets; no observation is patched.

`RolloutWorkers.state_dict` captures every copy exactly (MuJoCo state,
random state, the drawn model parameters, the task's and the
environment's declared episode state), so
a checkpoint at an update boundary resumes the episodes in flight as if the
run had never stopped (`env_state`, `restore_env_state`).

Workers ignore SIGINT: a Ctrl-C in a terminal reaches the whole process
group, and only the learner acts on it (it checkpoints, then closes them).

This module does not import torch: workers start fast and stay small.
"""

from __future__ import annotations

import ast
import contextlib
import dataclasses
import multiprocessing as mp
import pickle
import signal
from typing import Any, Iterator, NamedTuple, Sequence

import mujoco
import numpy as np

from snake_suite import core, suite
from snake_suite.tasks import snake
from snake_suite.wrappers import vector

# Start method of the worker processes. 'fork' (Gymnasium's AsyncVectorEnv
# default on Linux) starts in milliseconds and, unlike 'forkserver' and
# 'spawn', does not re-import the caller's __main__, so scripts without an
# `if __name__ == '__main__'` guard work. Workers never run torch, so the
# learner's thread pool is not a hazard in the children.
START_METHOD = 'fork' if 'fork' in mp.get_all_start_methods() else 'spawn'


# The task options `TargetSchedule.task_kwargs` sets; an `EnvSpec` used with
# a schedule must leave them to it.
SCHEDULE_KWARGS = ('target_velocity', 'schedule', 'schedule_mode',
                   'warmup_episodes', 'warmup_velocity')


@dataclasses.dataclass(frozen=True)
class TargetSchedule:
  """Target velocity of an episode from its global index (the paper's 5.3).

  Global episode `e` runs at `warmup_velocity` while `e < warmup_episodes`,
  then at `schedule[e % len(schedule)]`.

  Attributes:
    schedule: Target velocities in m/s, iterated one per episode.
    warmup_episodes: The first episodes that all use `warmup_velocity`.
    warmup_velocity: Target velocity of the warm-up episodes, m/s.
  """
  schedule: tuple[float, ...] = snake.TRAINING_SCHEDULE
  warmup_episodes: int = 100
  warmup_velocity: float = 0.10

  def __call__(self, episode: int) -> float:
    if episode < self.warmup_episodes:
      return float(self.warmup_velocity)
    return float(self.schedule[episode % len(self.schedule)])

  def task_kwargs(self, copy: int, num_envs: int,
                  first_episode: int = 0) -> dict[str, Any]:
    """Task options under which copy `copy` of `num_envs` follows the schedule.

    The copy's `j`-th episode is global episode
    `first_episode + j * num_envs + copy`. The task's own warm-up covers
    those of its episodes that are global warm-up episodes, and its
    schedule (cycled from its first value after the warm-up) lists the
    global schedule's values in the order the copy meets them, so the task
    alone picks `self(first_episode + j * num_envs + copy)`.

    Raises:
      ValueError: copy not in [0, num_envs), or first_episode < 0.
    """
    if not 0 <= copy < num_envs or first_episode < 0:
      raise ValueError(f'need 0 <= copy < num_envs and first_episode >= 0, '
                       f'got {copy}, {num_envs} and {first_episode}.')
    start = first_episode + copy  # global index of the copy's episode 0.
    warmup = max(0, -(-(self.warmup_episodes - start) // num_envs))
    # The copy's episodes `warmup + m` (m = 0, 1, ...) are global episodes
    # start + (warmup + m) * num_envs; their schedule index repeats with
    # period len(schedule) in m.
    size = len(self.schedule)
    schedule = tuple(
        float(self.schedule[(start + (warmup + m) * num_envs) % size])
        for m in range(size))
    return {'schedule': schedule, 'schedule_mode': 'cycle',
            'warmup_episodes': int(warmup),
            'warmup_velocity': float(self.warmup_velocity)}


# --- Exact state of an environment copy ---------------------------------------
#
# What the next `env.step` reads, as plain data (numpy arrays, numbers,
# strings, lists, dicts) that a weights_only checkpoint can hold once the
# learner turns the arrays into tensors: the integration state, the
# episode's drawn model parameters, the random state, and what the task and
# the environment declare as their episode state (`TrackVelocity.
# EPISODE_STATE`, `SnakeEnvironment.episode_state`); no other attribute is
# read or written. `restore_env_state` makes an environment built from the
# same spec (any seed) step on bit for bit.

# Every part of mjData that the integration reads: positions, velocities,
# actuator activations, the constraint solver's warm start, ctrl, applied
# forces, mocap, userdata, plugin state.
PHYSICS_STATE = mujoco.mjtState.mjSTATE_INTEGRATION
def _random_state(rng: np.random.RandomState) -> dict[str, Any]:
  kind, keys, pos, has_gauss, cached_gaussian = rng.get_state()
  if kind != 'MT19937':
    raise ValueError(f'unsupported random state {kind!r}')
  # int64: torch has no portable uint32 tensors.
  return {'keys': keys.astype(np.int64), 'pos': int(pos),
          'has_gauss': int(has_gauss),
          'cached_gaussian': float(cached_gaussian)}


def _set_random_state(rng: np.random.RandomState,
                      state: dict[str, Any]) -> None:
  rng.set_state(('MT19937', np.asarray(state['keys']).astype(np.uint32),
                 int(state['pos']), int(state['has_gauss']),
                 float(state['cached_gaussian'])))


# The model arrays the task's robustness options write each episode
# (`TrackVelocity.robustness_options`: friction, masses, wheel damping,
# damaged joints), and the statistics that follow the masses. A reset on
# restore draws fresh values; these put the saved episode's back.
MODEL_FIELDS = ('geom_friction', 'body_mass', 'body_inertia', 'dof_damping',
                'jnt_range', 'actuator_forcerange')
MODEL_STATISTICS = ('meaninertia', 'meanmass')


def _model_state(env) -> dict[str, Any] | None:
  """The episode's model parameters, if the task's options change them."""
  task = env.task
  if not getattr(task, 'robustness_options', None):
    return None
  model = env.physics.model.ptr
  return {'fields': {f: getattr(model, f).copy() for f in MODEL_FIELDS},
          'statistics': {f: float(getattr(model.stat, f))
                         for f in MODEL_STATISTICS}}


def _restore_model(env, saved: dict[str, Any]) -> None:
  model, data = env.physics.model.ptr, env.physics.data.ptr
  for name, value in saved['fields'].items():
    getattr(model, name)[...] = np.asarray(value)
  mujoco.mj_setConst(model, data)  # the quantities derived from masses.
  for name, value in saved['statistics'].items():
    setattr(model.stat, name, float(value))


def env_state(env) -> dict[str, Any]:
  """Everything the next `env.step` of a snake environment reads.

  Taken between steps (at an update boundary). Plain data: numpy arrays,
  numbers, strings, lists and dicts. The observation is not saved: every
  observable of a snake task is read afresh at each step, and one that is
  not (a delay, a buffer, an aggregator: values earlier steps left in
  composer's buffers) is refused.

  Raises:
    ValueError: An enabled observable that is not read raw, named.
  """
  buffered = sorted(key for key, obs in env.task.observables.items()
                    if obs.enabled and not core.is_raw(obs))
  if buffered:
    raise ValueError(f'observables {buffered} keep values between steps '
                     '(delay, buffer or aggregator); an exact environment '
                     'state cannot be saved for them.')
  model, data = env.physics.model.ptr, env.physics.data.ptr
  physics = np.empty(mujoco.mj_stateSize(model, PHYSICS_STATE))
  mujoco.mj_getState(model, data, physics, PHYSICS_STATE)
  return {'physics': physics,
          'model': _model_state(env),
          'random_state': _random_state(env.random_state),
          'task': env.task.episode_state(),
          'environment': env.episode_state()}


def restore_env_state(env, state: dict[str, Any]) -> None:
  """Puts `env` where `env_state` found its environment.

  `env` is built from the same spec; its seed does not matter. A reset
  first compiles its physics and binds the task as any episode start does;
  then the saved state overwrites all that the reset chose.
  """
  env.reset()
  model, data = env.physics.model.ptr, env.physics.data.ptr
  physics = np.asarray(state['physics'], np.float64)
  if physics.shape != (mujoco.mj_stateSize(model, PHYSICS_STATE),):
    raise ValueError(f'physics state of size {physics.size}, the model '
                     f'needs {mujoco.mj_stateSize(model, PHYSICS_STATE)}')
  if state.get('model') is not None:
    _restore_model(env, state['model'])
  mujoco.mj_setState(model, data, physics, PHYSICS_STATE)
  # The position- and velocity-dependent quantities (site positions,
  # sensors) that the next step reads before integrating: the last
  # substep's mj_step1 (dm_control's legacy step) computed them from the
  # same state.
  mujoco.mj_step1(model, data)
  _set_random_state(env.random_state, state['random_state'])
  task_state, env_episode = state['task'], state['environment']
  if any(name.startswith('_') for name in task_state):
    task_state, env_episode = _from_attributes(env, state)
  env.task.restore_episode_state(task_state)
  env.restore_episode_state(env_episode)
  # Checkpoints before 2026-12-24 also hold composer's step-logging counter
  # and observation buffers ('episode_step_count', 'observations'): the next
  # step reads neither, so they are ignored.


def _from_attributes(env, state: dict[str, Any]) -> tuple[dict, dict]:
  """The task's and the environment's episode state from a checkpoint
  written before 2026-12-25, which held every plain attribute of both by
  its private name (and the robustness draws as a repr beside the model)."""
  attributes = state['task']
  task_state = {name: attributes['_' + name]
                for name in env.task.EPISODE_STATE
                if '_' + name in attributes}
  model = state.get('model') or {}
  task_state['episode_parameters'] = ast.literal_eval(
      model.get('episode_parameters', '{}'))
  episode_over = state['environment'].get('_episode_over', False)
  return task_state, {'episode_over': episode_over}


@dataclasses.dataclass(frozen=True)
class EnvSpec:
  """What a worker needs to build its environment copies (picklable)."""
  domain_name: str = 'snake'
  task_name: str = 'track_velocity'
  task_kwargs: tuple[tuple[str, object], ...] = ()

  def make(self, seed: int, extra_kwargs: dict[str, Any] | None = None):
    """An environment seeded `seed`, with `extra_kwargs` on top of the
    spec's task_kwargs (a copy's schedule options)."""
    kwargs = {**dict(self.task_kwargs), **(extra_kwargs or {})}
    kwargs['random'] = seed
    return suite.load(self.domain_name, self.task_name, task_kwargs=kwargs)

  def layout(self) -> tuple[tuple[str, ...], int, int]:
    """(the policy's observation keys, their size, the action size), from
    one environment's specs (`snake.policy_observation_keys`)."""
    env = self.make(0)
    keys = snake.policy_observation_keys(env)
    obs_dim = sum(int(np.prod(env.observation_spec()[k].shape)) for k in keys)
    act_dim = int(np.prod(env.action_spec().shape))
    env.close()
    return keys, obs_dim, act_dim

  def dims(self) -> tuple[int, int]:
    """(observation size, action size) of the task, from its specs."""
    return self.layout()[1:]


class StepBatch(NamedTuple):
  """One step of every environment copy; leading axis = copy.

  Attributes:
    obs: Flat observation the policy acts on next, (n, obs_dim). Where an
      episode ended, this is the first observation of the next episode.
    reward: Reward of the step, (n,).
    discount: Discount of the step, (n,): 1 at a time limit, 0 at a true
      termination (never in the snake task).
    last: Whether the step ended the episode, (n,) bool.
    final_obs: Last observation of the episode that ended, (n, obs_dim);
      equal to `obs` where `last` is False. Bootstrapping reads it.
    velocity: Forward progress velocity of the step, m/s, (n,).
    power: Total joint power of the step, W, (n,).
    target: Target velocity during the step, m/s, (n,).
  """
  obs: np.ndarray
  reward: np.ndarray
  discount: np.ndarray
  last: np.ndarray
  final_obs: np.ndarray
  velocity: np.ndarray
  power: np.ndarray
  target: np.ndarray


class EnvGroup:
  """Several environment copies stepped together (one process).

  Copy `k` is copy `indices[k]` of all `num_envs`; with a target schedule
  its task is built with that copy's `TargetSchedule.task_kwargs`, so it
  picks each episode's target itself. The copies step through a
  `wrappers.vector.VectorEnv` (batched Python, physics in `nthread`
  threads), which resets a copy as soon as its episode ends, exactly as
  stepping each copy and resetting it would.
  """

  def __init__(self, spec: EnvSpec, seeds: Sequence[int],
               indices: Sequence[int], num_envs: int, first_episode: int,
               target_schedule: TargetSchedule | None, nthread: int = 1):
    self._indices = np.asarray(indices)
    envs = []
    try:
      for s, i in zip(seeds, self._indices):
        envs.append(spec.make(int(s), None if target_schedule is None else
                              target_schedule.task_kwargs(int(i), num_envs,
                                                          first_episode)))
    except Exception:
      for env in envs:
        env.close()
      raise
    self._envs = envs
    self._keys = snake.policy_observation_keys(envs[0])
    self._venv = vector.VectorEnv(envs, nthread=nthread)
    self._episode_counts = np.zeros(len(self._envs), dtype=np.int64)

  def reset(self) -> np.ndarray:
    self._episode_counts += 1
    return vector.flatten_observations(self._venv.reset().observation,
                                       self._keys)

  def step(self, actions: np.ndarray) -> tuple[np.ndarray, ...]:
    batch = self._venv.step(actions)
    last = batch.last()
    self._episode_counts[last] += 1
    info = batch.info
    return (vector.flatten_observations(batch.observation, self._keys),
            batch.reward, batch.discount, last,
            vector.flatten_observations(batch.final_observation, self._keys),
            info['velocity'], info['power'], info['target_velocity'])

  @property
  def episode_counts(self) -> np.ndarray:
    return self._episode_counts.copy()

  def get_state(self) -> dict[str, Any]:
    return {'episode_counts': self._episode_counts.copy(),
            # The vector env's view: the tasks brought up to date with the
            # core's last step (`VectorEnv.envs`).
            'envs': [env_state(env) for env in self._venv.envs]}

  def set_state(self, state: dict[str, Any]) -> None:
    if len(state['envs']) != len(self._envs):
      raise ValueError(f"state of {len(state['envs'])} copies, this worker "
                       f'has {len(self._envs)}')
    self._episode_counts = np.array(state['episode_counts'], np.int64)
    for env, saved in zip(self._envs, state['envs']):
      restore_env_state(env, saved)
    self._venv.resume()

  def close(self) -> None:
    self._venv.close()


def group_arguments(spec: EnvSpec, groups: int, envs_per_group: int,
                    seed: int, first_episode: int,
                    target_schedule: TargetSchedule | None,
                    nthread: int) -> list[tuple]:
  """The arguments that build each group's copies (`EnvGroup`).

  Copy `i` of all `groups * envs_per_group` is seeded from (seed,
  first_episode, i), whichever group (process or Ray actor) steps it.
  """
  num_envs = groups * envs_per_group
  seeds = np.random.SeedSequence([seed, first_episode]).generate_state(
      num_envs)
  return [(spec, seeds[g * envs_per_group:(g + 1) * envs_per_group],
           range(g * envs_per_group, (g + 1) * envs_per_group), num_envs,
           first_episode, target_schedule, nthread) for g in range(groups)]


@contextlib.contextmanager
def _sigint_blocked() -> Iterator[None]:
  """Blocks SIGINT in this thread while worker processes are started.

  A child inherits the mask, so it cannot take a Ctrl-C (and print a
  traceback) before `_worker_main` ignores SIGINT. A Ctrl-C meanwhile
  reaches the learner when the block ends.
  """
  if not hasattr(signal, 'pthread_sigmask'):
    yield
    return
  previous = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
  try:
    yield
  finally:
    signal.pthread_sigmask(signal.SIG_SETMASK, previous)


def _worker_main(remote, parent_remote, group_args) -> None:
  """Worker process loop: builds its copies, then answers commands.

  It ignores SIGINT (the learner handles a Ctrl-C and closes the workers),
  and ends quietly once the learner closes the pipe or goes away, even in
  the middle of a message: the learner is the one to report.
  """
  signal.signal(signal.SIGINT, signal.SIG_IGN)
  if hasattr(signal, 'pthread_sigmask'):
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})
  parent_remote.close()
  try:
    group = EnvGroup(*group_args)
  except BaseException as e:  # Report build errors instead of hanging.
    with contextlib.suppress(OSError):
      remote.send(('error', repr(e)))
    remote.close()
    return
  commands = {'step': group.step,
              'reset': lambda _: group.reset(),
              'episode_counts': lambda _: group.episode_counts,
              'get_state': lambda _: group.get_state(),
              'set_state': group.set_state}
  try:
    remote.send(('ready', None))
    while True:
      command, data = remote.recv()
      if command == 'close':
        break
      try:
        if command not in commands:
          raise ValueError(f'unknown command {command!r}')
        reply = ('ok', commands[command](data))
      except Exception as e:
        reply = ('error', f'{type(e).__name__}: {e}')
      remote.send(reply)
  except (EOFError, OSError, pickle.UnpicklingError):
    pass  # The learner has gone or stopped mid-message: nothing to answer.
  finally:
    group.close()
    remote.close()


class RolloutWorkers:
  """`num_workers` processes, each stepping `envs_per_worker` copies.

  Args:
    spec: How to build one environment copy.
    num_workers: Worker processes; 0 steps all copies in this process.
    envs_per_worker: Copies per worker (per process when num_workers=0: the
      total is then `envs_per_worker`).
    seed: Base seed; copy `i` is seeded from (seed, first_episode, i).
    first_episode: Global index of the first episode (non-zero on resume).
    target_schedule: Target velocity per global episode index, which each
      copy's task follows (`TargetSchedule.task_kwargs`); None leaves the
      targets to the spec's task_kwargs, each copy on its own.
    nthread: Threads stepping the physics of each group of copies (a
      worker's, or the local ones); see `wrappers.vector`.

  Raises:
    ValueError: A bad layout, or task_kwargs that set the target
      (`SCHEDULE_KWARGS`) beside a target_schedule.
  """

  def __init__(self, spec: EnvSpec, num_workers: int, envs_per_worker: int,
               seed: int, first_episode: int = 0,
               target_schedule: TargetSchedule | None = TargetSchedule(),
               nthread: int = 1):
    if num_workers < 0 or envs_per_worker < 1 or nthread < 1:
      raise ValueError(f'need num_workers >= 0, envs_per_worker >= 1 and '
                       f'nthread >= 1, got {num_workers}, {envs_per_worker} '
                       f'and {nthread}.')
    clash = sorted(set(dict(spec.task_kwargs)) & set(SCHEDULE_KWARGS))
    if target_schedule is not None and clash:
      raise ValueError(
          f'task_kwargs {clash} set the target velocity, which the target '
          'schedule sets (PPOConfig.schedule, warmup_episodes and '
          'warmup_velocity); drop them, or pass target_schedule=None.')
    args = group_arguments(spec, max(num_workers, 1), envs_per_worker, seed,
                           first_episode, target_schedule, nthread)
    self.num_envs = max(num_workers, 1) * envs_per_worker
    self._first_episode = first_episode
    self._local = EnvGroup(*args[0]) if num_workers == 0 else None
    self._remotes, self._processes = [], []
    if num_workers:
      context = mp.get_context(START_METHOD)
      try:
        for group_args in args:
          remote, work_remote = context.Pipe()
          process = context.Process(target=_worker_main,
                                    args=(work_remote, remote, group_args),
                                    daemon=True)
          with _sigint_blocked():
            process.start()
          work_remote.close()
          self._remotes.append(remote)
          self._processes.append(process)
        for remote in self._remotes:
          self._receive(remote)
      except BaseException:  # A Ctrl-C meanwhile: no worker outlives us.
        self.close()
        raise

  def _receive(self, remote):
    try:
      status, data = remote.recv()
    except EOFError as e:
      raise RuntimeError('a rollout worker died') from e
    if status == 'error':
      self.close()
      raise RuntimeError(f'rollout worker failed: {data}')
    return data

  def _broadcast(self, command: str, payloads) -> list:
    for remote, payload in zip(self._remotes, payloads):
      remote.send((command, payload))
    return [self._receive(remote) for remote in self._remotes]

  def reset(self) -> np.ndarray:
    """Starts an episode in every copy; returns flat observations (n, d)."""
    if self._local:
      return self._local.reset()
    return np.concatenate(self._broadcast('reset', [None] * len(self._remotes)))

  def step(self, actions: np.ndarray) -> StepBatch:
    """Steps every copy; copies whose episode ended start the next one."""
    actions = np.asarray(actions, dtype=np.float64)
    if self._local:
      return StepBatch(*self._local.step(actions))
    parts = self._broadcast('step', np.split(actions, len(self._remotes)))
    return StepBatch(*(np.concatenate(field) for field in zip(*parts)))

  @property
  def pids(self) -> list[int]:
    """Process ids of the workers (empty when they run in this process)."""
    return [p.pid for p in self._processes]

  def episodes_started(self) -> int:
    """Global index after the last episode any copy has started."""
    if self._local:
      counts = self._local.episode_counts
    else:
      counts = np.concatenate(
          self._broadcast('episode_counts', [None] * len(self._remotes)))
    return int(self._first_episode + counts.max() * self.num_envs)

  def state_dict(self) -> dict[str, Any]:
    """Every copy's exact state and episode counters, as plain data.

    Taken between steps; `load_state_dict` on workers of the same layout
    (any seed) continues the episodes in flight bit for bit.

    Raises:
      RuntimeError: The workers are closed.
    """
    if self._local is None and not self._remotes:
      raise RuntimeError('the rollout workers are closed')
    if self._local:
      groups = [self._local.get_state()]
    else:
      groups = self._broadcast('get_state', [None] * len(self._remotes))
    return {'first_episode': self._first_episode, 'num_envs': self.num_envs,
            'groups': groups}

  def load_state_dict(self, state: dict[str, Any]) -> None:
    """Restores `state_dict()` of workers with this layout.

    Raises:
      ValueError: The state has another number of workers or copies.
    """
    if 'groups' not in state:
      raise ValueError('the saved rollout state is of Ray actors; resume '
                       'this run with executor ray (--executor ray).')
    groups = state['groups']
    layout = (int(state['num_envs']), len(groups))
    if layout != (self.num_envs, max(len(self._remotes), 1)):
      raise ValueError(
          f'state of {layout[0]} copies in {layout[1]} groups; these '
          f'workers have {self.num_envs} in {max(len(self._remotes), 1)}')
    first_episode = int(state['first_episode'])
    if self._local:
      self._local.set_state(groups[0])
    else:
      self._broadcast('set_state', groups)
    self._first_episode = first_episode

  def close(self) -> None:
    """Stops the workers, also after an interrupted command.

    It does not wait for answers: after a Ctrl-C a reply may be unread, or
    half read. A worker stops at `close`, or when the pipe closes.
    """
    if self._local is not None:
      self._local.close()
    for remote in self._remotes:
      with contextlib.suppress(OSError):
        remote.send(('close', None))
      remote.close()
    for process in self._processes:
      process.join(timeout=5)
      if process.is_alive():
        process.terminate()
        process.join(timeout=5)
    self._remotes, self._processes = [], []

  def __enter__(self):
    return self

  def __exit__(self, *exc):
    self.close()
