"""`snake-suite wave-search --out DIR --target V`: CMA-ES over the shaped
wave gait for least power at a tracked speed (`agents.wave_search`).
Resumable: rerun with the same --out."""

from __future__ import annotations

import argparse
import dataclasses

from snake_suite.agents import search, wave_search
from snake_suite.cli import arguments


def add_arguments(parser: argparse.ArgumentParser) -> None:
  fields = {f.name: f.default for f in
            dataclasses.fields(wave_search.WaveSearchConfig)}
  parser.add_argument('--out', required=True, type=arguments.output_folder,
                      help='run folder (rerun with the same one to resume)')
  parser.add_argument('--target', required=True,
                      type=arguments.target_velocity,
                      help='target velocity v_t, m/s of true velocity')
  parser.add_argument('--harmonics', type=arguments.positive_int,
                      default=fields['harmonics'],
                      help='harmonics H of the wave shape (default %(default)s)')
  parser.add_argument('--population', type=arguments.positive_int,
                      default=fields['population'],
                      help='candidates per generation (default %(default)s)')
  parser.add_argument('--generations', type=arguments.positive_int,
                      default=fields['generations'],
                      help='generations (default %(default)s)')
  parser.add_argument('--replicates', type=arguments.positive_int,
                      default=fields['replicates'],
                      help='episodes per candidate, selection seeds '
                           '(default %(default)s)')
  parser.add_argument('--sigma0', type=arguments.positive_float,
                      default=fields['sigma0'],
                      help='initial CMA-ES step in the unit box '
                           '(default %(default)s)')
  parser.add_argument('--tolerance', type=arguments.positive_float,
                      default=fields['tolerance_mps'],
                      help='tracking tolerance |v - v_t|, m/s '
                           '(default %(default)s)')
  parser.add_argument('--steps', type=arguments.episode_steps,
                      default=fields['steps'])
  parser.add_argument('--skip', type=arguments.non_negative_int,
                      default=fields['skip'])
  parser.add_argument('--seed', type=arguments.non_negative_int,
                      default=fields['seed'])
  parser.add_argument('--confirm', type=arguments.non_negative_int,
                      default=fields['confirm'],
                      help='best feasible candidates run again on fresh '
                           'confirmation episodes before the report (0: '
                           'none; default %(default)s)')
  parser.add_argument('--threads', type=arguments.positive_int,
                      default=fields['nthread'],
                      help='physics threads (default %(default)s)')
  parser.add_argument('--executor', choices=search.EXECUTORS,
                      default='local',
                      help="'ray': each generation's candidates split over "
                           "a Ray cluster's CPUs (the same figures)")
  parser.add_argument('--address', default=None,
                      help='address of a running Ray cluster (with '
                           '--executor ray only; refused otherwise)')
  parser.add_argument('--quiet', action='store_true',
                      help='no line per generation')


def run(args: argparse.Namespace) -> int:
  config = wave_search.WaveSearchConfig(
      target_velocity=args.target, harmonics=args.harmonics,
      population=args.population, generations=args.generations,
      replicates=args.replicates, sigma0=args.sigma0,
      tolerance_mps=args.tolerance, steps=args.steps, skip=args.skip,
      seed=args.seed, confirm=args.confirm, nthread=args.threads)
  result = wave_search.run(args.out, config, progress=not args.quiet,
                           executor=args.executor, address=args.address)
  if result is None:
    print(f'partial run saved in {args.out}; rerun the same command to '
          'resume.')
    return 0
  report = result['report']
  v, p = report['velocity_mps'], report['power_w']
  print(f"best wave gait: {result['spec']}")
  print(f"on {p['n']} fresh replicates: v = {v['mean']:.4f} "
        f"[{v['ci_low']:.4f}, {v['ci_high']:.4f}] m/s, P = {p['mean']:.2f} "
        f"[{p['ci_low']:.2f}, {p['ci_high']:.2f}] W")
  return 0
