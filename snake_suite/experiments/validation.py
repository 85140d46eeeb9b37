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
from scipy import stats

from snake_suite.agents import bayesopt, gait_engine
from snake_suite.protocol import replicates, tables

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


def _velocity_column(ours: pd.DataFrame) -> str:
  """Their reading where the run has it; older runs only have the head's
  fresh progress, about 1 / 0.75 of it."""
  return ('authors_velocity_mps' if 'authors_velocity_mps' in ours
          else 'head_progress_mps')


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
    b = band_figures(o[_velocity_column(o)], o['power_w'])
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
  table = bayesopt.bayesopt(out_dir, bands=AUTHORS_BANDS,
                            objective='authors_velocity', n_startup=n_startup,
                            n_guided=n_guided, steps=steps, skip=skip,
                            task_kwargs=task_kwargs, progress=progress,
                            **bayesopt_kwargs)
  return None if table is None else compare(table)


def format_table(table: pd.DataFrame) -> str:
  """The comparison as a markdown table (docs/validation.md, "The band-level comparison")."""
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


# --- Per set: their BO's seeded initial points, in their reading -------------

# Their BO (run_mujoco_coded_control_BayesianOptimization.py, e413ec3):
# BayesianOptimization(f, pbounds, random_state=1), maximize(init_points=10,
# n_iter=100), one optimiser per band, each seeded afresh. bayes_opt >= 1.0
# keeps the bounds in sorted key order (alpha_deg, lambda_deg, w_para,
# y_para) and draws an initial point as one uniform value per key from the
# shared RandomState, in that order; the GP takes no draw before them. So
# evaluation j < 10 of every band is a reproducible draw.
AUTHORS_SEED = 1
INITIAL_POINTS = 10
# Their pbounds, in sorted key order; w_para is the band's omega range.
_BOUNDS = (('amplitude_deg', (40.0, 130.0)), ('lambda_deg', (40.0, 190.0)),
           ('omega', None), ('y', (0.1, 0.5)))
ORDERS = ('sorted', 'bayes_opt_0.6')
SPEARMAN_GOAL = 0.95
MEDIAN_GOAL = 0.05  # |median ratio - 1|.


def initial_sets(band: int, n: int = INITIAL_POINTS,
                 order: str = 'sorted') -> pd.DataFrame:
  """Their BO's first `n` evaluations of an omega band, rebuilt.

  Args:
    band: omega band k (omega in [k/4, (k+1)/4], their w_para).
    n: How many initial points.
    order: 'sorted' (bayes_opt >= 1.0: one point at a time, a value per key
      in sorted key order) or 'bayes_opt_0.6' (that release drew all n
      values of one key at a time, keys in the dict's order lambda_deg,
      alpha_deg, y_para, w_para): the second is kept to show that their
      logs rule it out (`per_set(order=...)`).

  Returns:
    evaluation (0..n-1), omega, y, amplitude_deg, lambda_deg.
  """
  if order not in ORDERS:
    raise ValueError(f'order must be one of {list(ORDERS)}, got {order!r}.')
  bounds = dict(_BOUNDS)
  bounds['omega'] = (band * 0.25, (band + 1) * 0.25)
  rng = np.random.RandomState(AUTHORS_SEED)
  columns: dict[str, np.ndarray] = {}
  if order == 'sorted':
    draws = np.array([[rng.uniform(*bounds[k]) for k, _ in _BOUNDS]
                      for _ in range(n)])
    columns = {k: draws[:, i] for i, (k, _) in enumerate(_BOUNDS)}
  else:
    for key in ('lambda_deg', 'amplitude_deg', 'y', 'omega'):
      columns[key] = rng.uniform(*bounds[key], size=n)
  return pd.DataFrame({'evaluation': np.arange(n), **{
      k: columns[k] for k in ('omega', 'y', 'amplitude_deg', 'lambda_deg')}})


def per_set(bands=AUTHORS_BANDS, replicate_set=None, steps: int = 1000,
            skip: int = 200, out_dir=None, progress: bool = True,
            order: str = 'sorted') -> tuple[pd.DataFrame, pd.DataFrame]:
  """Each rebuilt initial set on replicates, against its logged row.

  Every set runs the protocol's K replicate episodes (`protocol.replicates`)
  with the authors' closed-loop gait; its mean velocity in their reading
  ('authors') and mean power are set beside the logged velocity and power
  (total_power_sec x 3.6).

  Returns:
    (one row per set: band, evaluation, the parameters, v_log, v and its
    CI, P_log, P and its CI, the ratios; one row per band: the ratios'
    median and IQR, Spearman's rho of v against v_log, whether within the
    goals).
  """
  replicate_set = replicate_set or replicates.REPORT
  logs = authors_logs()
  sets = pd.concat([initial_sets(b, order=order).assign(band=b)
                    for b in bands], ignore_index=True)
  rows = gait_engine.evaluate_replicates(
      sets[['omega', 'y', 'amplitude_deg', 'lambda_deg']], replicate_set,
      steps=steps, skip=skip, out_dir=out_dir, progress=progress)
  summary = replicates.summarise_table(
      rows, ('omega', 'y', 'amplitude_deg', 'lambda_deg'))
  table = sets.merge(summary, on=['omega', 'y', 'amplitude_deg',
                                  'lambda_deg'], how='left')
  logged = logs.rename(columns={'velocity': 'v_log_mps'})
  logged['p_log_w'] = logged['total_power_sec'] * LOGGED_POWER_DIVISOR
  table = table.merge(logged[['band', 'evaluation', 'v_log_mps', 'p_log_w']],
                      on=['band', 'evaluation'], how='left')
  table['v_ratio'] = table['authors_velocity_mps'] / table['v_log_mps']
  table['p_ratio'] = table['power_w'] / table['p_log_w']
  bands_out = []
  for band, group in table.groupby('band'):
    figures = {'band': int(band), 'sets': len(group)}
    for name in ('v_ratio', 'p_ratio'):
      q1, median, q3 = np.nanpercentile(group[name], [25, 50, 75])
      figures.update({f'{name}_median': median, f'{name}_q1': q1,
                      f'{name}_q3': q3})
    figures['spearman_v'] = float(stats.spearmanr(
        group['authors_velocity_mps'], group['v_log_mps']).statistic)
    figures['within_goal'] = bool(
        abs(figures['v_ratio_median'] - 1) <= MEDIAN_GOAL
        and figures['spearman_v'] >= SPEARMAN_GOAL)
    bands_out.append(figures)
  return table, pd.DataFrame(bands_out)


def format_per_set(bands: pd.DataFrame) -> str:
  """The per-band summary as a markdown table (docs/validation.md, "Set by set")."""
  lines = ['| omega band (pi rad/s) | sets | v / v_log, median (IQR) | '
           'P / P_log, median (IQR) | Spearman v | within goal |',
           '|---|---|---|---|---|---|']
  for r in bands.itertuples():
    lines.append(
        f'| {r.band / 4:g}-{(r.band + 1) / 4:g} | {r.sets} | '
        f'{r.v_ratio_median:.2f} ({r.v_ratio_q1:.2f}-{r.v_ratio_q3:.2f}) | '
        f'{r.p_ratio_median:.2f} ({r.p_ratio_q1:.2f}-{r.p_ratio_q3:.2f}) | '
        f'{r.spearman_v:.2f} | {"yes" if r.within_goal else "no"} |')
  return '\n'.join(lines)
