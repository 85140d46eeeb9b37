"""Run a gait-equation gait and print the evaluation protocol's figures.

    python examples/run_gait.py --gait 1.0,0.2,80,120 --steps 1000 --skip 200
"""

import argparse

from snake_suite.agents import GaitEquation, controllers
from snake_suite.protocol import evaluation


def main(argv=None):
  parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  parser.add_argument('--gait', default='1.0,0.2,80,120',
                      help='OMEGA,Y,A,LAMBDA (A and LAMBDA in degrees)')
  parser.add_argument('--target-velocity', type=float, default=0.15)
  parser.add_argument('--steps', type=int, default=evaluation.EPISODE_STEPS)
  parser.add_argument('--skip', type=int, default=evaluation.SKIP_STEPS)
  parser.add_argument('--seed', type=int, default=0)
  args = parser.parse_args(argv)

  params = controllers.parse_gait(args.gait)
  policy = GaitEquation(**params)
  result = evaluation.evaluate(policy, args.target_velocity, steps=args.steps,
                               skip=args.skip, seed=args.seed)
  print(f'{policy!r}, {args.steps} steps, figures after step {args.skip}:')
  for name, value in result.as_row().items():
    if name != 'controller':
      print(f'  {name:22s} {value}')
  return result


if __name__ == '__main__':
  main()
