"""Replicates: an evaluation point is K episodes from seeded, perturbed starts.

One 1000-step episode of this robot is one sample from a wide distribution:
a fast gait's velocity moves by 4-28 % (coefficient of variation) when its
initial joint angles are nudged by 1e-6 rad, and by up to 173 % between two
MuJoCo releases. So the protocol measures each controller at each point
with K replicate episodes and reports means with 95 % intervals
(`intervals`).

Replicate r of a point is the protocol's episode (`evaluation.evaluate`)
with environment seed `first_seed + r` and the task option
`initial_joint_noise=joint_noise_rad`: each joint angle of the straight
initial snake is drawn from N(0, sigma^2) with that seed. Nothing else
changes: the same robot, target, episode length and skip.

Constants, with their reasons:

  K = 8                 replicates per point. The bootstrap's BCa interval
                        needs a handful of values to be meaningful; each
                        replicate costs a whole episode: 8 x the 46 targets
                        of the paper's evaluation took 6.3 min for one
                        policy on this project's 2-core machine at load 7.
  sigma = 1e-3 rad      0.06 deg, 1e-5 of the gaits' 40-120 deg amplitudes
                        and far below what the soft-started gait commands
                        in its first step, so the gait is unchanged; yet
                        eleven orders of magnitude above floating-point
                        rounding, so the replicates sample the chaotic
                        spread instead of rounding noise. On the first
                        envelope's 211 candidates (selection seeds,
                        2026-12-17) the velocity's
                        coefficient of variation is a median 0.5 % for the
                        gaits below 0.05 m/s and 4-9 % above, up to 100 %
                        for the most chaotic.
  report seeds 0..K-1   what every reported figure is measured on;
  selection seeds 1000..1000+K-1   what the envelope's candidates are
                        chosen on, so that choosing and reporting never see
                        the same episodes (the winner's curse).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Callable, Mapping, Sequence

import numpy as np
import pandas as pd

from snake_suite.protocol import evaluation, intervals

__all__ = ['REPLICATES', 'JOINT_NOISE_RAD', 'REPORT_SEED', 'SELECTION_SEED',
    'Replicates', 'REPORT', 'SELECTION', 'evaluate', 'figure_intervals',
    'summarise_table', 'SUMMARY_FIGURES']

REPLICATES = 8
JOINT_NOISE_RAD = 1e-3
REPORT_SEED = 0
SELECTION_SEED = 1000
NOISE_OPTION = 'initial_joint_noise'  # the task option the replicates set.
# The figures summarised per point: the three velocity readings and power.
SUMMARY_FIGURES = ('velocity_mps', 'head_progress_mps',
                   'authors_velocity_mps', 'power_w', 'p_over_floor')


@dataclasses.dataclass(frozen=True)
class Replicates:
  """K seeded, perturbed episodes per evaluation point (module docstring).

  Attributes:
    k: Replicates per point, >= 1 (1 with joint_noise_rad 0 is the old
      single-episode protocol).
    joint_noise_rad: Standard deviation of the initial joint angles, rad,
      finite and >= 0 (0: every replicate starts straight, so replicates
      differ only if the task draws something else).
    first_seed: Seed of replicate 0; replicate r uses first_seed + r.
  """

  k: int = REPLICATES
  joint_noise_rad: float = JOINT_NOISE_RAD
  first_seed: int = REPORT_SEED

  def __post_init__(self):
    if (not isinstance(self.k, (int, np.integer))
        or isinstance(self.k, (bool, np.bool_)) or self.k < 1):
      raise ValueError(f'replicates k must be an integer >= 1, got '
                       f'{self.k!r}.')
    noise = self.joint_noise_rad
    if (isinstance(noise, (bool, np.bool_))
        or not isinstance(noise, (int, float, np.number))
        or not math.isfinite(noise) or noise < 0):
      raise ValueError(f'joint_noise_rad must be a finite number >= 0 '
                       f'(rad), got {noise!r}.')
    if (not isinstance(self.first_seed, (int, np.integer))
        or isinstance(self.first_seed, (bool, np.bool_))
        or self.first_seed < 0):
      raise ValueError(f'first_seed must be an integer >= 0, got '
                       f'{self.first_seed!r}.')

  @property
  def seeds(self) -> tuple[int, ...]:
    """The replicates' environment seeds."""
    return tuple(range(int(self.first_seed), int(self.first_seed) + self.k))

  def task_kwargs(self, base: Mapping | None = None) -> dict:
    """`base` with the replicates' perturbation.

    Raises:
      ValueError: `base` sets the perturbation itself.
    """
    kwargs = dict(base or {})
    if NOISE_OPTION in kwargs:
      raise ValueError(f'task_kwargs set {NOISE_OPTION} themselves; the '
                       'replicates set it (Replicates.joint_noise_rad).')
    if self.joint_noise_rad > 0:
      kwargs[NOISE_OPTION] = float(self.joint_noise_rad)
    return kwargs

  def as_dict(self) -> dict:
    return dataclasses.asdict(self)


REPORT = Replicates()
SELECTION = Replicates(first_seed=SELECTION_SEED)


def evaluate(policy: Callable, target_velocity: float | None = None,
             replicates: Replicates = REPORT,
             steps: int = evaluation.EPISODE_STEPS,
             skip: int = evaluation.SKIP_STEPS,
             task_kwargs: Mapping | None = None,
             domain: str = evaluation.DOMAIN,
             task: str = evaluation.TASK) -> list[evaluation.EvalResult]:
  """The protocol's K replicate episodes of one controller at one target.

  Returns:
    One `EvalResult` per replicate, in seed order (its `seed` names it).
  """
  kwargs = replicates.task_kwargs(task_kwargs)
  return [evaluation.evaluate(policy, target_velocity, steps, skip, seed,
                              kwargs, domain, task)
          for seed in replicates.seeds]


def figure_intervals(values: Sequence[float]) -> dict[str, float]:
  """{'mean', 'ci_low', 'ci_high', 'n'} of replicate values."""
  interval = intervals.mean_interval(values)
  return {'mean': interval.estimate, 'ci_low': interval.low,
          'ci_high': interval.high, 'n': interval.n}


def summarise_table(table: pd.DataFrame, by: Sequence[str],
                    figures: Sequence[str] = SUMMARY_FIGURES
                    ) -> pd.DataFrame:
  """One row per point: each figure's mean and 95 % interval.

  Args:
    table: Per-replicate result rows (one per seed and point).
    by: The columns that name a point (e.g. target_velocity_mps, or the
      gait parameters).
    figures: The figures to summarise; those the table lacks are skipped.

  Returns:
    `by`, `replicates` (rows), `diverged` (count), then for each figure
    `<figure>` (the mean over the replicates that did not diverge),
    `<figure>_ci_low` and `<figure>_ci_high`.
  """
  rows = []
  for key, group in table.groupby(list(by), sort=False, dropna=False):
    key = key if isinstance(key, tuple) else (key,)
    row = dict(zip(by, key))
    diverged = (group['diverged'].astype(bool).to_numpy()
                if 'diverged' in group else np.zeros(len(group), bool))
    row['replicates'] = len(group)
    row['diverged'] = int(diverged.sum())
    for figure in figures:
      if figure not in group:
        continue
      stats = figure_intervals(group[figure].to_numpy(float)[~diverged])
      row[figure] = stats['mean']
      row[f'{figure}_ci_low'] = stats['ci_low']
      row[f'{figure}_ci_high'] = stats['ci_high']
    rows.append(row)
  if not rows:  # keep the columns, so that an empty table reads back.
    return pd.DataFrame(columns=[*by, 'replicates', 'diverged'])
  return pd.DataFrame(rows)
