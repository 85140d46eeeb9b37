"""RLlib / Ray Tune: the env-creator signature, SnakeGymEnv(config).

    python examples/rllib_env.py --iterations 5

`env_config` is SnakeGymEnv's config dict: `task_name`, `task_kwargs`,
`render_mode`, and any task kwarg as a key; an unknown key raises a
ValueError naming the valid ones. RLlib hands the creator an `EnvContext`,
a dict, which SnakeGymEnv takes as it is.
"""

import argparse

from snake_suite.wrappers import gym_env


def env_creator(config):
  """What `ray.tune.registry.register_env` wants: config -> env."""
  return gym_env.SnakeGymEnv(config)


def main(argv=None) -> float | None:
  """Registers the env and trains `--iterations` PPO iterations (0: only
  builds the env through the creator); returns the last mean return."""
  parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  parser.add_argument('--iterations', type=int, default=5)
  parser.add_argument('--episode-steps', type=int, default=1000)
  args = parser.parse_args(argv)
  config = {'task_name': 'track_velocity',
            'episode_steps': args.episode_steps}
  env = env_creator(config)
  print('env from the creator:', env.observation_space, env.action_space)
  env.close()
  if args.iterations == 0:
    return None
  from ray.rllib.algorithms.ppo import PPOConfig
  from ray.tune.registry import register_env
  register_env('snake_suite', env_creator)
  algo = (PPOConfig().environment('snake_suite', env_config=config)
          .env_runners(num_env_runners=0).build_algo())
  value = None
  for i in range(args.iterations):
    result = algo.train()
    value = result.get('env_runners', {}).get('episode_return_mean')
    print(f'iteration {i + 1}: mean return {value}')
  algo.stop()
  return value


if __name__ == '__main__':
  main()
