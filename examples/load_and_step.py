"""Load the suite and step it with random actions.

    python examples/load_and_step.py --steps 50
"""

import argparse

import numpy as np

from snake_suite import suite


def main(argv=None):
  parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  parser.add_argument('--steps', type=int, default=100)
  parser.add_argument('--target-velocity', type=float, default=0.15)
  parser.add_argument('--seed', type=int, default=0)
  args = parser.parse_args(argv)

  env = suite.load('snake', 'track_velocity', task_kwargs={
      'target_velocity': args.target_velocity, 'random': args.seed})
  spec = env.action_spec()
  rng = np.random.default_rng(args.seed)
  timestep = env.reset()
  total = 0.0
  for step in range(1, args.steps + 1):
    timestep = env.step(rng.uniform(spec.minimum, spec.maximum, spec.shape))
    total += timestep.reward
    if step % 10 == 0 or step == args.steps:
      print(f'step {step:4d}  reward {timestep.reward:.4f}  '
            f'v {env.task.last_velocity:+.3f} m/s  '
            f'P {env.task.last_power:6.2f} W  '
            f'P_hat {env.task.last_normalised_power:.3f}')
  print(f'return over {args.steps} steps: {total:.3f}')
  return total


if __name__ == '__main__':
  main()
