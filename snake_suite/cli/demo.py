"""`snake-suite demo`: one short episode of a gait, its speed and power.

The quickest check that an installation works: it builds the default task,
slithers under the reference gait-equation gait and prints what the energy
metrics say about it.
"""

from __future__ import annotations

import argparse

import numpy as np

from snake_suite import suite
from snake_suite.agents import GaitEquation
from snake_suite.cli import CommandError, arguments
from snake_suite.physics import energy

# The grid's most efficient gait near 0.15 m/s (docs/benchmarks.md, "Speed": Figure 4), so that
# the demo's velocity reward against v_t = 0.15 m/s means something: the
# authors' convention, omega in pi rad/s.
DEMO_GAIT = (1.0, 0.3, 110.0, 100.0)  # omega, y, A (deg), lambda (deg)
DEMO_TARGET = 0.15  # m/s


def run_demo(steps: int = 300, skip: int = 100,
             gait: tuple[float, float, float, float] = DEMO_GAIT) -> dict:
  """Runs the gait for `steps` control steps; averages after `skip`."""
  env = suite.load('snake', 'track_velocity', task_kwargs={
      'target_velocity': DEMO_TARGET, 'episode_steps': steps, 'random': 0})
  policy = GaitEquation(*gait)
  timestep = env.reset()
  velocity, power, reward = [], [], []
  k = 0
  while not timestep.last():
    timestep = env.step(policy(timestep))
    k += 1
    if k > skip:
      velocity.append(env.task.last_velocity)
      power.append(env.task.last_power)
      reward.append(timestep.reward)
  v, p = float(np.mean(velocity)), float(np.mean(power))
  return dict(velocity_mps=v, power_w=p, appv_j_per_m=float(energy.appv(p, v)),
              mean_reward=float(np.mean(reward)))


def add_arguments(parser: argparse.ArgumentParser) -> None:
  parser.add_argument('--steps', type=arguments.episode_steps, default=300,
                      help='control steps (>= 2)')


def run(args: argparse.Namespace) -> int:
  if args.steps < 2:
    raise CommandError(f'--steps must be >= 2, got {args.steps}.')
  result = run_demo(args.steps, skip=min(100, args.steps // 2))
  omega, y, amplitude, lam = DEMO_GAIT
  print(f'gait equation omega={omega} pi rad/s, y={y}, A={amplitude} deg, '
        f'lambda={lam} deg, {args.steps} steps of 50 ms, v_t = {DEMO_TARGET} '
        'm/s')
  for key, value in result.items():
    print(f'  {key:>14}: {value:.4f}')
  return 0
