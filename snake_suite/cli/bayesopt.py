"""`snake-suite bayesopt --out DIR`: one BO study per omega band."""

from __future__ import annotations

import argparse

from snake_suite.agents import bayesopt
from snake_suite.cli import arguments, search_arguments


def add_arguments(parser: argparse.ArgumentParser) -> None:
  search_arguments.add_search_arguments(parser)
  parser.add_argument('--bands', type=arguments.int_list, default=None,
                      help='comma-separated omega bands 0-11, one study '
                           'each (default: all 12)')
  parser.add_argument('--startup', type=arguments.positive_int,
                      default=bayesopt.N_STARTUP,
                      help='exploration evaluations per study')
  parser.add_argument('--guided', type=arguments.non_negative_int,
                      default=bayesopt.N_GUIDED,
                      help='GP-guided evaluations per study')
  parser.add_argument('--objective', choices=sorted(bayesopt.OBJECTIVES),
                      default='appv',
                      help="'appv' (default, the paper's purpose), 'cot', "
                           "'p_over_floor' (minimised), or 'velocity' (the "
                           "authors' code: maximised head progress)")
  parser.add_argument('--replicates', type=arguments.positive_int,
                      default=1,
                      help='K: the objective is the mean over K episodes '
                           "from the protocol's perturbed starts (selection "
                           'seeds); 1 (default): one unperturbed episode, '
                           "the paper's protocol")
  parser.add_argument('--max-rounds', type=arguments.positive_int,
                      default=None,
                      help='stop after this many rounds (resume later)')


def run(args: argparse.Namespace) -> int:
  table = bayesopt.bayesopt(
      args.out, bands=bayesopt.ALL_BANDS if args.bands is None
      else args.bands, convention=args.convention, n_startup=args.startup,
      n_guided=args.guided, objective=args.objective, steps=args.steps,
      skip=args.skip, seed=args.seed, nthread=args.threads,
      executor=args.executor, address=args.address,
      task_kwargs=args.task_kwargs or None, progress=not args.no_progress,
      max_rounds=args.max_rounds, replicate_episodes=args.replicates)
  if table is None:
    print(f'partial run saved in {args.out}; rerun the same command to '
          'resume.')
    return 0
  best = bayesopt.best_per_study(table)
  print(best[['study', 'omega', 'y', 'amplitude_deg', 'lambda_deg',
              'velocity_mps', 'head_progress_mps', 'power_w',
              'appv_j_per_m']].to_string(index=False))
  return 0
