"""Stable-Baselines3 PPO on a registered SnakeSuite id (pip install stable-baselines3).

    python examples/sb3_ppo.py --timesteps 200000 --envs 8

The hyperparameters are the in-house PPO's (`snake_suite.agents.ppo.PPOConfig`:
128 steps per copy, 10 epochs, minibatch 512, lr 3e-4, gamma 0.99, GAE 0.95,
2 x 200 tanh networks) with SB3's own observation and reward normalisation
(`VecNormalize`): the setting `benchmarks/ppo_speed.py` measured equal returns
with at equal steps.
"""

import argparse

import gymnasium

import snake_suite.wrappers.gym_env  # noqa: F401  (registers SnakeSuite/...)


def main(argv=None) -> float:
  """Trains; returns the mean return of the last finished episodes."""
  parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  parser.add_argument('--env-id', default='SnakeSuite/TrackVelocity-v0')
  parser.add_argument('--timesteps', type=int, default=200_000)
  parser.add_argument('--envs', type=int, default=8)
  parser.add_argument('--n-steps', type=int, default=128)
  parser.add_argument('--episode-steps', type=int, default=1000)
  parser.add_argument('--seed', type=int, default=0)
  args = parser.parse_args(argv)

  import torch
  from stable_baselines3 import PPO
  from stable_baselines3.common.env_util import make_vec_env
  from stable_baselines3.common.vec_env import VecNormalize

  venv = VecNormalize(make_vec_env(
      lambda: gymnasium.make(args.env_id, episode_steps=args.episode_steps),
      n_envs=args.envs, seed=args.seed), gamma=0.99)
  model = PPO('MlpPolicy', venv, n_steps=args.n_steps,
              batch_size=min(512, args.n_steps * args.envs), n_epochs=10,
              learning_rate=3e-4, gamma=0.99, gae_lambda=0.95, seed=args.seed,
              policy_kwargs={'net_arch': [200, 200],
                             'activation_fn': torch.nn.Tanh}, verbose=0)
  model.learn(total_timesteps=args.timesteps)
  returns = [info['r'] for info in model.ep_info_buffer]
  venv.close()
  mean = float(sum(returns) / len(returns)) if returns else float('nan')
  print(f'{args.timesteps} steps: mean return of the last {len(returns)} '
        f'episodes {mean:.1f}')
  return mean


if __name__ == '__main__':
  main()
