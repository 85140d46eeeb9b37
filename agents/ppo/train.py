"""PPO training loop, resumable checkpoints and `snake-suite train`.

    snake-suite train --out runs/ppo_full           # the paper's 3 M steps
    snake-suite train --out runs/ppo_full           # again: resumes

DIR receives `checkpoint.pt` (every `checkpoint_every` updates, written
atomically), `log.csv` (one row per update), `learning_curve.png`,
`config.json` and, at the end, the shippable `ppo_policy.pt` +
`ppo_policy.json`. A rerun with the same DIR loads the checkpoint and goes
on exactly: it holds all that the next update depends on (weights,
optimizer, normalisers, RNG states, counters, log, and the environment
copies mid-episode: `workers.RolloutWorkers.state_dict`), so a run killed
and resumed any number of times ends with the weights of one that never
stopped. Ctrl-C writes the last completed update's checkpoint first.
Checkpoints of older versions, without the environments, resume with fresh
episodes.

`PPOConfig(objective='lagrangian')` trains PPO-Lagrangian instead of the
task's reward (`ppo.lagrangian`): its checkpoints add the multipliers and
the episodes' running tracking errors, its log the `LAGRANGIAN_LOG_FIELDS`.
"""

from __future__ import annotations

import copy
import csv
import importlib.util
import json
import math
import os
import pathlib
import sys
import time
from typing import Any, Callable

import numpy as np
import torch
import tqdm

from snake_suite.agents import search
from snake_suite.agents.ppo import (
  algorithm,
  checkpoints,
  lagrangian,
  ray_rollouts,
  workers,
)
from snake_suite.agents.ppo.config import PPOConfig
from snake_suite.tasks import snake
from snake_suite.utils import fileio, locks

CHECKPOINT = 'checkpoint.pt'
LOG_CSV = 'log.csv'
CURVE_PNG = 'learning_curve.png'
CONFIG_JSON = 'config.json'
PLOT_INTERVAL_S = 60.0  # least time between learning-curve redraws.
# Config fields a rerun may change without starting over.
RESUMABLE_OVERRIDES = ('total_timesteps', 'checkpoint_every')
LOG_FIELDS = ('update', 'global_step', 'episodes', 'time_s', 'sps',
              'collect_s', 'update_s', 'episode_return', 'reward_mean',
              'velocity_error', 'power', 'learning_rate', 'pg_loss', 'v_loss',
              'entropy', 'old_approx_kl', 'approx_kl', 'clipfrac',
              'explained_variance', 'action_std')
# What a lagrangian run's log has after LOG_FIELDS (a reward run's log has
# LOG_FIELDS only, as before the option): the multipliers' mean and
# largest value after the update's dual step, the mean |v̄ - v_t| of the
# episodes that ended in its rollout and that of the worst target (NaN:
# none ended), and the cost critic's loss and explained variance.
LAGRANGIAN_LOG_FIELDS = ('lagrange_multiplier', 'lagrange_multiplier_max',
                         'episode_velocity_error',
                         'episode_velocity_error_max', 'cost_v_loss',
                         'cost_explained_variance')


def log_fields(config: PPOConfig) -> tuple[str, ...]:
  """The columns of a run's log.csv (and its log rows' keys)."""
  if config.objective == 'lagrangian':
    return LOG_FIELDS + LAGRANGIAN_LOG_FIELDS
  return LOG_FIELDS


def _env_spec(config: PPOConfig) -> workers.EnvSpec:
  return workers.EnvSpec(
      config.domain, config.task,
      tuple(sorted({**config.task_kwargs,
                    'episode_steps': config.episode_steps}.items())))


def target_schedule(config: PPOConfig) -> workers.TargetSchedule:
  return workers.TargetSchedule(
      config.schedule, config.warmup_episodes, config.warmup_velocity)


class Trainer:
  """Holds one run's state; `train()` runs updates until the budget is spent.

  Args:
    config: Hyperparameters (ignored for the fields a checkpoint fixes).
    state: A loaded checkpoint to resume from, or None for a fresh run.
  """

  def __init__(self, config: PPOConfig,
               state: dict[str, Any] | None = None):
    self.config = config
    # Thread count first: results (even of the orthogonal init) depend on it.
    torch.set_num_threads(config.torch_threads)
    torch.manual_seed(config.seed)
    self.generator = torch.Generator().manual_seed(config.seed)
    self.observation_keys, self.obs_dim, self.act_dim = (
        _env_spec(config).layout())
    self.agent = algorithm.Agent(config, self.obs_dim, self.act_dim)
    self.optimizer = torch.optim.Adam(self.agent.parameters(),
                                      lr=config.learning_rate, eps=1e-5)
    self.obs_rms = algorithm.RunningMeanStd((self.obs_dim,))
    self.ret_rms = algorithm.RunningMeanStd(())
    self.update = 0
    self.global_step = 0
    self.episodes = 0
    self.elapsed = 0.0
    self.log: list[dict[str, float]] = []
    self._workers = None  # the environments `collect` steps (`attach`).
    self._obs = None  # their current observations.
    # Where the environment copies were (`_rollout_state`), for `attach` to
    # continue from: a checkpoint's, or this trainer's after `train` closed
    # its own workers. None: `attach` starts fresh episodes.
    self._resume: dict[str, Any] | None = None
    self.lagrangian = config.objective == 'lagrangian'
    if self.lagrangian:  # one multiplier per target velocity.
      self.multiplier_targets = lagrangian.targets(config)
      self.multipliers = np.full(len(self.multiplier_targets),
                                 float(config.lagrangian_init))
    if state is not None:
      self._restore(state)

  @property
  def log_fields(self) -> tuple[str, ...]:
    return log_fields(self.config)

  # --- state ---------------------------------------------------------------

  def state_dict(self) -> dict[str, Any]:
    """All the next update depends on; weights_only-loadable."""
    state = {
        'config': self.config.to_dict(),
        'agent': self.agent.state_dict(),
        'optimizer': self.optimizer.state_dict(),
        'obs_rms': self.obs_rms.state_dict(),
        'ret_rms': self.ret_rms.state_dict(),
        'rng': {'generator': self.generator.get_state(),
                'torch': torch.get_rng_state()},
        'update': self.update,
        'global_step': self.global_step,
        'episodes': self.episodes,
        'elapsed': self.elapsed,
        'log': self.log,
        'observation_keys': list(self.observation_keys),
    }
    if self.lagrangian:
      state['lagrangian'] = checkpoints.tensor_tree(
          {'targets': self.multiplier_targets,
           'multipliers': self.multipliers})
    rollout = (self._rollout_state() if self._workers is not None
               else self._resume)
    if rollout is not None:
      state['rollout'] = checkpoints.tensor_tree(rollout)
    return state

  def _rollout_state(self) -> dict[str, Any]:
    """The environment copies and what the learner keeps of their episodes."""
    state = {'workers': self._workers.state_dict(), 'obs': self._obs,
             'returns': self._returns,
             'episode_returns': self._episode_returns}
    if self.lagrangian:
      state['episode_errors'] = self._episode_errors.state_dict()
    return state

  def _snapshot(self) -> dict[str, Any]:
    """`state_dict()` as a copy that the next updates leave alone."""
    state = self.state_dict()
    log = state.pop('log')  # rows are never changed once appended.
    return {**copy.deepcopy(state), 'log': list(log)}

  def _restore(self, state: dict[str, Any]) -> None:
    self.agent.load_state_dict(state['agent'])
    self.optimizer.load_state_dict(state['optimizer'])
    self.obs_rms.load_state_dict(state['obs_rms'])
    self.ret_rms.load_state_dict(state['ret_rms'])
    self.generator.set_state(state['rng']['generator'])
    torch.set_rng_state(state['rng']['torch'])
    self.update = int(state['update'])
    self.global_step = int(state['global_step'])
    self.episodes = int(state['episodes'])
    self.elapsed = float(state['elapsed'])
    self.log = [dict(row) for row in state['log']]
    if self.lagrangian:
      saved = checkpoints.numpy_tree(state['lagrangian'])
      if not np.array_equal(saved['targets'], self.multiplier_targets):
        raise ValueError(f"saved multipliers of targets {saved['targets']}, "
                         f'the config has {self.multiplier_targets}')
      self.multipliers = saved['multipliers'].astype(np.float64)
    if 'rollout' in state:
      rollout = checkpoints.numpy_tree(state['rollout'])
      shape = (self.config.num_envs, self.obs_dim)
      if rollout['obs'].shape != shape:
        raise ValueError(f"saved observations {rollout['obs'].shape}, the "
                         f'config has {shape}')
      self._resume = rollout

  # --- one update ------------------------------------------------------------

  def _policy_step(self, obs: np.ndarray):
    """Normalises (updating the statistics) and samples actions."""
    if self.config.norm_obs:
      self.obs_rms.update(obs)
    nobs = torch.from_numpy(
        algorithm.normalize_obs(obs, self.obs_rms, self.config))
    with torch.no_grad():
      action, logprob, _, value = self.agent.get_action_and_value(
          nobs, generator=self.generator)
    return nobs, action, logprob, value.view(-1)

  def _value(self, obs: np.ndarray) -> np.ndarray:
    nobs = torch.from_numpy(
        algorithm.normalize_obs(obs, self.obs_rms, self.config))
    with torch.no_grad():
      return self.agent.get_value(nobs).view(-1).numpy().astype(np.float64)

  def _scale_rewards(self, reward: np.ndarray, last: np.ndarray) -> np.ndarray:
    """SB3's reward normalisation: divide by the discounted return's std."""
    if not self.config.norm_reward:
      return reward
    self._returns = self._returns * self.config.gamma + reward
    self.ret_rms.update(self._returns)
    self._returns[last] = 0.0
    scaled = reward / np.sqrt(self.ret_rms.var + 1e-8)
    return np.clip(scaled, -self.config.clip_reward, self.config.clip_reward)

  def attach(self, workers: workers.RolloutWorkers) -> None:
    """`collect` steps `workers` next: fresh episodes, or the saved ones."""
    self._workers = workers
    if self.lagrangian:
      self._episode_errors = lagrangian.EpisodeErrors(
          workers.num_envs, lagrangian.skip_steps(self.config.episode_steps))
    if self._resume is None:
      self._obs = workers.reset()
      self._returns = np.zeros(workers.num_envs)  # for reward scaling.
      self._episode_returns = np.zeros(workers.num_envs)
      return
    rollout, self._resume = self._resume, None
    workers.load_state_dict(rollout['workers'])
    self._obs = rollout['obs']
    self._returns = rollout['returns']
    self._episode_returns = rollout['episode_returns']
    if self.lagrangian:
      self._episode_errors.load_state_dict(rollout['episode_errors'])

  def collect(self):
    """One rollout of num_steps per copy; returns (batch, stats)."""
    if self.config.executor == 'ray':
      rollout = self._workers.rollout(self.agent, self.obs_rms,
                                      self.config.num_steps)
      if self.config.norm_obs:  # the statistics, step by step as below.
        for obs in rollout.pop('raw_obs'):
          self.obs_rms.update(obs)
    else:
      rollout = self._local_rollout()
    self._obs = rollout.pop('next_obs')
    return self._batch(**rollout)

  def _local_rollout(self) -> dict[str, Any]:
    """Steps the copies num_steps times with the learner's policy."""
    c, workers, obs = self.config, self._workers, self._obs
    shape = (c.num_steps, workers.num_envs)
    b_obs = torch.zeros(shape + (self.obs_dim,))
    b_actions = torch.zeros(shape + (self.act_dim,))
    b_logprobs, b_values = torch.zeros(shape), torch.zeros(shape)
    rewards, ends, discounts, final_values = (np.zeros(shape) for _ in range(4))
    velocity_error, power = np.zeros(shape), np.zeros(shape)
    if self.lagrangian:  # what the cost's GAE and the dual step read.
      cost = {key: np.zeros(shape) for key in (
          'cost_values', 'final_cost_values', 'signed_error', 'targets')}
    for step in range(c.num_steps):
      nobs, action, logprob, value = self._policy_step(obs)
      b_obs[step], b_actions[step] = nobs, action
      b_logprobs[step], b_values[step] = logprob, value
      if self.lagrangian:
        with torch.no_grad():
          cost['cost_values'][step] = self.agent.get_cost_value(nobs).view(-1)
      # Step with the clipped action, store the raw sample (as SB3 does).
      clipped = np.clip(action.numpy(), -snake.ACTION_LIMIT,
                        snake.ACTION_LIMIT)
      out = workers.step(clipped)
      rewards[step], ends[step], discounts[step] = (out.reward, out.last,
                                                     out.discount)
      velocity_error[step] = np.abs(out.target - out.velocity)
      power[step] = out.power
      if out.last.any():
        final_values[step, out.last] = self._value(out.final_obs[out.last])
      if self.lagrangian:
        cost['signed_error'][step] = out.velocity - out.target
        cost['targets'][step] = out.target
        if out.last.any():
          cost['final_cost_values'][step, out.last] = self._cost_value(
              out.final_obs[out.last])
      obs = out.obs
    rollout = {'obs': b_obs, 'actions': b_actions, 'logprobs': b_logprobs,
               'values': b_values, 'rewards': rewards, 'ends': ends,
               'discounts': discounts, 'final_values': final_values,
               'velocity_error': velocity_error, 'power': power,
               'next_obs': obs, 'next_value': self._value(obs)}
    if self.lagrangian:
      rollout['cost'] = {**cost, 'next_cost_value': self._cost_value(obs)}
    return rollout

  def _lagrangian_phase(self) -> bool:
    """Whether the rollout being batched (it starts at global_step) is
    past the curriculum's reward phase (`lagrangian_start_step`)."""
    return self.global_step >= self.config.lagrangian_start_step

  def _cost_value(self, obs: np.ndarray) -> np.ndarray:
    """V_c of raw observations, as `_value` reads V."""
    nobs = torch.from_numpy(algorithm.normalize_obs(obs, self.obs_rms,
                                                    self.config))
    with torch.no_grad():
      return self.agent.get_cost_value(nobs).view(-1).numpy().astype(
          np.float64)

  def _batch(self, obs, actions, logprobs, values, rewards, ends, discounts,
             final_values, velocity_error, power, next_value, cost=None):
    """The update's batch (advantages, returns) and the rollout's figures.

    With `cost` (objective lagrangian: `_local_rollout`'s cost arrays) the
    rewards are -P / lagrangian_power_scale instead of the task's, and the
    batch and figures get the cost's (`_cost_batch`).
    """
    c = self.config
    if cost is not None and self._lagrangian_phase():
      if self.global_step < c.lagrangian_start_step + c.batch_size:
        # The curriculum's switch (`lagrangian_start_step`): another reward
        # from here on, so its running scale starts afresh.
        self.ret_rms = algorithm.RunningMeanStd(())
        self._returns = np.zeros_like(self._returns)
      rewards = lagrangian.rewards(power, c)
    raw_rewards, finished_returns = rewards, []
    rewards = np.zeros_like(raw_rewards)
    for step in range(c.num_steps):
      last = ends[step].astype(bool)
      rewards[step] = self._scale_rewards(raw_rewards[step], last)
      self._episode_returns += raw_rewards[step]
      finished_returns.extend(self._episode_returns[last])
      self._episode_returns[last] = 0.0
    advantages, returns = algorithm.compute_gae(
        rewards, values.numpy().astype(np.float64), ends, discounts,
        final_values, next_value, c.gamma, c.gae_lambda)
    batch = {
        'obs': obs.reshape(-1, self.obs_dim),
        'actions': actions.reshape(-1, self.act_dim),
        'logprobs': logprobs.reshape(-1),
        'values': values.reshape(-1),
        'advantages': torch.from_numpy(advantages.reshape(-1)).float(),
        'returns': torch.from_numpy(returns.reshape(-1)).float(),
    }
    stats = {
        'episode_return': (float(np.mean(finished_returns))
                           if finished_returns else math.nan),
        'reward_mean': float(raw_rewards.mean()),
        'velocity_error': float(velocity_error.mean()),
        'power': float(power.mean()),
    }
    if cost is not None:
      self._cost_batch(batch, stats, ends, discounts, velocity_error, **cost)
    return batch, stats

  def _cost_batch(self, batch, stats, ends, discounts, velocity_error,
                  cost_values, final_cost_values, signed_error, targets,
                  next_cost_value) -> None:
    """The cost's advantages and returns, and the dual step, into `batch`
    and `stats`: the per-step cost |v - v_t| (unscaled: the multipliers
    weigh it against the reward, which a drifting scale would change),
    then each target's multiplier from the |v̄ - v_t| of its episodes that
    ended in the rollout, then each sample's multiplier, after that step."""
    c = self.config
    cost_advantages, cost_returns = algorithm.compute_gae(
        velocity_error, cost_values, ends, discounts, final_cost_values,
        next_cost_value, c.gamma, c.gae_lambda)
    errors, episode_targets = [], []
    for step in range(c.num_steps):
      last = ends[step].astype(bool)
      errors.extend(self._episode_errors.add(signed_error[step], last))
      episode_targets.extend(targets[step][last])
    target_errors = lagrangian.target_errors(
        np.array(errors), np.array(episode_targets), self.multiplier_targets)
    if self._lagrangian_phase():
      self.multipliers = lagrangian.dual_step(self.multipliers,
                                              target_errors, c)
      sample_multipliers = self.multipliers[lagrangian.target_index(
          self.multiplier_targets, targets)]
    else:  # the curriculum's reward phase: the task's advantages alone.
      sample_multipliers = np.zeros_like(targets)
    batch.update({
        'cost_advantages': torch.from_numpy(
            cost_advantages.reshape(-1)).float(),
        'cost_returns': torch.from_numpy(cost_returns.reshape(-1)).float(),
        'cost_values': torch.from_numpy(cost_values.reshape(-1)).float(),
        'multipliers': torch.from_numpy(sample_multipliers.reshape(-1)).float(),
    })
    ended = np.array(errors)
    ended = ended[~np.isnan(ended)]
    stats.update({
        'lagrange_multiplier': float(self.multipliers.mean()),
        'lagrange_multiplier_max': float(self.multipliers.max()),
        'episode_velocity_error': (float(ended.mean()) if len(ended)
                                   else math.nan),
        'episode_velocity_error_max': (
            float(np.nanmax(target_errors))
            if not np.isnan(target_errors).all() else math.nan),
    })

  def make_workers(self):
    """The run's environment copies: worker processes, or Ray actors.

    Built as the saved ones were if any; without saved environments they
    start at the next episode index.
    """
    c = self.config
    first_episode = (self.episodes if self._resume is None
                     else self._resume['workers']['first_episode'])
    args = (_env_spec(c), c.num_workers, c.envs_per_worker, c.seed,
            int(first_episode), target_schedule(c), c.env_threads)
    if c.executor == 'ray':
      return ray_rollouts.RayRolloutWorkers(
          *args, config=c, obs_dim=self.obs_dim, act_dim=self.act_dim,
          address=c.ray_address)
    return workers.RolloutWorkers(*args)

  def train(self, out_dir: pathlib.Path | None = None, progress: bool = True,
            on_update: Callable[['Trainer'], None] | None = None,
            workers: workers.RolloutWorkers | None = None,
            until_update: int | None = None) -> None:
    """Runs updates until the budget is spent; checkpoints into out_dir.

    Args:
      out_dir: Run folder for log.csv and checkpoints, or None.
      progress: Show a tqdm bar.
      on_update: Called after every update.
      workers: Environments to keep using across calls (the caller closes
        them); by default the call starts and closes its own.
      until_update: Stop after this update instead of the last one.

    Raises:
      KeyboardInterrupt: After writing the checkpoint of the last completed
        update (if out_dir is set and it is newer than the last one).
    """
    c = self.config
    stop = c.num_updates if until_update is None else min(until_update,
                                                          c.num_updates)
    if self.update >= stop:
      return
    own_workers = workers is None
    bar = tqdm.tqdm(total=stop * c.batch_size,
                    initial=self.update * c.batch_size, unit='step',
                    disable=not progress, dynamic_ncols=True)
    unsaved = None  # the last completed update's state, if not on disk.
    try:
      if own_workers:
        workers = self.make_workers()
      if own_workers or workers is not self._workers:
        self.attach(workers)
      while self.update < stop:
        start = time.perf_counter()
        if c.anneal_lr:
          frac = 1.0 - self.update / c.num_updates
          self.optimizer.param_groups[0]['lr'] = frac * c.learning_rate
        batch, stats = self.collect()
        collected = time.perf_counter()
        losses = algorithm.ppo_update(self.agent, self.optimizer, batch, c,
                                      self.generator)
        done = time.perf_counter()
        self.update += 1
        self.global_step += c.batch_size
        self.episodes = workers.episodes_started()
        self.elapsed += done - start
        row = {
            'update': self.update, 'global_step': self.global_step,
            'episodes': self.episodes, 'time_s': self.elapsed,
            'sps': c.batch_size / (done - start),
            'collect_s': collected - start, 'update_s': done - collected,
            'learning_rate': self.optimizer.param_groups[0]['lr'],
            **stats, **losses}
        self.log.append({k: float(row[k]) for k in self.log_fields})
        bar.update(c.batch_size)
        bar.set_postfix(ret=f"{last_episode_return(self.log):.0f}",
                        verr=f"{stats['velocity_error']:.3f}",
                        sps=f"{row['sps']:.0f}")
        if out_dir is not None:
          # Snapshot first: a Ctrl-C then keeps every update in log.csv.
          unsaved = self._snapshot()
          _append_csv(out_dir / LOG_CSV, self.log[-1], self.log_fields)
          if (self.update % c.checkpoint_every == 0
              or self.update == c.num_updates):
            checkpoints.save_checkpoint(out_dir / CHECKPOINT, unsaved)
            unsaved = None
        if on_update is not None:
          on_update(self)
      if own_workers:  # the next `train` goes on with these episodes.
        self._resume = self._rollout_state()
    except KeyboardInterrupt:
      # Ctrl-C mid-update: the updates done since the last checkpoint are
      # kept; the interrupted one is redone on resume.
      if unsaved is not None:
        checkpoints.save_checkpoint(out_dir / CHECKPOINT, unsaved)
      raise
    finally:
      bar.close()
      if own_workers and workers is not None:
        workers.close()
        self._workers = None


def last_episode_return(log: list[dict[str, float]]) -> float:
  """Mean return of the latest update in which episodes ended (NaN: none)."""
  for row in reversed(log):
    if not math.isnan(row['episode_return']):
      return row['episode_return']
  return math.nan


# --- Files in the run folder --------------------------------------------------

def _append_csv(path: pathlib.Path, row: dict[str, float],
                fields: tuple[str, ...] = LOG_FIELDS) -> None:
  new = not path.exists()
  with path.open('a', newline='') as f:
    writer = csv.DictWriter(f, fieldnames=fields)
    if new:
      writer.writeheader()
    writer.writerow(row)


def _rewrite_csv(path: pathlib.Path, rows: list[dict[str, float]],
                 fields: tuple[str, ...] = LOG_FIELDS) -> None:
  with fileio.atomic_path(path) as tmp, tmp.open('w', newline='') as f:
    writer = csv.DictWriter(f, fieldnames=fields)
    writer.writeheader()
    writer.writerows(rows)


def plot_learning_curve(log: list[dict[str, float]],
                        path: pathlib.Path) -> None:
  """Episode return, velocity error, power and explained variance vs steps."""
  # Local: pyplot only for this figure, imported after choosing the
  # headless Agg backend (training needs none).
  import matplotlib
  matplotlib.use('Agg')
  import matplotlib.pyplot as plt
  steps = np.array([row['global_step'] for row in log]) / 1e6
  panels = (('episode_return', 'episode return'),
            ('velocity_error', '|v_t - v| (m/s)'),
            ('power', 'power (W)'),
            ('explained_variance', 'explained variance'))
  fig, axes = plt.subplots(2, 2, figsize=(9, 6), sharex=True)
  for ax, (key, label) in zip(axes.flat, panels):
    values = np.array([row[key] for row in log])
    keep = ~np.isnan(values)
    ax.plot(steps[keep], values[keep], '.-' if key == 'episode_return'
            else '-', lw=1)
    ax.set_ylabel(label)
    ax.grid(alpha=0.3)
  for ax in axes[1]:
    ax.set_xlabel('environment steps (M)')
  fig.suptitle('PPO training (training rollouts, stochastic policy)')
  fig.tight_layout()
  with fileio.atomic_path(path) as tmp:
    fig.savefig(tmp, dpi=100, format='png')
  plt.close(fig)


def log_summary(log: list[dict[str, float]], window: int = 20) -> dict:
  """Means over the first and last `window` updates, for the policy json.

  The two windows never overlap: a run of fewer than 2 * window updates
  compares its first and second halves (`window_updates` says how many
  updates each mean covers), and a one-update run has no first window
  (`first_*` None), so that equal first and last figures always mean that
  nothing changed, never that both averaged the same updates.
  """
  def mean(rows, key):
    values = [r[key] for r in rows if not math.isnan(r[key])]
    return float(np.mean(values)) if values else None
  width = min(window, len(log) // 2)
  head = log[:width]
  tail = log[-max(width, 1):] if log else []
  return {
      'updates': len(log),
      'global_step': int(log[-1]['global_step']) if log else 0,
      'train_time_s': float(log[-1]['time_s']) if log else 0.0,
      'window_updates': width,
      **{f'first_{k}': mean(head, k) for k in ('episode_return',
                                               'velocity_error', 'power')},
      **{f'last_{k}': mean(tail, k) for k in ('episode_return',
                                              'velocity_error', 'power')},
  }


# TensorBoard tags of the log's columns: CleanRL's names, so dashboards
# built for its runs read these; the task's own figures under charts/.
TENSORBOARD_TAGS = {
    'episode_return': 'charts/episodic_return',
    'learning_rate': 'charts/learning_rate', 'sps': 'charts/SPS',
    'velocity_error': 'charts/velocity_error', 'power': 'charts/power',
    'v_loss': 'losses/value_loss', 'pg_loss': 'losses/policy_loss',
    'entropy': 'losses/entropy', 'old_approx_kl': 'losses/old_approx_kl',
    'approx_kl': 'losses/approx_kl', 'clipfrac': 'losses/clipfrac',
    'explained_variance': 'losses/explained_variance',
    'action_std': 'charts/action_std',
    # objective lagrangian only (LAGRANGIAN_LOG_FIELDS).
    'lagrange_multiplier': 'charts/lagrange_multiplier',
    'lagrange_multiplier_max': 'charts/lagrange_multiplier_max',
    'episode_velocity_error': 'charts/episode_velocity_error',
    'episode_velocity_error_max': 'charts/episode_velocity_error_max',
    'cost_v_loss': 'losses/cost_value_loss',
    'cost_explained_variance': 'losses/cost_explained_variance'}
TENSORBOARD_DIR = 'tensorboard'


def tensorboard_problem() -> str | None:
  """None where tensorboard is installed, else what to install."""
  if importlib.util.find_spec('tensorboard') is None:
    return ("--tensorboard needs the tensorboard package: 'pip install "
            "tensorboard' (or snake-suite[tensorboard]); log.csv is written "
            'without it.')
  return None


def tensorboard_writer(out_dir: pathlib.Path, purge_step: int | None = None):
  """A `torch.utils.tensorboard.SummaryWriter` into out_dir/tensorboard.

  `purge_step` (the resumed run's global step) drops the events a killed
  run wrote after its last checkpoint, as log.csv is rewritten.

  Raises:
    ImportError: tensorboard is not installed, saying how to install it.
  """
  if problem := tensorboard_problem():
    raise ImportError(problem)
  # Local: tensorboard is optional (the `tensorboard` extra).
  from torch.utils.tensorboard import SummaryWriter
  return SummaryWriter(str(out_dir / TENSORBOARD_DIR), purge_step=purge_step)


def log_to_tensorboard(writer, row: dict[str, float]) -> None:
  """One update's log row, at its global step (NaN figures are left out:
  an update in which no episode ended has no return; so are the columns a
  reward run's row has not)."""
  step = int(row['global_step'])
  for key, tag in TENSORBOARD_TAGS.items():
    if key in row and not math.isnan(row[key]):
      writer.add_scalar(tag, row[key], step)


def run(config: PPOConfig, out_dir: str | pathlib.Path,
        overrides: dict[str, Any] | None = None, progress: bool = True,
        command: str | None = None, tensorboard: bool = False) -> Trainer:
  """Starts or resumes the run in `out_dir`; returns the finished Trainer.

  Args:
    config: Hyperparameters of a fresh run.
    out_dir: Run folder; a checkpoint there is resumed.
    overrides: Fields set explicitly (CLI flags). On resume they must equal
      the saved config, except those in `RESUMABLE_OVERRIDES`.
    progress: Show a tqdm bar.
    command: The command line, recorded in the exported policy's json.
    tensorboard: Also log every update to out_dir/tensorboard (CleanRL's
      tags, `TENSORBOARD_TAGS`); needs the tensorboard package.

  Raises:
    ImportError: tensorboard asked for and not installed (before any work).
    checkpoints.CheckpointError: Unreadable or incompatible checkpoint, or
      overrides that contradict it.
    locks.FolderLockedError: Another run holds `out_dir`.
  """
  out_dir = pathlib.Path(out_dir)
  if tensorboard and (problem := tensorboard_problem()):
    raise ImportError(problem)  # before any work.
  with locks.folder_lock(out_dir):  # creates out_dir
    return _run(config, out_dir, overrides, progress, command, tensorboard)


def _run(config: PPOConfig, out_dir: pathlib.Path,
         overrides: dict[str, Any] | None, progress: bool,
         command: str | None, tensorboard: bool = False) -> Trainer:
  """`run` in a folder whose lock this process holds."""
  checkpoint = out_dir / CHECKPOINT
  # A run killed while writing a checkpoint leaves its temporary file; the
  # checkpoint itself is whole (os.replace), so the leftover is garbage.
  fileio.remove_torn_writes(out_dir)
  state = None
  if checkpoint.exists():
    state = checkpoints.load_checkpoint(checkpoint)
    saved = state['config']
    for key, value in (overrides or {}).items():
      if key in RESUMABLE_OVERRIDES:
        setattr(saved, key, value)
      elif getattr(saved, key) != value:
        raise checkpoints.CheckpointError(
            f'{checkpoint}: saved run has {key}={getattr(saved, key)!r}, '
            f'the command asks for {value!r}; use another --out or drop '
            'the flag.')
    config = saved
    for key in ('agent', 'optimizer', 'ret_rms', 'rng', 'update',
                'global_step', 'episodes', 'elapsed', 'log'):
      if key not in state:
        raise checkpoints.CheckpointError(
            f'{checkpoint}: not a training checkpoint (no {key!r}).')
  try:
    trainer = Trainer(config, state)
  except (RuntimeError, ValueError, KeyError, TypeError) as e:
    raise checkpoints.CheckpointError(f'{checkpoint}: does not fit this code '
                                      f'({type(e).__name__}: {e}).') from e
  if state is not None:
    # Updates after the last checkpoint were lost with the process.
    _rewrite_csv(out_dir / LOG_CSV, trainer.log, trainer.log_fields)
    print(f'resuming {checkpoint} at update {trainer.update} '
          f'({trainer.global_step} steps)', file=sys.stderr)
  elif (out_dir / LOG_CSV).exists():
    (out_dir / LOG_CSV).unlink()
  fileio.write_text(out_dir / CONFIG_JSON,
                    json.dumps(config.to_dict(), indent=2) + '\n')

  last_plot = [time.monotonic()]
  writer = (tensorboard_writer(out_dir, purge_step=trainer.global_step or None)
            if tensorboard else None)

  def on_update(t: Trainer) -> None:
    if writer is not None:
      log_to_tensorboard(writer, t.log[-1])
    # At checkpoints, at most every PLOT_INTERVAL_S: plotting takes ~0.3 s.
    if (t.update % t.config.checkpoint_every == 0
        and time.monotonic() - last_plot[0] > PLOT_INTERVAL_S):
      plot_learning_curve(t.log, out_dir / CURVE_PNG)
      last_plot[0] = time.monotonic()

  try:
    trainer.train(out_dir, progress=progress, on_update=on_update)
  finally:
    if writer is not None:
      writer.close()
  plot_learning_curve(trainer.log, out_dir / CURVE_PNG)
  summary = {'command': command, 'log_summary': log_summary(trainer.log),
             # Which robot it learned on, and what the run cost.
             'model_sha256': search.model_sha256(config.episode_steps,
                                                 config.seed, None),
             'load_average_at_end': list(os.getloadavg())}
  checkpoints.export_policy(trainer.state_dict(), out_dir, summary)
  return trainer

