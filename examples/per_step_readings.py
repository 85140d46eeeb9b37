"""How steady each velocity reading is from step to step, per controller.

    python examples/per_step_readings.py --policy ppo:pretrained \
        --policy ppo:authors_seed1 --targets 0.05,0.15,0.25

Prints, per controller, target and reading, the means over the protocol's
8 replicate episodes of: the reading's episode mean, its per-step sd, the
fraction of steps within 0.02 m/s of v_t, and the mean r_v it would pay,
clipped (the suite's) and unclipped (the authors')
(`snake_suite.protocol.per_step`). A policy whose r_v is high while its
mean is far from v_t is collecting reward from a reading it makes jump.
"""

import argparse

from snake_suite.agents import controllers
from snake_suite.protocol import evaluation, per_step, replicates


def main(argv=None):
  parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  parser.add_argument('--policy', action='append', required=True,
                      help='controller spec (repeatable)')
  parser.add_argument('--targets', default='0.05,0.15,0.25',
                      help='target velocities, m/s, comma-separated')
  parser.add_argument('--replicates', type=int, default=replicates.REPLICATES)
  parser.add_argument('--steps', type=int, default=evaluation.EPISODE_STEPS)
  parser.add_argument('--skip', type=int, default=evaluation.SKIP_STEPS)
  args = parser.parse_args(argv)

  protocol = replicates.Replicates(k=args.replicates)
  targets = [float(t) for t in args.targets.split(',')]
  tables = {}
  for spec in args.policy:
    policy = controllers.resolve(spec).make()
    table = per_step.summarise(per_step.per_step_readings(
        policy, targets, protocol, args.steps, args.skip))
    tables[spec] = table
    print(f'\n{spec} ({protocol.k} replicates, steps {args.skip}-'
          f'{args.steps}):')
    print('  v_t    reading        mean    (replicates)      step sd  '
          'on target  r_v   r_v unclipped')
    for r in table.itertuples():
      print(f'  {r.target_velocity_mps:.3f}  {r.reading:13s} '
            f'{r.mean_mps:7.4f} ({r.mean_min_mps:.4f}-{r.mean_max_mps:.4f})'
            f'  {r.step_sd_mps:6.3f}   {r.on_target_fraction:5.2f}    '
            f'{r.mean_velocity_reward:.3f}  '
            f'{r.mean_velocity_reward_unclipped:.3f}')
  return tables


if __name__ == '__main__':
  main()
