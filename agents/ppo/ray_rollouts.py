"""PPO collection on a Ray cluster: rollout actors that hold the policy.

`PPOConfig(executor='ray', num_workers=K)` collects with K Ray actors, each
stepping `envs_per_worker` copies (a `workers.EnvGroup`, so the vectorised
env with `env_threads` threads) with its own copy of the policy. Per update
the learner sends every actor, once, the policy's weights and the
observation statistics (0.38 MB pickled for the 2x200 networks); each
actor runs `num_steps` steps and sends back its rollout: the observations
as its policy saw them and raw, actions, log-probabilities, values,
rewards, episode ends, bootstrap values and the velocity and power
figures (0.41 MB for 8 copies x 128 steps). Reward scaling, GAE and the update stay
on the learner. Nothing is sent per step, so actors on other machines cost
one round trip per update.

What differs from local collection, where the learner acts for every copy
at every step: an actor normalises observations with the statistics the
learner had at the start of the rollout; the learner then updates them
with the rollout's raw observations, step by step, as local collection
does during it. (Frozen statistics keep the actors independent of each
other for a whole rollout: nothing is exchanged per step.) Each actor
draws its action noise from its own generator, seeded from (seed, actor).
So a Ray run is deterministic for a fixed seed and actor count
(tests/ray_rollouts_test.py), but not bit-equal to a local run.

Checkpoints hold every actor's copies and generator, so a Ray run resumes
exactly like a local one.
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np
import torch

from snake_suite.agents import search
from snake_suite.agents.ppo import algorithm, workers
from snake_suite.agents.ppo.config import PPOConfig
from snake_suite.tasks import snake

__all__ = ['RolloutActor', 'RayRolloutWorkers', 'init_ray']

# Ray starts its workers at nice 15, so that the driver stays responsive;
# rollout actors are the work itself, and at 15 any other job on the
# machine starves them (measured: 5 % of a core beside one niced process).
# A local instance this module starts runs them at the learner's priority.
LOCAL_SYSTEM_CONFIG = {'worker_niceness': 0}


def init_ray(address: str | None = None, num_cpus: int | None = None):
  """Connects to `address` (or RAY_ADDRESS), or starts a local instance.

  Returns:
    (the ray module, whether this call started Ray).

  Raises:
    ValueError: Ray is missing, or nothing answers at `address`.
  """
  try:  # local: Ray is optional (the `ray` extra).
    import ray
  except ImportError as e:
    raise ValueError("executor 'ray' needs Ray: pip install "
                     "'snake-suite[ray]'.") from e
  if ray.is_initialized():
    return ray, False
  address = address or os.environ.get('RAY_ADDRESS') or None
  if address:
    search.RayExecutor.check_address(address)
    ray.init(address=address, include_dashboard=False, log_to_driver=False)
  else:
    ray.init(num_cpus=num_cpus, include_dashboard=False, log_to_driver=False,
             _system_config=LOCAL_SYSTEM_CONFIG)
  return ray, True

# The arrays an actor returns, (num_steps, copies, ...), and those the
# learner concatenates over the copy axis 0 instead.
_STEP_ARRAYS = ('obs', 'raw_obs', 'actions', 'logprobs', 'values', 'rewards',
                'ends', 'discounts', 'final_values', 'velocity_error', 'power')
_COPY_ARRAYS = ('next_obs', 'next_value')


class RolloutActor:
  """One actor's copies and its policy (a plain class; Ray wraps it).

  Args:
    group_args: `workers.group_arguments` of this actor's group.
    config: The run's `PPOConfig.to_dict()`.
    obs_dim, act_dim: The networks' sizes.
    actor_seed: Seeds the actor's action noise.
  """

  def __init__(self, group_args: tuple, config: dict[str, Any], obs_dim: int,
               act_dim: int, actor_seed: int):
    torch.set_num_threads(1)
    self._config = PPOConfig.from_dict(config)
    self._group = workers.EnvGroup(*group_args)
    self._agent = algorithm.Agent(self._config, obs_dim, act_dim)
    self._obs_rms = algorithm.RunningMeanStd((obs_dim,))
    self._generator = torch.Generator().manual_seed(int(actor_seed))
    self._obs = None

  def pid(self) -> int:
    return os.getpid()

  def reset(self) -> np.ndarray:
    self._obs = self._group.reset()
    return self._obs

  def episode_counts(self) -> np.ndarray:
    return self._group.episode_counts

  def _normalised(self, obs: np.ndarray) -> torch.Tensor:
    return torch.from_numpy(
        algorithm.normalize_obs(obs, self._obs_rms, self._config))

  def rollout(self, weights: dict[str, torch.Tensor],
              obs_rms: dict[str, Any], num_steps: int) -> dict[str, Any]:
    """`num_steps` steps of every copy with the given policy."""
    self._agent.load_state_dict(weights)
    self._obs_rms.load_state_dict(obs_rms)
    obs, n = self._obs, len(self._obs)
    shape = (num_steps, n)
    out = {'obs': np.zeros(shape + obs.shape[1:], np.float32),
           'raw_obs': np.zeros(shape + obs.shape[1:]),
           'actions': np.zeros(shape + (self._agent.actor_logstd.shape[1],),
                               np.float32),
           'logprobs': np.zeros(shape, np.float32),
           'values': np.zeros(shape, np.float32),
           **{k: np.zeros(shape) for k in (
               'rewards', 'ends', 'discounts', 'final_values',
               'velocity_error', 'power')}}
    for step in range(num_steps):
      nobs = self._normalised(obs)
      with torch.no_grad():
        action, logprob, _, value = self._agent.get_action_and_value(
            nobs, generator=self._generator)
      out['raw_obs'][step], out['obs'][step] = obs, nobs.numpy()
      out['actions'][step] = action.numpy()
      out['logprobs'][step], out['values'][step] = logprob, value.view(-1)
      batch = workers.StepBatch(*self._group.step(np.clip(
          action.numpy(), -snake.ACTION_LIMIT, snake.ACTION_LIMIT)))
      out['rewards'][step], out['ends'][step] = batch.reward, batch.last
      out['discounts'][step] = batch.discount
      out['velocity_error'][step] = np.abs(batch.target - batch.velocity)
      out['power'][step] = batch.power
      if batch.last.any():
        with torch.no_grad():
          out['final_values'][step, batch.last] = self._agent.get_value(
              self._normalised(batch.final_obs[batch.last])).view(-1).numpy()
      obs = batch.obs
    self._obs = obs
    with torch.no_grad():
      out['next_value'] = self._agent.get_value(
          self._normalised(obs)).view(-1).numpy().astype(np.float64)
    out['next_obs'] = obs
    return out

  def get_state(self) -> dict[str, Any]:
    return {'group': self._group.get_state(), 'obs': self._obs,
            'generator': self._generator.get_state().numpy()}

  def set_state(self, state: dict[str, Any]) -> None:
    self._group.set_state(state['group'])
    self._obs = np.asarray(state['obs'])
    self._generator.set_state(torch.from_numpy(
        np.asarray(state['generator'], np.uint8)))

  def close(self) -> None:
    self._group.close()


class RayRolloutWorkers:
  """`num_workers` `RolloutActor`s on a Ray cluster; RolloutWorkers' API.

  Args:
    spec, num_workers, envs_per_worker, seed, first_episode,
    target_schedule, nthread: As `workers.RolloutWorkers`' (the copies and
      their seeds are the same; num_workers >= 1 actors).
    config: The run's PPOConfig (the actors build their networks from it).
    obs_dim, act_dim: The networks' sizes.
    address: A Ray cluster's address; None starts a local instance (or
      joins RAY_ADDRESS).

  Raises:
    ValueError: Ray is missing, or nothing answers at `address`.
  """

  def __init__(self, spec: workers.EnvSpec, num_workers: int,
               envs_per_worker: int, seed: int, first_episode: int,
               target_schedule: workers.TargetSchedule | None, nthread: int,
               config: PPOConfig, obs_dim: int, act_dim: int,
               address: str | None = None):
    if num_workers < 1:
      raise ValueError(f'the Ray executor needs num_workers >= 1 actors, got '
                       f'{num_workers}.')
    ray, self._started = init_ray(address)
    self._ray = ray
    # Ray queues an actor that the cluster has no CPUs for, and the first
    # call to it then waits forever: refuse up front instead. The cluster's
    # CPUs, not its free ones: actors just killed (a previous run) free
    # theirs a moment later, and Ray schedules the new ones then.
    cpus = ray.cluster_resources().get('CPU', 0.0)
    if cpus < num_workers * nthread:
      if self._started:
        ray.shutdown()
      raise ValueError(
          f'the Ray cluster has {cpus:g} CPUs; {num_workers} rollout '
          f'actors x {nthread} env threads need {num_workers * nthread} '
          '(lower --num-workers or --env-threads, or add nodes).')
    args = workers.group_arguments(spec, num_workers, envs_per_worker, seed,
                                   first_episode, target_schedule, nthread)
    actor_seeds = np.random.SeedSequence([seed, first_episode, 1]
                                         ).generate_state(num_workers)
    remote = ray.remote(num_cpus=nthread)(RolloutActor)
    self._actors = [remote.remote(a, config.to_dict(), obs_dim, act_dim,
                                  int(s)) for a, s in zip(args, actor_seeds)]
    self.num_envs = num_workers * envs_per_worker
    self._first_episode = first_episode
    self._pids = self._get([a.pid.remote() for a in self._actors])

  def _get(self, refs) -> list:
    try:
      return self._ray.get(refs)
    except self._ray.exceptions.RayActorError as e:
      raise RuntimeError(f'a Ray rollout actor failed: {e}') from e

  def _all(self, method: str, *args) -> list:
    return self._get([getattr(a, method).remote(*args) for a in self._actors])

  @property
  def pids(self) -> list[int]:
    """Process ids of the actors (on this machine for a local cluster)."""
    return list(self._pids)

  def reset(self) -> np.ndarray:
    return np.concatenate(self._all('reset'))

  def rollout(self, agent: algorithm.Agent,
              obs_rms: algorithm.RunningMeanStd,
              num_steps: int) -> dict[str, Any]:
    """Every actor's rollout under `agent`, joined over the copy axis.

    Returns `train.Trainer._batch`'s arguments, plus 'raw_obs' (the
    observations before normalisation, for the statistics) and 'next_obs'.
    """
    weights = self._ray.put({k: v.detach().clone()
                             for k, v in agent.state_dict().items()})
    stats = self._ray.put(obs_rms.state_dict())
    parts = self._all('rollout', weights, stats, int(num_steps))
    out = {k: np.concatenate([p[k] for p in parts], axis=1)
           for k in _STEP_ARRAYS}
    out.update({k: np.concatenate([p[k] for p in parts], axis=0)
                for k in _COPY_ARRAYS})
    for k in ('obs', 'actions', 'logprobs', 'values'):
      out[k] = torch.from_numpy(out[k])
    return out

  def episodes_started(self) -> int:
    counts = np.concatenate(self._all('episode_counts'))
    return int(self._first_episode + counts.max() * self.num_envs)

  def state_dict(self) -> dict[str, Any]:
    return {'first_episode': self._first_episode, 'num_envs': self.num_envs,
            'actors': self._all('get_state')}

  def load_state_dict(self, state: dict[str, Any]) -> None:
    actors = state.get('actors')
    if actors is None or len(actors) != len(self._actors) or int(
        state['num_envs']) != self.num_envs:
      raise ValueError(
          f'saved rollout state does not fit {len(self._actors)} Ray actors '
          f'of {self.num_envs} copies (a local run, or another layout).')
    self._get([a.set_state.remote(s) for a, s in zip(self._actors, actors)])
    self._first_episode = int(state['first_episode'])

  def close(self) -> None:
    """Ends the actors, and the Ray instance if this object started it."""
    for actor in self._actors:
      self._ray.kill(actor)
    self._actors = []
    if self._started and self._ray.is_initialized():
      self._ray.shutdown()
      self._started = False

  def __enter__(self):
    return self

  def __exit__(self, *exc):
    self.close()
