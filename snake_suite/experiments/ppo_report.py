"""The paper's section 6 for any controller (`snake-suite evaluate`).

The controller is any `policy(timestep)`; the command resolves a spec
(`agents.controllers`): `ppo:pretrained` (the shipped policy), a PPO
file, `gait:...` or `module:attribute`. Each target velocity 0.025, 0.030, ..., 0.25 m/s runs the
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

from typing import Collection, Sequence

import numpy as np
import pandas as pd
import torch

from snake_suite import suite
from snake_suite.experiments import parallel
from snake_suite.protocol import evaluation, tables
from snake_suite.protocol.envelope import envelope_power_at

# The paper's evaluation speeds: 0.025 to 0.25 m/s in steps of 0.005 (the
# paper calls them 45; the closed range holds 46, all evaluated here).
TARGET_VELOCITIES = tuple(np.round(np.arange(0.025, 0.25 + 1e-9, 0.005), 3))
RESULTS_CSV = 'ppo_results.csv'
REPORT_VELOCITY = 0.15  # m/s, the paper's savings example.
DEFAULT_WORKERS = 2  # evaluation processes: the reference machine's cores.


def baseline_tables(grid: str | None = None, bayesopt: str | None = None
                    ) -> tuple[pd.DataFrame | None, pd.DataFrame | None]:
  """Grid and BO tables: from the paths given, else the shipped ones.

  A shipped table that is missing gives None; a path given must exist.
  Both are validated on load (`tables.table_or_shipped`): a damaged,
  empty or all-NaN table, or a BO table without its `study` and
  `objective_value` columns, raises ValueError naming the file rather
  than leaving the figures without a baseline.
  """
  found = []
  for name, path in (('grid', grid), ('bayesopt', bayesopt)):
    try:
      found.append(tables.table_or_shipped(path, name))
    except FileNotFoundError:
      if path is not None:
        raise
      found.append(None)
  return tuple(found)


def episode_row(policy, target: float, steps: int, skip: int, seed: int,
                name: str, task: suite.TaskSpec, keep: bool
                ) -> tuple[dict, evaluation.Trajectory | None]:
  """One episode's result row (and its trajectory if `keep`), as every
  PPO table writes it; a module-level function so that forked workers can
  run it, and the replicated evaluation runs the same one per seed."""
  torch.set_num_threads(1)  # the same arithmetic in every process.
  result = evaluation.evaluate(policy, target_velocity=float(target),
                               steps=steps, skip=skip, seed=seed,
                               task_kwargs=task.task_kwargs,
                               domain=task.domain, task=task.task,
                               trajectory=keep)
  result, trajectory = result if keep else (result, None)
  return result.as_row(controller=name), trajectory


def evaluate_policy(policy, name: str,
                    targets: Sequence[float] = TARGET_VELOCITIES,
                    envelope: pd.DataFrame | None = None,
                    seed: int = 0, steps: int = evaluation.EPISODE_STEPS,
                    skip: int = evaluation.SKIP_STEPS,
                    progress: bool = False,
                    workers: int = DEFAULT_WORKERS,
                    task: suite.TaskSpec | None = None,
                    trajectories: Collection[float] = ()
                    ) -> pd.DataFrame | tuple[
                        pd.DataFrame, dict[float, evaluation.Trajectory]]:
  """The protocol at every target, as a result table with tracking columns.

  The targets' episodes are independent, so `workers` processes share them
  (forked, one torch thread each); the rows are the same for any number of
  workers and come back in target order.

  With `trajectories` (target velocities), also returns {target:
  `evaluation.Trajectory`} of those among `targets` (equal floats), so
  that a recording or gait measure of them needs no second simulation:
  (table, trajectories).
  """
  if not isinstance(workers, int) or workers < 1:
    raise ValueError(f'workers must be an integer >= 1, got {workers!r}.')
  task = task or suite.TaskSpec()
  keep = {float(t) for t in trajectories}
  jobs = [(policy, float(t), steps, skip, seed, name, task, float(t) in keep)
          for t in targets]
  rows, kept = zip(*parallel.run_jobs(episode_row, jobs, workers,
                                      'evaluation', 'target', progress))
  table = tables.results_table(rows)
  table['velocity_error_mps'] = (table['velocity_mps']
                                 - table['target_velocity_mps']).abs()
  if envelope is not None and len(envelope):
    table['envelope_power_w'] = envelope_power_at(
        table['velocity_mps'].to_numpy(), envelope)
  else:
    table['envelope_power_w'] = np.nan
  table['power_over_envelope'] = table['power_w'] / table['envelope_power_w']
  if not keep:
    return table
  return table, {job[1]: t for job, t in zip(jobs, kept) if t is not None}


def summarise(table: pd.DataFrame) -> dict:
  """The evaluation's headline figures: tracking error, power vs envelope,
  P / P_floor."""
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
