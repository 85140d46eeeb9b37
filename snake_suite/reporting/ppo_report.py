"""`snake-suite evaluate POLICY --out DIR`: the paper's section 6 for PPO.

POLICY is a checkpoint or exported policy file, or `pretrained` (the
shipped policy). Each target velocity 0.025, 0.030, ..., 0.25 m/s runs the
shared protocol (`evaluation.evaluate`: 1000 steps, the first 200
discarded). DIR receives:

  ppo_results.csv   the baselines' table format, one row per target, plus
                    velocity_error_mps = |v - v_t|, envelope_power_w (the
                    gait-equation lower envelope at the achieved velocity)
                    and power_over_envelope;
  figure3.png/.svg  power against velocity: grid, BO and PPO;
  figure5.png/.svg  power profile per joint at 0.25 m/s: PPO and the most
                    efficient gait-equation set at that speed;
  summary.json      worst tracking error, power ratio at 0.15 m/s, ...

The figures need the shipped baseline tables; without them they show PPO
alone and the envelope columns are NaN.
"""

from __future__ import annotations

import concurrent.futures
import json
import multiprocessing
import pathlib
from typing import Sequence

import numpy as np
import pandas as pd
import tqdm

from snake_suite.protocol import evaluation
from snake_suite.reporting import figures
from snake_suite.reporting import ppo_figures

# The paper's evaluation speeds: 0.025 to 0.25 m/s in steps of 0.005 (the
# paper calls them 45; the closed range holds 46, all evaluated here).
TARGET_VELOCITIES = tuple(np.round(np.arange(0.025, 0.25 + 1e-9, 0.005), 3))
RESULTS_CSV = 'ppo_results.csv'
REPORT_VELOCITY = 0.15  # m/s, the paper's savings example.
DEFAULT_WORKERS = 2  # evaluation processes: the reference machine's cores.


def load(policy: str):
  """The policy named on the command line (path or 'pretrained')."""
  from snake_suite.agents import ppo  # pylint: disable=g-import-not-at-top
  return ppo.load_pretrained() if policy == 'pretrained' else (
      ppo.load_policy(policy))


def baseline_tables(grid: str | None = None, bayesopt: str | None = None
                    ) -> tuple[pd.DataFrame | None, pd.DataFrame | None]:
  """Grid and BO tables: from the paths given, else the shipped ones.

  A shipped table that is missing gives None; a path given must exist.
  """
  from snake_suite.protocol import tables  # pylint: disable=g-import-not-at-top
  tables = []
  for name, path in (('grid', grid), ('bayesopt', bayesopt)):
    if path is not None:
      tables.append(evaluation.read_table(path))
      continue
    try:
      tables.append(tables.load_baseline_table(name))
    except FileNotFoundError:
      tables.append(None)
  return tuple(tables)


def _evaluate_one(policy, target: float, steps: int, skip: int, seed: int,
                  name: str) -> dict:
  """One target's row; a module-level function so that workers can run it."""
  import torch  # pylint: disable=g-import-not-at-top
  torch.set_num_threads(1)  # the same arithmetic in every process.
  result = evaluation.evaluate(policy, target_velocity=float(target),
                               steps=steps, skip=skip, seed=seed)
  return result.as_row(controller=name)


def evaluate_policy(policy, name: str,
                    targets: Sequence[float] = TARGET_VELOCITIES,
                    envelope: pd.DataFrame | None = None,
                    seed: int = 0, steps: int = evaluation.EPISODE_STEPS,
                    skip: int = evaluation.SKIP_STEPS,
                    progress: bool = False,
                    workers: int = DEFAULT_WORKERS) -> pd.DataFrame:
  """The protocol at every target, as a result table with tracking columns.

  The targets' episodes are independent, so `workers` processes share them
  (forked, one torch thread each); the rows are the same for any number of
  workers and come back in target order.
  """
  if not isinstance(workers, int) or workers < 1:
    raise ValueError(f'workers must be an integer >= 1, got {workers!r}.')
  jobs = [(policy, float(t), steps, skip, seed, name) for t in targets]
  bar = tqdm.tqdm(total=len(jobs), desc='evaluation', unit='target',
                  disable=not progress)
  if workers == 1 or len(jobs) < 2:
    rows = []
    for job in jobs:
      rows.append(_evaluate_one(*job))
      bar.update()
  else:
    context = multiprocessing.get_context('fork')
    with concurrent.futures.ProcessPoolExecutor(
        min(workers, len(jobs)), mp_context=context) as pool:
      futures = [pool.submit(_evaluate_one, *job) for job in jobs]
      for future in concurrent.futures.as_completed(futures):
        bar.update()
      rows = [f.result() for f in futures]
  bar.close()
  table = evaluation.results_table(rows)
  table['velocity_error_mps'] = (table['velocity_mps']
                                 - table['target_velocity_mps']).abs()
  if envelope is not None and len(envelope):
    table['envelope_power_w'] = figures.envelope_power_at(
        table['velocity_mps'].to_numpy(), envelope)
  else:
    table['envelope_power_w'] = np.nan
  table['power_over_envelope'] = table['power_w'] / table['envelope_power_w']
  return table


def summarise(table: pd.DataFrame) -> dict:
  """The README's figures: tracking error, power vs envelope, P / P_floor."""
  def number(value):
    return None if not np.isfinite(value) else float(value)

  at = table.loc[(table['target_velocity_mps'] - REPORT_VELOCITY).abs()
                 .idxmin()]
  ratio = table['power_over_envelope']
  return {
      'targets': len(table),
      'max_velocity_error_mps': number(table['velocity_error_mps'].max()),
      'targets_within_0.01_mps': int((table['velocity_error_mps'] <= 0.01)
                                     .sum()),
      'power_over_envelope_at_0.15': number(at['power_over_envelope']),
      'targets_below_envelope': int((ratio < 1).sum()),
      'targets_with_envelope': int(ratio.notna().sum()),
      'p_over_floor_min': number(table['p_over_floor'].min()),
      'p_over_floor_max': number(table['p_over_floor'].max()),
      'diverged': int(table['diverged'].sum()),
  }


def _evaluate_command(args) -> int:
  out = pathlib.Path(args.out)
  out.mkdir(parents=True, exist_ok=True)
  policy = load(args.policy)
  grid, bayesopt = baseline_tables(args.grid, args.bayesopt)
  known = [t for t in (grid, bayesopt) if t is not None]
  envelope = (figures.lower_envelope(pd.concat(known, ignore_index=True))
              if known else None)
  targets = args.targets or TARGET_VELOCITIES
  table = evaluate_policy(policy, f'ppo:{args.policy}', targets, envelope,
                          args.seed)
  evaluation.write_table(table, out / RESULTS_CSV)
  figures.save_figure(ppo_figures.figure3(table, grid, bayesopt),
                      str(out / 'figure3'))
  ppo_row = table.loc[(table['target_velocity_mps']
                       - ppo_figures.FIGURE5_VELOCITY).abs().idxmin()]
  gait_row = None
  if known:
    gait_row = ppo_figures.most_efficient_at(
        pd.concat(known, ignore_index=True), ppo_row['velocity_mps'])
  figures.save_figure(ppo_figures.figure5(ppo_row, gait_row),
                      str(out / 'figure5'))
  summary = summarise(table)
  summary['baselines'] = [n for n, t in (('grid', grid),
                                         ('bayesopt', bayesopt)) if t is not None]
  (out / 'summary.json').write_text(json.dumps(summary, indent=2) + '\n')
  columns = ['target_velocity_mps', 'velocity_mps', 'velocity_error_mps',
             'power_w', 'envelope_power_w', 'power_over_envelope',
             'p_over_floor']
  print(table[columns].to_string(index=False, float_format='%.4f'))
  print(json.dumps(summary, indent=2))
  return 0


def _float_list(text: str) -> list[float]:
  return [float(v) for v in text.split(',')]


def add_subparser(subparsers) -> None:
  parser = subparsers.add_parser(
      'evaluate', help='evaluate a PPO policy at the paper\'s 0.025-0.25 m/s '
                       'targets; Figures 3 and 5',
      description=__doc__.split('\n\n')[0])
  parser.add_argument('policy', help="checkpoint / policy file, or "
                                     "'pretrained'")
  parser.add_argument('--out', required=True, help='result folder')
  parser.add_argument('--targets', type=_float_list, default=None,
                      help='comma-separated target velocities (default: '
                           'the paper\'s 0.025:0.005:0.25)')
  parser.add_argument('--grid', help='grid-search table (default: shipped)')
  parser.add_argument('--bayesopt', help='BO table (default: shipped)')
  parser.add_argument('--seed', type=int, default=0,
                      help='environment seed of the protocol')
  parser.set_defaults(func=_evaluate_command)
