"""`snake-suite reproduce`: the paper's comparison, claims and figures.

By default from the shipped policy and baselines (under a minute); with
`--full` every stage (grid, BO, PPO training) is recomputed first, each
resuming where a killed run stopped.
"""

from __future__ import annotations

import argparse
import pathlib

import pandas as pd

from snake_suite.benchmarks import env_speed
from snake_suite.cli import CommandError
from snake_suite.experiments import (
  replicated,
  reproduce,
  shipped_envelope,
  suite_tasks,
)
from snake_suite.utils import fileio, versions


def add_arguments(parser: argparse.ArgumentParser) -> None:
  parser.add_argument('--out', default=reproduce.DEFAULT_OUT,
                      help=f'report folder (default ./{reproduce.DEFAULT_OUT}/)')
  parser.add_argument('--full', action='store_true',
                      help='recompute grid search, BO and PPO training first')
  parser.add_argument('--budget', choices=sorted(reproduce.BUDGETS),
                      default='paper',
                      help="'small' runs every stage with tiny budgets")
  parser.add_argument('--work', default=None,
                      help='folder of the --full stages (default OUT/work)')
  parser.add_argument('--controller', default='ppo:pretrained',
                      metavar='SPEC',
                      help='the controller compared with the gait envelope '
                           '(default: the shipped PPO policy; not with --full)')
  parser.add_argument('--tasks', choices=('paper', 'all'), default='paper',
                      help="'all' also reproduces the other tasks' shipped "
                           'reference results (tracking, robustness, '
                           'wheel-less; a few minutes more)')
  parser.add_argument('--seed', type=int, default=0)
  parser.add_argument('--no-record', action='store_true',
                      help='skip the Rerun recording')
  parser.add_argument('--no-replicates', action='store_true',
                      help='skip re-simulating the shipped replicated '
                           'comparison (K episodes per target; about 5 of '
                           'the 8 minutes measured for the quick path)')
  parser.add_argument('--quiet', action='store_true', help='no progress bars')


def run(args: argparse.Namespace) -> int:
  budget = reproduce.BUDGETS[args.budget]
  out = pathlib.Path(args.out)
  progress = not args.quiet
  if args.full:
    if args.controller != 'ppo:pretrained':
      raise CommandError(
          '--controller cannot be combined with --full (which trains PPO).')
    work = pathlib.Path(args.work) if args.work else out / 'work'
    print(_estimate_text(budget))
    artefacts = reproduce.compute_artefacts(work, budget, args.seed, progress)
  else:
    artefacts = reproduce.shipped_artefacts(args.controller)
  summary = reproduce.write_report(out, artefacts, budget, args.seed,
                                   not args.no_record, progress)
  comparison = pd.read_csv(out / reproduce.COMPARISON_CSV)
  print(reproduce.format_comparison(comparison))
  low, high = summary['paper_saving_pct']
  saving = summary['saving_pct']
  saving_text = (f'{saving:.0f} %' if saving is not None and saving == saving
                 else "n/a (PPO's velocity lies outside the gait envelope)")
  print(f"\nSaving at {summary['target_velocity_mps']:.3f} m/s: "
        f'{saving_text} (paper: {low:.0f}-{high:.0f} %). '
        f'Report: {out / "report.md"}')
  if not (args.full or args.no_replicates or args.budget != 'paper'
          or args.controller != 'ppo:pretrained'):
    _check_replicates(out, progress)
  if args.tasks == 'all':
    _reproduce_tasks(out)
  return 0


def _check_replicates(out: pathlib.Path, progress: bool) -> None:
  """Re-simulates the shipped replicated comparison; says per figure
  whether it reproduced (bit for bit under the lock, else within its CI)."""
  if replicated.shipped_summary() is None:
    print('\nThis installation ships no replicated run '
          f'({replicated.SHIPPED_SUMMARY}): the replicated check is skipped.')
    return
  checks, info = replicated.check_shipped(progress=progress)
  checks.to_csv(out / 'replicated_check.csv', index=False)
  running = versions.environment()
  lines = ['', '## Replicated comparison (95 % CIs)', '',
           f"Shipped with: {info['shipped_versions'] or 'versions unknown'}",
           f'Running:      {running}']
  if info['versions'] == versions.SAME:
    lines.append('Same versions (the lock): every figure must reproduce '
                 'bit for bit.')
  elif info['versions'] == versions.UNKNOWN:
    lines.append('The shipped run has no version metadata (versions '
                 'unknown): figures are compared within their CIs only.')
  else:
    lines.append(f"Other versions ({'; '.join(info['changed'])}): figures "
                 'are compared within their CIs, not bit for bit.')
  counts = ', '.join(f'{n} {status}' for status, n in
                     sorted(info['counts'].items()))
  lines += [f'Figures checked: {len(checks)}: {counts}.', '',
            replicated.format_claims(info['claims'])]
  differing = checks[checks['status'] == replicated.DIFFERS]
  for _, row in differing.head(10).iterrows():
    lines.append(f"differs: {row['figure']} at {row['target_velocity_mps']:g}"
                 f" m/s ({row['scale']} scale): shipped {row['shipped']!r}, "
                 f"fresh {row['fresh']!r}")
  for label in shipped_envelope.SHIPPED_RUNS:
    extra = shipped_envelope.format_shipped(label)
    if extra:
      lines += ['', f'## Shipped variant run {label!r} (95 % CIs)', '', extra]
  text = '\n'.join(lines)
  print(text)
  report = out / 'report.md'
  previous = report.read_text() if report.exists() else ''
  fileio.write_text(report, previous + text + '\n')


def _reproduce_tasks(out: pathlib.Path) -> None:
  """The other tasks' reference results, appended to report.md."""
  results = suite_tasks.run_stages(out)
  comparison = suite_tasks.format_comparison(
      [suite_tasks.compare(name, table) for name, table in results.items()])
  sections = [f'### {name} (means over {suite_tasks.REPLICATES.k} '
              f'replicates, 95 % CIs)\n\n'
              f'{suite_tasks.format_summary(name, table)}'
              for name, table in results.items()]
  text = '\n\n'.join([comparison, *sections])
  print(text)
  report = out / 'report.md'
  previous = report.read_text() if report.exists() else ''
  fileio.write_text(report, previous + '\n## The suite\'s other tasks\n\n'
                    f'Tables in `tasks/` (per replicate: '
                    f'`tasks/<table>_replicates.csv`).\n\n{text}\n')


def _estimate_text(budget: reproduce.Budget) -> str:
  """Measures throughputs briefly and extrapolates every stage."""
  env_rate = env_speed.bench_env(steps=100, rounds=1).env_steps_per_s
  # Two rollout threads run about 2x one environment's raw physics; PPO
  # collects with the environment plus policy work (docs/benchmarks.md, "Speed").
  estimate = reproduce.estimate_seconds(budget, env_rate, 2.0 * env_rate,
                                        0.5 * env_rate)
  parts = ', '.join(f'{k} ~{v / 60:.1f} min' for k, v in estimate.items())
  return (f'Estimated time: {sum(estimate.values()) / 60:.0f} min ({parts}); '
          'every stage resumes where it stopped.')
