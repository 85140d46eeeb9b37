"""Record an episode of a gait to a Rerun .rrd file and read it back.

    python examples/record_and_replay.py --out gait.rrd
    rerun gait.rrd        # opens the recording where a display exists

The same with the command line: `snake-suite replay --gait 1.0,0.2,80,120
--save gait.rrd`; add `--policy pretrained` for PPO side by side.
"""

import argparse

from snake_suite import suite
from snake_suite.agents import GaitEquation, controllers
from snake_suite.visualisation import recording


def main(argv=None):
  parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  parser.add_argument('--gait', default='1.0,0.2,80,120',
                      help='OMEGA,Y,A,LAMBDA (A and LAMBDA in degrees)')
  parser.add_argument('--target-velocity', type=float, default=0.15)
  parser.add_argument('--steps', type=int, default=300)
  parser.add_argument('--seed', type=int, default=0)
  parser.add_argument('--out', default='gait.rrd')
  args = parser.parse_args(argv)

  params = controllers.parse_gait(args.gait)
  env = suite.load('snake', 'track_velocity', task_kwargs={
      'target_velocity': args.target_velocity, 'random': args.seed})
  episode = recording.record_episode(
      env, GaitEquation(**params), args.steps,
      metadata={'controller': 'gait_equation', 'parameters': params,
                'seed': args.seed})
  path = recording.save_rrd(args.out, {'gait': episode})

  contents = recording.read_rrd(path)  # Rerun's own reader.
  velocity = contents.column('summary/gait/velocity/forward',
                             'Scalars:scalars')
  print(f'Recorded {len(velocity)} steps, mean v {velocity.mean():.3f} m/s, '
        f'to {path}.')
  print(f'Open it with: rerun {path}')
  return path


if __name__ == '__main__':
  main()
