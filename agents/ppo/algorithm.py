"""PPO for continuous actions on dm_env environments (Bing et al. 2019, sec. 5).

Read like CleanRL's `ppo_continuous_action.py`: one `PPOConfig` dataclass,
an `Agent` with a Gaussian policy (state-independent log-std) and a separate
value network, a visible GAE loop and named loss terms. From SB3 it takes
running observation (and return) normalisation, frozen at evaluation and
saved with the model, and bootstrapping at time limits: a dm_env episode
that ends LAST with discount 1 was cut by the clock, not finished, so its
last reward is followed by `gamma * V(final observation)`.

The training loop and checkpoints are in `ppo.train`;
the parallel environments in `ppo.workers`.

    from snake_suite.agents import ppo
    policy = ppo.load_pretrained()      # policy(timestep) -> action
"""

from __future__ import annotations

import dataclasses
import importlib.resources
import io
import json
import math
import os
import pathlib
import pickle
from typing import Any, Callable, Sequence

import numpy as np
import torch
from torch import nn
from torch.distributions.normal import Normal

from snake_suite.protocol import tables
from snake_suite.tasks import snake
from snake_suite.utils import fileio

OBS_DIM = 26  # the paper's observation (Table 2), the default snake's.
ACT_DIM = 8  # one servo target per joint of the default snake.
# Other snakes (n_modules) and tasks size the networks from their specs
# (`workers.EnvSpec.dims`); a checkpoint carries its sizes in its weights.
CHECKPOINT_FORMAT = 'snake_suite.ppo/1'
EXECUTORS = ('local', 'ray')
# What a run optimises (`PPOConfig.objective`): the task's reward, or least
# power under the tracking constraint (docs/ppo.md, "Constrained PPO
# (PPO-Lagrangian)").
OBJECTIVES = ('reward', 'lagrangian')
# The tasks whose constraint |v̄ - v_t| <= tolerance is their objective: the
# velocity-tracking ones (the follow_* tasks track a position instead).
LAGRANGIAN_TASKS = ('track_velocity', 'track_velocity_torque',
                    'track_velocity_wheelless')
PRETRAINED_POLICY = 'ppo_policy.pt'
PRETRAINED_CONFIG = 'ppo_policy.json'


@dataclasses.dataclass
class PPOConfig:
  """Every hyperparameter of a training run; saved with its checkpoints."""

  seed: int = 1
  """Seeds torch (weights, action noise, minibatches) and the environments."""
  domain: str = 'snake'
  """Suite domain of the training environment."""
  task: str = 'track_velocity'
  """Task of the domain (`snake-suite list`)."""
  task_kwargs: dict = dataclasses.field(default_factory=dict)
  """Task or snake constants, e.g. {"n_modules": 12} (JSON on the CLI)."""
  total_timesteps: int = 3_000_000
  """Environment steps of the whole run (the paper's 3 M)."""
  num_workers: int = 2
  """Worker processes stepping environment copies (0: in the learner)."""
  envs_per_worker: int = 8
  """Environment copies per worker; the policy acts on all in one batch."""
  executor: str = 'local'
  """Where the copies step: 'local' (worker processes on this machine) or
  'ray' (num_workers rollout actors on a Ray cluster, each holding a copy
  of the policy; `ray_rollouts`)."""
  ray_address: str | None = None
  """The Ray cluster (HOST:PORT of `ray start --head`, or 'auto'); None
  starts a local Ray instance, or uses RAY_ADDRESS if set."""
  env_threads: int = 1
  """Threads stepping the physics of each worker's copies (the vector
  env's nthread). With num_workers=0, 2 runs all copies' physics on two
  cores in one process."""
  num_steps: int = 128
  """Steps per copy per rollout; batch = num_steps * number of copies."""
  learning_rate: float = 3e-4
  """Adam step size."""
  anneal_lr: bool = True
  """Decay the learning rate linearly to 0 over the run."""
  gamma: float = 0.99
  """Discount factor."""
  gae_lambda: float = 0.95
  """lambda of generalised advantage estimation."""
  num_minibatches: int = 4
  """Minibatches per epoch; minibatch = batch / num_minibatches."""
  update_epochs: int = 10
  """Passes over each batch."""
  norm_adv: bool = True
  """Normalise advantages per minibatch."""
  clip_coef: float = 0.2
  """Surrogate clipping epsilon."""
  clip_vloss: bool = False
  """Clip value updates too (SB3 leaves this off: it depends on reward scale)."""
  ent_coef: float = 0.0
  """Entropy bonus coefficient."""
  vf_coef: float = 0.5
  """Value loss coefficient."""
  max_grad_norm: float = 0.5
  """Global gradient norm clip."""
  target_kl: float | None = None
  """Stop an update's epochs once approx_kl exceeds this (None: never)."""
  policy_hidden: tuple[int, ...] = (200, 200)
  """Hidden ReLU layers of the policy (the paper's 26-200-200-8)."""
  value_hidden: tuple[int, ...] = (200, 200)
  """Hidden ReLU layers of the separate value network."""
  init_log_std: float = -1.6
  """Initial log std of the action noise (std 0.2 of the +-1.5 range). In
  200 k-step pilots, -0.5 (std 0.6) stayed at 21 W, the noise jerking the
  servos, and its mean action did not move the snake; -1.6 was at 6.6 W
  after 100 k steps."""
  norm_obs: bool = True
  """Running mean/std normalisation of observations."""
  norm_reward: bool = True
  """Scale rewards by the running std of the discounted return (SB3)."""
  clip_obs: float = 10.0
  """Clip normalised observations to +-clip_obs."""
  clip_reward: float = 10.0
  """Clip scaled rewards to +-clip_reward."""
  schedule: tuple[float, ...] = snake.TRAINING_SCHEDULE
  """Target velocities, m/s, iterated one per episode (the paper's)."""
  warmup_episodes: int = 100
  """The first episodes all use warmup_velocity (the paper: 100)."""
  warmup_velocity: float = 0.10
  """Target velocity of the warm-up episodes, m/s."""
  episode_steps: int = snake.EPISODE_STEPS
  """Control steps per episode."""
  checkpoint_every: int = 10
  """Write a checkpoint every this many updates (and at the end)."""
  torch_threads: int = 1
  """Torch threads of the update phase. 2 is 1.6x faster on an idle 2-core
  machine but 20x slower when another process holds a core (OpenMP threads
  wait for each other), so 1 by default."""
  objective: str = 'reward'
  """What the policy optimises: 'reward' (the task's reward: the paper's)
  or 'lagrangian' (PPO-Lagrangian: least joint power subject to
  |v̄ - v_t| <= lagrangian_tolerance for every target, one Lagrange
  multiplier per target learned by dual ascent; local executor, velocity
  tasks only)."""
  lagrangian_tolerance: float = 0.01
  """Objective lagrangian: the constraint |v̄ - v_t| <= this, m/s (the
  paper's claim: tracking within 0.01 m/s)."""
  lagrangian_init: float = 1.0
  """Objective lagrangian: initial multiplier of every target, >= 0 (1:
  power and tracking advantages weigh equally at the start)."""
  lagrangian_lr: float = 10.0
  """Objective lagrangian: dual ascent step per m/s of violation, lambda +=
  lr * clip(J - tolerance, -tolerance, tolerance) per update in which the
  target's episodes ended (10: at most 0.1 per step at 0.01 m/s)."""
  lagrangian_power_scale: float = 50.0
  """Objective lagrangian: the reward is -P / this, W (50: the shipped
  policy's mean training power was 46 W)."""

  def __post_init__(self):
    self.policy_hidden = tuple(int(h) for h in self.policy_hidden)
    self.value_hidden = tuple(int(h) for h in self.value_hidden)
    self.schedule = tuple(float(v) for v in self.schedule)
    for name, (check, wanted) in _FIELD_RULES.items():
      value = getattr(self, name)
      if not check(value):
        raise ValueError(f'PPOConfig.{name} (--{name.replace("_", "-")}) '
                         f'must be {wanted}, got {value!r}.')
    if self.objective == 'lagrangian':
      if self.executor != 'local':
        raise ValueError(
            "PPOConfig.objective lagrangian runs with executor 'local' only "
            '(--executor local): the Ray rollout actors do not return the '
            'cost critic\'s values or the signed tracking error it needs.')
      if self.domain != 'snake' or self.task not in LAGRANGIAN_TASKS:
        raise ValueError(
            f'PPOConfig.objective lagrangian constrains velocity tracking: '
            f'task must be one of {LAGRANGIAN_TASKS} of domain snake, got '
            f'{self.domain}/{self.task}.')
    else:
      changed = [f.name for f in dataclasses.fields(self)
                 if f.name.startswith('lagrangian_')
                 and getattr(self, f.name) != f.default]
      if changed:
        flags = ', '.join('--' + n.replace('_', '-') for n in changed)
        raise ValueError(f'PPOConfig.{changed[0]} ({flags}) applies only '
                         "with objective 'lagrangian' (--objective "
                         f'lagrangian); objective is {self.objective!r}.')
    if self.executor == 'ray' and self.num_workers < 1:
      raise ValueError('PPOConfig.executor ray needs num_workers >= 1 '
                       '(--num-workers: the rollout actors).')
    if self.batch_size % self.num_minibatches:
      raise ValueError(f'batch_size {self.batch_size} (num_steps * num_envs) '
                       f'must be divisible by num_minibatches '
                       f'{self.num_minibatches}.')

  @property
  def num_envs(self) -> int:
    return max(self.num_workers, 1) * self.envs_per_worker

  @property
  def batch_size(self) -> int:
    return self.num_steps * self.num_envs

  @property
  def minibatch_size(self) -> int:
    return self.batch_size // self.num_minibatches

  @property
  def num_updates(self) -> int:
    return max(1, -(-self.total_timesteps // self.batch_size))

  def to_dict(self) -> dict[str, Any]:
    return dataclasses.asdict(self)

  @classmethod
  def from_dict(cls, values: dict[str, Any]) -> 'PPOConfig':
    fields = {f.name for f in dataclasses.fields(cls)}
    unknown = set(values) - fields
    if unknown:
      raise ValueError(f'unknown PPOConfig fields {sorted(unknown)}.')
    return cls(**values)


def _is_int(minimum: int, maximum: float = math.inf):
  return lambda v: isinstance(v, (int, np.integer)) and not isinstance(
      v, bool) and minimum <= v <= maximum


# The longest run a config accepts: 3,000 times the paper's 3 M steps,
# about two months at 2,000 vector steps/s (docs/benchmarks.md, "Speed"); beyond it a typo
# (10**30) would only be found out as a run that never ends.
MAX_TOTAL_TIMESTEPS = 10**10


def _is_float(low: float, high: float = math.inf, low_open: bool = True):
  def check(v) -> bool:
    if isinstance(v, bool) or not isinstance(v, (int, float, np.number)):
      return False
    v = float(v)
    return (math.isfinite(v) and (v > low if low_open else v >= low)
            and v <= high)
  return check


# Valid values of the fields, checked when a config is made, so that a bad
# flag or API argument fails before any work (and names the field).
_FIELD_RULES: dict[str, tuple[Callable[[Any], bool], str]] = {
    'total_timesteps': (_is_int(1, MAX_TOTAL_TIMESTEPS),
                        f'an integer in [1, {MAX_TOTAL_TIMESTEPS:.0e}] '
                        '(MAX_TOTAL_TIMESTEPS)'),
    **{name: (_is_int(1), 'an integer >= 1') for name in (
        'envs_per_worker', 'num_steps', 'num_minibatches',
        'update_epochs', 'episode_steps', 'checkpoint_every',
        'torch_threads', 'env_threads')},
    **{name: (_is_int(0), 'an integer >= 0') for name in (
        'num_workers', 'warmup_episodes', 'seed')},
    **{name: (_is_float(0.0, 1.0), 'in (0, 1]') for name in (
        'gamma', 'gae_lambda')},
    **{name: (_is_float(0.0), 'a finite number > 0') for name in (
        'learning_rate', 'clip_coef', 'max_grad_norm', 'clip_obs',
        'clip_reward', 'warmup_velocity')},
    **{name: (_is_float(0.0, low_open=False), 'a finite number >= 0')
       for name in ('ent_coef', 'vf_coef')},
    'init_log_std': (_is_float(-math.inf), 'a finite number'),
    'target_kl': (lambda v: v is None or _is_float(0.0)(v),
                  'None or a finite number > 0'),
    'schedule': (lambda v: len(v) > 0 and all(map(_is_float(0.0), v)),
                 'a non-empty list of target velocities > 0'),
    'policy_hidden': (lambda v: all(h >= 1 for h in v), 'layer sizes >= 1'),
    'executor': (lambda v: v in EXECUTORS, f'one of {EXECUTORS}'),
    'objective': (lambda v: v in OBJECTIVES, f'one of {OBJECTIVES}'),
    **{name: (_is_float(0.0), 'a finite number > 0') for name in (
        'lagrangian_tolerance', 'lagrangian_lr', 'lagrangian_power_scale')},
    'lagrangian_init': (_is_float(0.0, low_open=False),
                        'a finite number >= 0'),
    'ray_address': (lambda v: v is None or (isinstance(v, str) and v.strip()),
                    'None or a Ray address HOST:PORT'),
    'value_hidden': (lambda v: all(h >= 1 for h in v), 'layer sizes >= 1'),
}


# --- Networks -----------------------------------------------------------------

def layer_init(layer: nn.Linear, std: float = np.sqrt(2),
               bias_const: float = 0.0) -> nn.Linear:
  nn.init.orthogonal_(layer.weight, std)
  nn.init.constant_(layer.bias, bias_const)
  return layer


def _mlp(in_dim: int, hidden: tuple[int, ...], out_dim: int,
         out_std: float) -> nn.Sequential:
  layers, width = [], in_dim
  for h in hidden:
    layers += [layer_init(nn.Linear(width, h)), nn.ReLU()]
    width = h
  layers.append(layer_init(nn.Linear(width, out_dim), std=out_std))
  return nn.Sequential(*layers)


class Agent(nn.Module):
  """Gaussian policy with state-independent log-std, and a value network.

  With `objective='lagrangian'` it also holds `cost_critic`, a second value
  network (the same layers as `critic`) for the tracking cost, built after
  the policy so that the policy's initial weights are those of the reward
  objective at the same seed. Otherwise `cost_critic` is None and the
  module is exactly the reward objective's. Acting reads only the policy.
  """

  def __init__(self, config: PPOConfig, obs_dim: int = OBS_DIM,
               act_dim: int = ACT_DIM):
    super().__init__()
    self.critic = _mlp(obs_dim, config.value_hidden, 1, out_std=1.0)
    self.actor_mean = _mlp(obs_dim, config.policy_hidden, act_dim,
                           out_std=0.01)
    self.actor_logstd = nn.Parameter(
        torch.full((1, act_dim), float(config.init_log_std)))
    self.cost_critic = (_mlp(obs_dim, config.value_hidden, 1, out_std=1.0)
                        if config.objective == 'lagrangian' else None)

  def get_value(self, x: torch.Tensor) -> torch.Tensor:
    return self.critic(x)

  def get_cost_value(self, x: torch.Tensor) -> torch.Tensor:
    """V_c(x), the discounted tracking cost to come (objective lagrangian)."""
    return self.cost_critic(x)

  def reward_parameters(self) -> list[nn.Parameter]:
    """The policy's and the reward critic's parameters: all but the cost
    critic's (their gradient norm is clipped apart from the cost critic's)."""
    cost = {id(p) for p in (self.cost_critic.parameters()
                            if self.cost_critic is not None else ())}
    return [p for p in self.parameters() if id(p) not in cost]

  def get_action_and_value(self, x: torch.Tensor,
                           action: torch.Tensor | None = None,
                           generator: torch.Generator | None = None):
    """Samples (or scores) an action; returns action, log-prob, entropy, V."""
    action_mean = self.actor_mean(x)
    action_std = torch.exp(self.actor_logstd.expand_as(action_mean))
    probs = Normal(action_mean, action_std)
    if action is None:
      noise = torch.randn(action_mean.shape, generator=generator)
      action = action_mean + action_std * noise
    return (action, probs.log_prob(action).sum(1), probs.entropy().sum(1),
            self.critic(x))


# --- Normalisation (SB3's RunningMeanStd) --------------------------------------

class RunningMeanStd:
  """Running mean and variance, merged batch by batch (Chan et al.)."""

  def __init__(self, shape: tuple[int, ...] = (), epsilon: float = 1e-4):
    self.mean = np.zeros(shape, np.float64)
    self.var = np.ones(shape, np.float64)
    self.count = epsilon

  def update(self, x: np.ndarray) -> None:
    x = np.asarray(x, np.float64)
    batch_mean, batch_var, batch_count = x.mean(0), x.var(0), x.shape[0]
    delta = batch_mean - self.mean
    total = self.count + batch_count
    self.mean = self.mean + delta * batch_count / total
    m2 = (self.var * self.count + batch_var * batch_count
          + delta ** 2 * self.count * batch_count / total)
    self.var = m2 / total
    self.count = total

  def state_dict(self) -> dict[str, Any]:
    return {'mean': torch.from_numpy(np.array(self.mean)),
            'var': torch.from_numpy(np.array(self.var)),
            'count': float(self.count)}

  def load_state_dict(self, state: dict[str, Any]) -> None:
    mean = state['mean'].numpy().astype(np.float64)
    if mean.shape != self.mean.shape:
      raise ValueError(f'normaliser shape {mean.shape}, expected '
                       f'{self.mean.shape}')
    self.mean, self.var = mean, state['var'].numpy().astype(np.float64)
    self.count = float(state['count'])


def normalize_obs(obs: np.ndarray, rms: RunningMeanStd,
                  config: PPOConfig) -> np.ndarray:
  """Frozen normalisation: (obs - mean) / std, clipped; float32."""
  if not config.norm_obs:
    return np.asarray(obs, np.float32)
  out = (obs - rms.mean) / np.sqrt(rms.var + 1e-8)
  return np.clip(out, -config.clip_obs, config.clip_obs).astype(np.float32)


# --- Advantages ---------------------------------------------------------------

def compute_gae(rewards: np.ndarray, values: np.ndarray, ends: np.ndarray,
                end_discounts: np.ndarray, final_values: np.ndarray,
                next_value: np.ndarray, gamma: float,
                gae_lambda: float) -> tuple[np.ndarray, np.ndarray]:
  """GAE(lambda) over a rollout of shape (num_steps, num_envs).

  Args:
    rewards: r_t of each step.
    values: V(s_t) of the observation each action was taken in.
    ends: 1 where step t ended its episode (dm_env LAST), else 0.
    end_discounts: The environment's discount at step t; read where
      ends[t]: 1 at a time limit (bootstrap), 0 at a true termination.
    final_values: V(final observation) where ends[t], else ignored.
    next_value: V of the observation after the rollout's last step.
    gamma: Discount factor.
    gae_lambda: GAE lambda.

  Returns:
    (advantages, returns), both shaped like `rewards`.
  """
  num_steps = rewards.shape[0]
  advantages = np.zeros_like(rewards, dtype=np.float64)
  lastgaelam = 0.0
  for t in reversed(range(num_steps)):
    nextnonterminal = 1.0 - ends[t]
    nextvalues = next_value if t == num_steps - 1 else values[t + 1]
    # After an episode end the next state is the final observation, worth
    # gamma * discount * V(final): the clock cut the episode, it goes on.
    bootstrap = (nextnonterminal * nextvalues
                 + ends[t] * end_discounts[t] * final_values[t])
    delta = rewards[t] + gamma * bootstrap - values[t]
    lastgaelam = delta + gamma * gae_lambda * nextnonterminal * lastgaelam
    advantages[t] = lastgaelam
  return advantages, advantages + values


def explained_variance(y_pred: np.ndarray, y_true: np.ndarray) -> float:
  var_y = np.var(y_true)
  return float('nan') if var_y == 0 else float(1 - np.var(y_true - y_pred)
                                               / var_y)


# --- The update ---------------------------------------------------------------

def _value_loss(newvalue: torch.Tensor, returns: torch.Tensor,
                values: torch.Tensor, config: PPOConfig) -> torch.Tensor:
  """0.5 * squared error of a critic, clipped as `config.clip_vloss` says."""
  if config.clip_vloss:
    v_loss_unclipped = (newvalue - returns) ** 2
    v_clipped = values + torch.clamp(newvalue - values, -config.clip_coef,
                                     config.clip_coef)
    v_loss_clipped = (v_clipped - returns) ** 2
    return 0.5 * torch.max(v_loss_unclipped, v_loss_clipped).mean()
  return 0.5 * ((newvalue - returns) ** 2).mean()


def _normalised(advantages: torch.Tensor, config: PPOConfig) -> torch.Tensor:
  if not config.norm_adv:
    return advantages
  return (advantages - advantages.mean()) / (advantages.std() + 1e-8)


def ppo_update(agent: Agent, optimizer: torch.optim.Optimizer,
               batch: dict[str, torch.Tensor], config: PPOConfig,
               generator: torch.Generator) -> dict[str, float]:
  """Minibatch epochs of the clipped surrogate; returns the update's stats.

  With `objective='lagrangian'` the batch also holds the cost critic's
  'cost_advantages', 'cost_returns' and 'cost_values', and 'multipliers'
  (lambda of each sample's target). The surrogate then reads the PPO-
  Lagrangian advantage (A_r - lambda * A_c) / (1 + lambda), A_r and A_c each
  normalised per minibatch if `norm_adv`; the cost critic's loss joins the
  value loss (times vf_coef), and its gradient norm is clipped to
  max_grad_norm apart from the rest, so that the cost's scale never
  shrinks the policy's step. The minibatches are drawn as for the reward.
  """
  b_obs, b_actions = batch['obs'], batch['actions']
  b_logprobs, b_advantages = batch['logprobs'], batch['advantages']
  b_returns, b_values = batch['returns'], batch['values']
  batch_size, minibatch_size = config.batch_size, config.minibatch_size
  lagrangian = config.objective == 'lagrangian'
  clipfracs = []
  approx_kl = old_approx_kl = torch.tensor(0.0)
  for _ in range(config.update_epochs):
    b_inds = torch.randperm(batch_size, generator=generator)
    for start in range(0, batch_size, minibatch_size):
      mb_inds = b_inds[start:start + minibatch_size]
      _, newlogprob, entropy, newvalue = agent.get_action_and_value(
          b_obs[mb_inds], b_actions[mb_inds])
      logratio = newlogprob - b_logprobs[mb_inds]
      ratio = logratio.exp()
      with torch.no_grad():
        old_approx_kl = (-logratio).mean()
        approx_kl = ((ratio - 1) - logratio).mean()
        clipfracs.append(
            ((ratio - 1.0).abs() > config.clip_coef).float().mean().item())

      mb_advantages = _normalised(b_advantages[mb_inds], config)
      if lagrangian:
        multipliers = batch['multipliers'][mb_inds]
        mb_cost_advantages = _normalised(batch['cost_advantages'][mb_inds],
                                         config)
        mb_advantages = ((mb_advantages - multipliers * mb_cost_advantages)
                         / (1.0 + multipliers))

      pg_loss1 = -mb_advantages * ratio
      pg_loss2 = -mb_advantages * torch.clamp(ratio, 1 - config.clip_coef,
                                              1 + config.clip_coef)
      pg_loss = torch.max(pg_loss1, pg_loss2).mean()

      v_loss = _value_loss(newvalue.view(-1), b_returns[mb_inds],
                           b_values[mb_inds], config)

      entropy_loss = entropy.mean()
      loss = pg_loss - config.ent_coef * entropy_loss + v_loss * config.vf_coef
      if lagrangian:
        cost_v_loss = _value_loss(
            agent.get_cost_value(b_obs[mb_inds]).view(-1),
            batch['cost_returns'][mb_inds], batch['cost_values'][mb_inds],
            config)
        loss = loss + cost_v_loss * config.vf_coef

      optimizer.zero_grad()
      loss.backward()
      if lagrangian:
        nn.utils.clip_grad_norm_(agent.reward_parameters(),
                                 config.max_grad_norm)
        nn.utils.clip_grad_norm_(agent.cost_critic.parameters(),
                                 config.max_grad_norm)
      else:
        nn.utils.clip_grad_norm_(agent.parameters(), config.max_grad_norm)
      optimizer.step()

    if config.target_kl is not None and approx_kl > config.target_kl:
      break

  cost_stats = {} if not lagrangian else {
      'cost_v_loss': cost_v_loss.item(),
      'cost_explained_variance': explained_variance(
          batch['cost_values'].numpy(), batch['cost_returns'].numpy())}
  return {
      'pg_loss': pg_loss.item(),
      'v_loss': v_loss.item(),
      'entropy': entropy_loss.item(),
      'old_approx_kl': old_approx_kl.item(),
      'approx_kl': approx_kl.item(),
      'clipfrac': float(np.mean(clipfracs)),
      'explained_variance': explained_variance(b_values.numpy(),
                                               b_returns.numpy()),
      'action_std': float(agent.actor_logstd.detach().exp().mean()),
      **cost_stats,
  }


# --- Checkpoints --------------------------------------------------------------

class CheckpointError(ValueError):
  """A checkpoint file that cannot be read or does not fit this code."""


def tensor_tree(tree: Any) -> Any:
  """`tree` (dicts, lists, tuples) with numpy arrays and scalars as tensors.

  A weights_only checkpoint holds tensors but no numpy objects. The tensors
  are copies: the arrays they came from change as training goes on.
  """
  if isinstance(tree, dict):
    return {key: tensor_tree(value) for key, value in tree.items()}
  if isinstance(tree, (list, tuple)):
    return type(tree)(tensor_tree(value) for value in tree)
  if isinstance(tree, (np.ndarray, np.generic)):
    return torch.from_numpy(np.array(tree))
  return tree


def numpy_tree(tree: Any) -> Any:
  """The inverse of `tensor_tree`: tensors back to numpy arrays (copies)."""
  if isinstance(tree, dict):
    return {key: numpy_tree(value) for key, value in tree.items()}
  if isinstance(tree, (list, tuple)):
    return type(tree)(numpy_tree(value) for value in tree)
  if isinstance(tree, torch.Tensor):
    return tree.numpy().copy()
  return tree


def save_checkpoint(path: str | os.PathLike, state: dict[str, Any]) -> None:
  """Writes `state` atomically (`fileio.write_bytes`).

  Serialised in memory first, then written by the project's writer: torch's
  own file writer turns a full disk or a file-size limit into a bare
  RuntimeError ("unexpected pos ..."), whereas `fileio` raises an OSError
  naming the checkpoint (the previous one stays intact either way).
  """
  state = dict(state, format=CHECKPOINT_FORMAT)
  buffer = io.BytesIO()
  torch.save(state, buffer)
  fileio.write_bytes(path, buffer.getvalue())


def load_checkpoint(path: str | os.PathLike,
                    required: tuple[str, ...] = ('config', 'agent',
                                                 'obs_rms')
                    ) -> dict[str, Any]:
  """Reads a checkpoint with `weights_only=True` and checks its format.

  Raises:
    FileNotFoundError: No file at `path`.
    CheckpointError: The file is corrupt, of another format, or lacks keys.
  """
  path = pathlib.Path(path)
  if not path.is_file():
    raise FileNotFoundError(f'no PPO checkpoint at {path}')
  try:
    data = path.read_bytes()
    state = torch.load(io.BytesIO(data), weights_only=True)
  except pickle.UnpicklingError as e:
    # Never pass on torch's advice to retry with weights_only=False: the
    # file holds Python objects, and loading it would run them.
    text = str(e).partition('WeightsUnpickler error:')[2].strip()
    detail = ' '.join(text.split('\n')[0].partition(' was not an allowed')[0]
                      .split())
    raise CheckpointError(f'{path}: refused: not a PPO checkpoint of this '
                          f'project ({detail or "not loadable as weights"}); '
                          'weights-only loading ran nothing in it. Delete or '
                          'replace it.') from None
  except Exception as e:
    raise CheckpointError(f'{path}: not a readable PPO checkpoint '
                          f'({type(e).__name__}: {e}); delete or replace '
                          'it.') from e
  if not isinstance(state, dict) or state.get('format') != CHECKPOINT_FORMAT:
    found = state.get('format') if isinstance(state, dict) else type(state)
    raise CheckpointError(f'{path}: format {found!r}, expected '
                          f'{CHECKPOINT_FORMAT!r}.')
  missing = [k for k in required if k not in state]
  if missing:
    raise CheckpointError(f'{path}: checkpoint lacks {missing}.')
  try:
    state['config'] = PPOConfig.from_dict(state['config'])
  except (TypeError, ValueError) as e:
    raise CheckpointError(f'{path}: incompatible config ({e}).') from e
  return state


def checkpoint_dims(state: dict[str, Any], path) -> tuple[int, int]:
  """(obs_dim, act_dim) of a loaded checkpoint, read from its tensors."""
  try:
    return (int(np.prod(state['obs_rms']['mean'].shape)),
            int(state['agent']['actor_logstd'].shape[-1]))
  except (KeyError, AttributeError, IndexError, TypeError) as e:
    raise CheckpointError(f'{path}: cannot tell the observation and action '
                          f'sizes ({type(e).__name__}: {e}).') from e


def agent_from_state(state: dict[str, Any], path) -> Agent:
  """Builds the Agent of a loaded checkpoint; names `path` on mismatch."""
  agent = Agent(state['config'], *checkpoint_dims(state, path))
  bad = [k for k, t in state['agent'].items() if torch.is_tensor(t)
         and t.is_floating_point() and not torch.isfinite(t).all()]
  if bad:
    raise CheckpointError(f'{path}: non-finite weights in {bad[:3]} (a '
                          'diverged run?); the policy would act NaN. Use an '
                          'earlier checkpoint.')
  try:
    agent.load_state_dict(state['agent'])
  except (RuntimeError, KeyError) as e:
    raise CheckpointError(f'{path}: weights do not fit the saved config '
                          f'({e}).') from e
  return agent


# --- Deterministic policy -----------------------------------------------------

class PPOPolicy:
  """A trained policy as `policy(timestep) -> action`, like the gaits.

  Acts with the mean action (no noise) on observations normalised with the
  frozen training statistics, clipped to the action range. The forward pass
  runs in numpy (float64) on a copy of the weights: a single observation
  costs microseconds, with no torch thread pool to contend for the cores.
  """

  def __init__(self, agent: Agent, obs_rms: RunningMeanStd,
               config: PPOConfig,
               observation_keys: Sequence[str] = snake.OBSERVATION_KEYS):
    self.agent = agent.eval()
    self.obs_rms = obs_rms
    self.config = config
    # The observation entries it was trained on, in order.
    self.observation_keys = tuple(observation_keys)
    self._layers = [(m.weight.detach().double().numpy().T.copy(),
                     m.bias.detach().double().numpy().copy())
                    for m in agent.actor_mean if isinstance(m, nn.Linear)]

  def mean_action(self, obs: np.ndarray) -> np.ndarray:
    """The unclipped mean action for flat observations (..., obs_dim)."""
    x = normalize_obs(obs, self.obs_rms, self.config).astype(np.float64)
    for i, (weight, bias) in enumerate(self._layers):
      x = x @ weight + bias
      if i < len(self._layers) - 1:
        x = np.maximum(x, 0.0)
    return x

  def __call__(self, timestep) -> np.ndarray:
    obs = snake.flatten_observation(timestep.observation,
                                    self.observation_keys)
    return np.clip(self.mean_action(obs), -snake.ACTION_LIMIT,
                   snake.ACTION_LIMIT)


def load_policy(path: str | os.PathLike) -> PPOPolicy:
  """The deterministic policy of a training checkpoint or exported policy.

  Raises:
    FileNotFoundError: No file at `path`.
    CheckpointError: Corrupt or incompatible file (the message names it).
  """
  state = load_checkpoint(path)
  obs_rms = RunningMeanStd((checkpoint_dims(state, path)[0],))
  try:
    obs_rms.load_state_dict(state['obs_rms'])
  except (KeyError, ValueError, AttributeError) as e:
    raise CheckpointError(f'{path}: bad observation normaliser ({e}).') from e
  if not (np.all(np.isfinite(obs_rms.mean))
          and np.all(np.isfinite(obs_rms.var))):
    raise CheckpointError(f'{path}: non-finite observation normaliser (a '
                          'diverged run?).')
  # Checkpoints before the tracking tasks hold no keys: the paper's 26.
  keys = tuple(state.get('observation_keys', snake.OBSERVATION_KEYS))
  return PPOPolicy(agent_from_state(state, path), obs_rms, state['config'],
                   keys)


def export_policy(state: dict[str, Any], out_dir: str | os.PathLike,
                  summary: dict[str, Any]) -> pathlib.Path:
  """Writes the small shippable policy: weights + normaliser + config json.

  Args:
    state: A training state (as saved by `ppo.train`).
    out_dir: Folder for `ppo_policy.pt` and `ppo_policy.json`.
    summary: Plain data for the json (training command, log summary).

  Returns:
    The path of the policy file.
  """
  out_dir = pathlib.Path(out_dir)
  config = state['config']
  config = config.to_dict() if isinstance(config, PPOConfig) else config
  path = out_dir / PRETRAINED_POLICY
  save_checkpoint(path, {'config': config, 'agent': state['agent'],
                         'obs_rms': state['obs_rms'],
                         'global_step': state.get('global_step', 0),
                         'observation_keys': list(state.get(
                             'observation_keys', snake.OBSERVATION_KEYS))})
  fileio.write_text(out_dir / PRETRAINED_CONFIG,
                    json.dumps({'config': config, **summary}, indent=2) + '\n')
  return path


def pretrained_metadata() -> dict[str, Any]:
  """The shipped policy's json: its config, command, log summary, model."""
  return tables.read_shipped_json(PRETRAINED_CONFIG)


def load_pretrained() -> PPOPolicy:
  """The policy shipped in `snake_suite/pretrained/` (deterministic).

  Raises:
    FileNotFoundError: The package was installed without the policy file.
  """
  resource = importlib.resources.files('snake_suite') / 'pretrained' / (
      PRETRAINED_POLICY)
  if not resource.is_file():
    raise FileNotFoundError(
        f'the pretrained PPO policy {resource} is missing from this '
        'installation; train one with `snake-suite train --out DIR` and '
        'load it with snake_suite.agents.ppo.load_policy(DIR/ppo_policy.pt).')
  with importlib.resources.as_file(resource) as path:
    return load_policy(path)


VARIANTS_FILE = 'ppo_variants.json'  # the shipped policies, by name.


def shipped_variants() -> dict[str, dict[str, str]]:
  """The shipped PPO policies: name -> policy file, training, results."""
  try:
    return tables.read_shipped_json(VARIANTS_FILE)
  except FileNotFoundError:
    return {}


def load_variant(name: str) -> PPOPolicy:
  """A shipped PPO variant by name (`shipped_variants()`).

  Raises:
    ValueError: Unknown name (the message lists the shipped ones).
  """
  variants = shipped_variants()
  if name not in variants:
    raise ValueError(f'no shipped PPO variant {name!r}; shipped: '
                     f'{sorted(variants)}.')
  with importlib.resources.as_file(tables.shipped(
      variants[name]['policy'])) as path:
    return load_policy(path)
