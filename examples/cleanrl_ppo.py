"""A CleanRL-style single-file PPO loop on the fast vector env.

    python examples/cleanrl_ppo.py --total-timesteps 200000 --num-envs 8

`gymnasium.make_vec('SnakeSuite/TrackVelocity-v0', num_envs=N)` builds
`gym_vector.SnakeGymVectorEnv` (batched physics, NEXT_STEP auto-reset, as
CleanRL's loop expects), wrapped in Gymnasium's own vector wrappers as
CleanRL's ppo_continuous_action.py wraps its envs. Episode returns come
from `RecordEpisodeStatistics` through `infos['episode']` and its mask
`infos['_episode']`.
"""

import argparse

import gymnasium
import numpy as np
import torch
from gymnasium.wrappers import vector as wrappers
from torch import nn

import snake_suite.wrappers.gym_env  # noqa: F401  (registers SnakeSuite/...)


class Agent(nn.Module):
  """CleanRL's continuous actor-critic: tanh MLPs, state-free log std."""

  def __init__(self, obs_size: int, act_size: int, hidden: int = 64):
    super().__init__()
    mlp = lambda out: nn.Sequential(
        nn.Linear(obs_size, hidden), nn.Tanh(), nn.Linear(hidden, hidden),
        nn.Tanh(), nn.Linear(hidden, out))
    self.critic, self.actor_mean = mlp(1), mlp(act_size)
    self.actor_logstd = nn.Parameter(torch.zeros(1, act_size))

  def value(self, x):
    return self.critic(x)

  def act(self, x, action=None):
    mean = self.actor_mean(x)
    dist = torch.distributions.Normal(mean, self.actor_logstd.expand_as(
        mean).exp())
    if action is None:
      action = dist.sample()
    return (action, dist.log_prob(action).sum(1), dist.entropy().sum(1),
            self.critic(x))


def main(argv=None) -> list[float]:
  """Trains; returns the finished episodes' returns in order."""
  p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  p.add_argument('--env-id', default='SnakeSuite/TrackVelocity-v0')
  p.add_argument('--total-timesteps', type=int, default=200_000)
  p.add_argument('--num-envs', type=int, default=8)
  p.add_argument('--num-steps', type=int, default=128)
  p.add_argument('--episode-steps', type=int, default=1000)
  p.add_argument('--update-epochs', type=int, default=10)
  p.add_argument('--num-minibatches', type=int, default=4)
  p.add_argument('--seed', type=int, default=0)
  args = p.parse_args(argv)
  gamma, lam, clip, lr = 0.99, 0.95, 0.2, 3e-4
  torch.manual_seed(args.seed)

  envs = gymnasium.make_vec(args.env_id, num_envs=args.num_envs,
                            episode_steps=args.episode_steps)
  envs = wrappers.RecordEpisodeStatistics(envs)
  envs = wrappers.ClipAction(envs)
  envs = wrappers.NormalizeObservation(envs)
  envs = wrappers.TransformObservation(
      envs, lambda o: np.clip(o, -10, 10), envs.observation_space)
  envs = wrappers.NormalizeReward(envs, gamma=gamma)
  envs = wrappers.TransformReward(envs, lambda r: np.clip(r, -10, 10))
  n, steps = args.num_envs, args.num_steps
  obs_size = envs.single_observation_space.shape[0]
  act_size = envs.single_action_space.shape[0]
  agent = Agent(obs_size, act_size)
  optimizer = torch.optim.Adam(agent.parameters(), lr=lr, eps=1e-5)
  obs_buf = torch.zeros((steps, n, obs_size))
  act_buf = torch.zeros((steps, n, act_size))
  logp_buf, rew_buf, done_buf, val_buf = (torch.zeros((steps, n))
                                          for _ in range(4))
  next_obs = torch.tensor(envs.reset(seed=args.seed)[0])
  next_done = torch.zeros(n)
  returns = []
  batch = n * steps
  for _ in range(max(1, args.total_timesteps // batch)):
    for t in range(steps):
      obs_buf[t], done_buf[t] = next_obs, next_done
      with torch.no_grad():
        action, logp, _, value = agent.act(next_obs)
      act_buf[t], logp_buf[t], val_buf[t] = action, logp, value.flatten()
      next_obs, reward, term, trunc, infos = envs.step(action.numpy())
      rew_buf[t] = torch.tensor(reward, dtype=torch.float32)
      next_obs = torch.tensor(next_obs)
      next_done = torch.tensor(np.logical_or(term, trunc), dtype=torch.float32)
      if '_episode' in infos:
        returns += [float(infos['episode']['r'][i])
                    for i in np.flatnonzero(infos['_episode'])]
    with torch.no_grad():  # GAE, CleanRL's (a time-limit end is not bootstrapped).
      next_value = agent.value(next_obs).flatten()
      adv = torch.zeros_like(rew_buf)
      last = 0
      for t in reversed(range(steps)):
        nonterminal = 1.0 - (next_done if t == steps - 1 else done_buf[t + 1])
        following = next_value if t == steps - 1 else val_buf[t + 1]
        delta = rew_buf[t] + gamma * following * nonterminal - val_buf[t]
        adv[t] = last = delta + gamma * lam * nonterminal * last
      ret = adv + val_buf
    b = lambda x: x.reshape((batch,) + x.shape[2:])
    b_obs, b_act, b_logp, b_adv, b_ret = map(b, (obs_buf, act_buf, logp_buf,
                                                 adv, ret))
    size = batch // args.num_minibatches
    for _ in range(args.update_epochs):
      for idx in torch.randperm(batch).split(size):
        _, logp, entropy, value = agent.act(b_obs[idx], b_act[idx])
        ratio = (logp - b_logp[idx]).exp()
        a = b_adv[idx]
        a = (a - a.mean()) / (a.std() + 1e-8)
        pg = torch.max(-a * ratio, -a * ratio.clamp(1 - clip, 1 + clip)).mean()
        loss = (pg + 0.5 * ((value.flatten() - b_ret[idx]) ** 2).mean()
                - 0.0 * entropy.mean())
        optimizer.zero_grad()
        loss.backward()
        nn.utils.clip_grad_norm_(agent.parameters(), 0.5)
        optimizer.step()
  envs.close()
  if returns:
    print(f'{len(returns)} episodes; last return {returns[-1]:.1f}')
  return returns


if __name__ == '__main__':
  main()
