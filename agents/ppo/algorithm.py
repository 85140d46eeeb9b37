"""PPO for continuous actions on dm_env environments (Bing et al. 2019, sec. 5).

Read like CleanRL's `ppo_continuous_action.py`: one `PPOConfig` dataclass
(`ppo.config`), an `Agent` with a Gaussian policy (state-independent
log-std) and a separate value network, a visible GAE loop and named loss
terms. From SB3 it takes running observation (and return) normalisation,
frozen at evaluation and saved with the model, and bootstrapping at time
limits: a dm_env episode that ends LAST with discount 1 was cut by the
clock, not finished, so its last reward is followed by
`gamma * V(final observation)`. `PPOPolicy` acts with a trained agent's
mean action.

The training loop is in `ppo.train`; checkpoints, policy files and the
shipped policies in `ppo.checkpoints`; the parallel environments in
`ppo.workers`.
"""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np
import torch
from torch import nn
from torch.distributions.normal import Normal

from snake_suite.agents.ppo.config import PPOConfig
from snake_suite.tasks import snake

OBS_DIM = 26  # the paper's observation (Table 2), the default snake's.
ACT_DIM = 8  # one servo target per joint of the default snake.
# Other snakes (n_modules) and tasks size the networks from their specs
# (`workers.EnvSpec.dims`); a checkpoint carries its sizes in its weights.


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
