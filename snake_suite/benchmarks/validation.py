"""This model against the authors' logged Bayesian optimisation.

The authors published the logs of their BO runs for omega bands 0, 3, 4 and 8
(`pretrained/authors_bo_logs.csv`: for each of the 110 evaluations of a band,
`total_power_sec`, their mean power divided by 3.6, and `velocity`, their
head-progress velocity in m/s). `run` repeats their protocol on this model
(`bayesopt --objective velocity`: the band's omega range, their bounds,
10 + 100 evaluations, maximised velocity) and `compare` sets the two side by
side, per band:

* the fastest velocity found;
* the power per velocity of the fast gaits (those within 80 % of the band's
  fastest), median of P / v in W per m/s, the logged power times 3.6.

The two BO runs are different random searches, so single evaluations cannot
be paired; these two figures summarise what a band can do and what it costs.
Power here is the substep mean of |tau dphi|, theirs a sample at the end of
each 50 ms step: the same quantity, as the gaits' periods (0.67 s and
longer) are far from aliasing with the step.
"""

from __future__ import annotations

from typing import Mapping

import numpy as np
import pandas as pd

from snake_suite.protocol import tables

AUTHORS_BANDS = (0, 3, 4, 8)
LOGGED_POWER_DIVISOR = 3.6  # their log holds mean power / 3.6.
FAST_FRACTION = 0.8  # "fast gaits": within 80 % of the band's fastest.
GOAL = 0.25  # agreement goal, relative.
LOG_FILE = 'authors_bo_logs.csv'
# This model's run of the same protocol (`model-check --against-authors`).
OURS_FILE = 'authors_check_results.csv'


def _shipped(name: str) -> pd.DataFrame:
  with tables.shipped(name).open('rb') as f:
    return pd.read_csv(f)


def authors_logs() -> pd.DataFrame:
  """The authors' logs: band, evaluation, total_power_sec, velocity."""
  return _shipped(LOG_FILE)


def shipped_comparison() -> pd.DataFrame:
  """`compare` of the shipped run of their protocol on this model."""
  return compare(_shipped(OURS_FILE))


def band_figures(velocity: np.ndarray, power_w: np.ndarray) -> dict:
  """The fastest velocity and the fast gaits' median P / v of one band."""
  velocity = np.asarray(velocity, dtype=float)
  power_w = np.asarray(power_w, dtype=float)
  ok = np.isfinite(velocity) & np.isfinite(power_w)
  velocity, power_w = velocity[ok], power_w[ok]
  if not len(velocity) or velocity.max() <= 0:
    return {'v_max_mps': float('nan'), 'p_per_v_fast': float('nan'),
            'n_fast': 0}
  v_max = float(velocity.max())
  fast = velocity >= FAST_FRACTION * v_max
  return {'v_max_mps': v_max,
          'p_per_v_fast': float(np.median(power_w[fast] / velocity[fast])),
          'n_fast': int(fast.sum())}


def compare(ours: pd.DataFrame, theirs: pd.DataFrame | None = None
            ) -> pd.DataFrame:
  """Per band: their figures, ours, the ratios and whether within 25 %.

  Args:
    ours: A `bayesopt` results table (columns band, head_progress_mps,
      power_w).
    theirs: `authors_logs()` by default.
  """
  theirs = authors_logs() if theirs is None else theirs
  rows = []
  for band in sorted(set(theirs['band']) & set(ours['band'])):
    t = theirs[theirs['band'] == band]
    o = ours[ours['band'] == band]
    a = band_figures(t['velocity'],
                     t['total_power_sec'] * LOGGED_POWER_DIVISOR)
    b = band_figures(o['head_progress_mps'], o['power_w'])
    row = {'band': int(band), 'omega_range': f'{band / 4:g}-{(band + 1) / 4:g}',
           'authors_v_max_mps': a['v_max_mps'], 'ours_v_max_mps':
           b['v_max_mps'], 'authors_p_per_v': a['p_per_v_fast'],
           'ours_p_per_v': b['p_per_v_fast']}
    row['v_max_ratio'] = row['ours_v_max_mps'] / row['authors_v_max_mps']
    row['p_per_v_ratio'] = row['ours_p_per_v'] / row['authors_p_per_v']
    row['within_goal'] = bool(
        abs(row['v_max_ratio'] - 1) <= GOAL and
        abs(row['p_per_v_ratio'] - 1) <= GOAL)
    rows.append(row)
  return pd.DataFrame(rows)


def run(out_dir: str, *, task_kwargs: Mapping | None = None,
        n_startup: int = 10, n_guided: int = 100, steps: int = 1000,
        skip: int = 200, progress: bool = True, **bayesopt_kwargs
        ) -> pd.DataFrame | None:
  """The authors' BO protocol on this model (resumable); `compare` of it.

  Returns:
    The comparison table, or None while the run is incomplete.
  """
  from snake_suite.agents import bayesopt
  table = bayesopt.bayesopt(out_dir, bands=AUTHORS_BANDS,
                            objective='velocity', n_startup=n_startup,
                            n_guided=n_guided, steps=steps, skip=skip,
                            task_kwargs=task_kwargs, progress=progress,
                            **bayesopt_kwargs)
  return None if table is None else compare(table)


def format_table(table: pd.DataFrame) -> str:
  """The comparison as the README's markdown table."""
  lines = ['| omega band (pi rad/s) | fastest v, authors (m/s) | fastest v, '
           'ours | ratio | P/v of fast gaits, authors (W s/m) | ours | '
           'ratio | within 25 % |', '|---|---|---|---|---|---|---|---|']
  for r in table.itertuples():
    lines.append(
        f'| {r.omega_range} | {r.authors_v_max_mps:.3f} | '
        f'{r.ours_v_max_mps:.3f} | {r.v_max_ratio:.2f} | '
        f'{r.authors_p_per_v:.0f} | {r.ours_p_per_v:.0f} | '
        f'{r.p_per_v_ratio:.2f} | {"yes" if r.within_goal else "no"} |')
  return '\n'.join(lines)
