"""Parallel rollouts: copies of a dm_env environment stepped in worker processes.

`RolloutWorkers` holds `num_workers * envs_per_worker` environments. Each
worker process steps its `envs_per_worker` copies one after the other, so the
learner evaluates its policy once per step for all copies (one batched
forward pass) and pays one pipe round trip per worker rather than per copy.
With `num_workers=0` the copies live in the calling process (tests, and the
baseline of the worker-count measurement).

Episodes never end early in the snake task, so every copy ends its episodes
at the same step. Copy `i` of `n` numbers its `j`-th episode
`first_episode + j * n + i`; `TargetSchedule` maps that global index to the
episode's target velocity, so the paper's "iterate over the schedule, one
value per episode" holds across all copies together and a rollout sees every
target velocity at once.

This module does not import torch: workers start fast and stay small.
"""

from __future__ import annotations

import dataclasses
import multiprocessing as mp
from typing import NamedTuple, Sequence

import numpy as np

from snake_suite import suite
from snake_suite.tasks import snake

# Start method of the worker processes. 'fork' (Gymnasium's AsyncVectorEnv
# default on Linux) starts in milliseconds and, unlike 'forkserver' and
# 'spawn', does not re-import the caller's __main__, so scripts without an
# `if __name__ == '__main__'` guard work. Workers never run torch, so the
# learner's thread pool is not a hazard in the children.
START_METHOD = 'fork' if 'fork' in mp.get_all_start_methods() else 'spawn'


@dataclasses.dataclass(frozen=True)
class TargetSchedule:
  """Target velocity of an episode from its global index (the paper's 5.3).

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


def reset_with_target(env, target_velocity: float):
  """Resets a snake environment and sets this episode's target velocity.

  The reset observation is computed before the new target is set, so its
  `target_velocity` entry is overwritten to match.

  Returns:
    The first `dm_env.TimeStep` of the episode.
  """
  timestep = env.reset()
  env.task.set_target_velocity(target_velocity)
  timestep.observation['target_velocity'] = np.array([target_velocity])
  return timestep


@dataclasses.dataclass(frozen=True)
class EnvSpec:
  """What a worker needs to build its environment copies (picklable)."""
  domain_name: str = 'snake'
  task_name: str = 'track_velocity'
  task_kwargs: tuple[tuple[str, object], ...] = ()

  def make(self, seed: int):
    kwargs = dict(self.task_kwargs)
    kwargs['random'] = seed
    return suite.load(self.domain_name, self.task_name, task_kwargs=kwargs)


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


class _EnvGroup:
  """Several environment copies stepped one after the other (one process)."""

  def __init__(self, spec: EnvSpec, seeds: Sequence[int],
               indices: Sequence[int], num_envs: int, first_episode: int,
               target_schedule: TargetSchedule):
    self._envs = [spec.make(int(s)) for s in seeds]
    self._indices = np.asarray(indices)
    self._num_envs = num_envs
    self._first_episode = first_episode
    self._schedule = target_schedule
    self._episode_counts = np.zeros(len(self._envs), dtype=np.int64)

  def _reset(self, k: int) -> np.ndarray:
    episode = (self._first_episode + self._episode_counts[k] * self._num_envs
               + self._indices[k])
    self._episode_counts[k] += 1
    timestep = reset_with_target(self._envs[k], self._schedule(int(episode)))
    return snake.flatten_observation(timestep.observation)

  def reset(self) -> np.ndarray:
    return np.stack([self._reset(k) for k in range(len(self._envs))])

  def step(self, actions: np.ndarray) -> tuple[np.ndarray, ...]:
    n = len(self._envs)
    out = [np.empty(n) for _ in range(6)]
    reward, discount, last, velocity, power, target = out
    obs, final_obs = [], []
    for k, env in enumerate(self._envs):
      target[k] = env.task.target_velocity
      timestep = env.step(actions[k])
      flat = snake.flatten_observation(timestep.observation)
      reward[k] = timestep.reward
      discount[k] = timestep.discount
      velocity[k] = env.task.last_velocity
      power[k] = env.task.last_power
      last[k] = timestep.last()
      final_obs.append(flat)
      obs.append(self._reset(k) if timestep.last() else flat)
    return (np.stack(obs), reward, discount, last.astype(bool),
            np.stack(final_obs), velocity, power, target)

  @property
  def episode_counts(self) -> np.ndarray:
    return self._episode_counts.copy()


def _worker_main(remote, parent_remote, group_args) -> None:
  """Worker process loop: builds its copies, then answers commands."""
  parent_remote.close()
  try:
    group = _EnvGroup(*group_args)
  except BaseException as e:  # Report build errors instead of hanging.
    remote.send(('error', repr(e)))
    remote.close()
    return
  remote.send(('ready', None))
  while True:
    try:
      command, data = remote.recv()
    except EOFError:
      break
    try:
      if command == 'step':
        remote.send(('ok', group.step(data)))
      elif command == 'reset':
        remote.send(('ok', group.reset()))
      elif command == 'episode_counts':
        remote.send(('ok', group.episode_counts))
      elif command == 'close':
        remote.send(('ok', None))
        break
      else:
        raise ValueError(f'unknown command {command!r}')
    except Exception as e:  # pylint: disable=broad-except
      remote.send(('error', f'{type(e).__name__}: {e}'))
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
    target_schedule: Target velocity per global episode index.
  """

  def __init__(self, spec: EnvSpec, num_workers: int, envs_per_worker: int,
               seed: int, first_episode: int = 0,
               target_schedule: TargetSchedule = TargetSchedule()):
    if num_workers < 0 or envs_per_worker < 1:
      raise ValueError(f'need num_workers >= 0 and envs_per_worker >= 1, got '
                       f'{num_workers} and {envs_per_worker}.')
    groups = max(num_workers, 1)
    self.num_envs = groups * envs_per_worker
    seeds = np.random.SeedSequence([seed, first_episode]).generate_state(
        self.num_envs)
    args = [(spec, seeds[g * envs_per_worker:(g + 1) * envs_per_worker],
             range(g * envs_per_worker, (g + 1) * envs_per_worker),
             self.num_envs, first_episode, target_schedule)
            for g in range(groups)]
    self._first_episode = first_episode
    self._local = _EnvGroup(*args[0]) if num_workers == 0 else None
    self._remotes, self._processes = [], []
    if num_workers:
      context = mp.get_context(START_METHOD)
      for group_args in args:
        remote, work_remote = context.Pipe()
        process = context.Process(target=_worker_main,
                                  args=(work_remote, remote, group_args),
                                  daemon=True)
        process.start()
        work_remote.close()
        self._remotes.append(remote)
        self._processes.append(process)
      for remote in self._remotes:
        self._receive(remote)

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

  def close(self) -> None:
    for remote in self._remotes:
      try:
        remote.send(('close', None))
        remote.recv()
      except (BrokenPipeError, EOFError, OSError):
        pass
      remote.close()
    for process in self._processes:
      process.join(timeout=5)
      if process.is_alive():
        process.terminate()
    self._remotes, self._processes = [], []

  def __enter__(self):
    return self

  def __exit__(self, *exc):
    self.close()
