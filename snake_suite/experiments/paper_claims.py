"""The paper's other four claims on replicates, each decided by its interval.

`replicated.claims` decides the comparison's claims (PPO below the
envelope, the saving at 0.15 m/s, tracking). The paper states four more,
which `claims` measures on single episodes; here each is a statistic of
the protocol's K replicate episodes with a paired bootstrap interval over
the replicate seeds, and it holds where the interval clears the criterion,
fails where it lies on the wrong side, and is undecided otherwise:

1. *power grows linearly with velocity*: R^2 of the least-squares line
   through the points' mean velocity and power, for the replicated
   envelope and for PPO at its targets (criterion R^2 >= 0.9, as
   `claims.LINEAR_R2`); from the shipped rows, no simulation;
2. *BO matches or beats the grid*: per omega band, the ratio of the mean
   APPV of BO's best set to the grid's best set in the band, both
   re-simulated on the K report replicates (the single-episode tables only
   chose them); a band holds where the ratio's interval lies at or below
   1.05; the claim holds where at least 10 of 12 bands hold;
3. *concertina-like at low speed, slithering at high speed*: the paired
   difference of PPO's fraction of joints at rest at 0.05 and at 0.25 m/s
   (criterion > 0); K episodes of 400 steps at each speed;
4. *the head joint spends most power in the best gait at 0.25 m/s*: for
   the replicated envelope's gait nearest 0.25 m/s, joint 1's mean power
   minus the largest other joint's (criterion > 0); from the shipped rows.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from snake_suite.agents import gait_engine
from snake_suite.experiments import claims, replicated
from snake_suite.protocol import intervals, replicates, tables

__all__ = ['bo_against_grid', 'gait_type_difference', 'head_joint',
           'linear_growth', 'measure']

COLUMNS = ('claim', 'scale', 'paper', 'ours', 'holds', 'fails', 'undecided')
GAIT_TYPE_STEPS, GAIT_TYPE_SKIP = 400, 200  # as `claims.gait_type`.
_GAIT_KEYS = ('omega', 'y', 'amplitude_deg', 'lambda_deg')


def _verdict_counts(interval: intervals.Interval, threshold: float,
                    above: bool = True) -> dict[str, int]:
  """holds / fails / undecided of "statistic > threshold" (or < if not
  `above`) on its interval."""
  low, high = interval.low, interval.high
  if not (np.isfinite(low) and np.isfinite(high)):
    return {'holds': 0, 'fails': 0, 'undecided': 1}
  holds = low >= threshold if above else high <= threshold
  fails = high < threshold if above else low > threshold
  return {'holds': int(holds), 'fails': int(fails),
          'undecided': int(not (holds or fails))}


def _wide(rows: pd.DataFrame, keys, column: str) -> np.ndarray:
  """(replicates, points) of `column`, points in `keys` order."""
  return rows.pivot_table(index='replicate', columns=list(keys),
                          values=column, aggfunc='first').to_numpy(float)


def _r2(v: np.ndarray, p: np.ndarray) -> np.ndarray:
  """R^2 of the least-squares line per row of (..., points) arrays."""
  v_c = v - v.mean(-1, keepdims=True)
  p_c = p - p.mean(-1, keepdims=True)
  sxy, sxx, syy = ((v_c * p_c).sum(-1), (v_c ** 2).sum(-1),
                   (p_c ** 2).sum(-1))
  with np.errstate(invalid='ignore', divide='ignore'):
    return sxy ** 2 / (sxx * syy)


def linear_growth(rows: pd.DataFrame, keys) -> intervals.Interval:
  """R^2 of mean power against mean velocity over the points, with its
  interval (replicate seeds resampled together across the points)."""
  v, p = _wide(rows, keys, 'velocity_mps'), _wide(rows, keys, 'power_w')
  keep = np.isfinite(v).all(0) & np.isfinite(p).all(0)
  v, p = v[:, keep], p[:, keep]
  return intervals.bootstrap(
      lambda i: _r2(v[i].mean(-2), p[i].mean(-2)), len(v))


def head_joint(rows: pd.DataFrame, velocity: float = 0.25
               ) -> tuple[dict, intervals.Interval]:
  """The envelope gait nearest `velocity` (by mean velocity): its
  parameters, and joint 1's mean power minus the largest other joint's."""
  means = rows.groupby(list(_GAIT_KEYS))['velocity_mps'].mean()
  gait = means.index[int(np.argmin(np.abs(means.to_numpy() - velocity)))]
  chosen = rows[(rows[list(_GAIT_KEYS)] == pd.Series(
      dict(zip(_GAIT_KEYS, gait)))).all(axis=1)].sort_values('replicate')
  profile = chosen[[c for c in chosen if c.startswith('power_j')]].to_numpy(
      float)

  def margin(i):
    mean = profile[i].mean(-2)
    return mean[..., 0] - mean[..., 1:].max(-1)

  return dict(zip(_GAIT_KEYS, map(float, gait))), intervals.bootstrap(
      margin, len(profile))


def gait_type_difference(policy, report: replicates.Replicates
                         ) -> tuple[dict, intervals.Interval]:
  """PPO's joints-at-rest fraction at 0.05 and 0.25 m/s on each replicate,
  and the interval of their paired difference."""
  low, high = claims.GAIT_TYPE_VELOCITIES
  kwargs = report.task_kwargs()
  still = {v: np.array([claims.gait_type(
      policy, v, GAIT_TYPE_STEPS, GAIT_TYPE_SKIP, seed, kwargs)[
          'standstill_fraction'] for seed in report.seeds])
           for v in (low, high)}
  difference = still[low] - still[high]
  return ({str(v): float(s.mean()) for v, s in still.items()},
          intervals.bootstrap(lambda i: difference[i].mean(-1),
                              len(difference)))


def bo_against_grid(report: replicates.Replicates,
                    workers_threads: int = 2) -> pd.DataFrame:
  """Per band: the mean APPV of BO's best set and of the grid's best set
  in the band, re-simulated on the report replicates, with the interval of
  their ratio (`claims.bo_against_grid` chooses the sets)."""
  grid = tables.load_baseline_table('grid')
  bo = tables.load_baseline_table('bayesopt')
  chosen = []
  for band, rows in bo.groupby('band'):
    in_band = grid[np.isclose(grid['omega'], (int(band) + 1) * 0.25)]
    for source, table in (('bo', rows), ('grid', in_band)):
      ok = table[(~table['diverged'].astype(bool)) &
                 (table['velocity_mps'] >= 0.005)]
      if len(ok):
        best = ok.loc[ok['appv_j_per_m'].idxmin()]
        chosen.append({'band': int(band), 'source': source,
                       **{k: float(best[k]) for k in _GAIT_KEYS}})
  sets = pd.DataFrame(chosen)
  rows = gait_engine.evaluate_replicates(sets[list(_GAIT_KEYS)], report,
                                         nthread=workers_threads)
  rows = rows.merge(sets, on=list(_GAIT_KEYS))
  out = []
  for band, group in rows.groupby('band'):
    by = {s: g.sort_values('replicate')['appv_j_per_m'].to_numpy(float)
          for s, g in group.groupby('source')}
    if set(by) != {'bo', 'grid'}:
      continue
    b, g = by['bo'], by['grid']
    ratio = intervals.bootstrap(
        lambda i: np.nanmean(b[i], -1) / np.nanmean(g[i], -1), len(b))
    out.append({'band': int(band), 'bo_appv_j_per_m': float(np.nanmean(b)),
                'grid_appv_j_per_m': float(np.nanmean(g)),
                'bo_over_grid': ratio.estimate,
                'bo_over_grid_ci_low': ratio.low,
                'bo_over_grid_ci_high': ratio.high,
                **_verdict_counts(ratio, claims.BO_TOLERANCE, above=False)})
  return pd.DataFrame(out)


def measure(policy_rows: pd.DataFrame, envelope_rows: pd.DataFrame,
            policy=None, simulate: bool = True,
            report: replicates.Replicates = replicates.REPORT
            ) -> tuple[pd.DataFrame, dict]:
  """The four claims as rows like `replicated.claims`'s.

  Args:
    policy_rows: The shipped policy's replicate rows at its targets.
    envelope_rows: The replicated envelope's report rows (true scale).
    policy: The policy itself, for the gait-type claim (simulated).
    simulate: False leaves out the two claims that need new episodes
      (BO against the grid, the gait type).
    report: The replicates of the simulated claims.

  Returns:
    (the claims table, the numbers behind it).
  """
  rows, numbers = [], {}
  fits = {'envelope': linear_growth(envelope_rows, _GAIT_KEYS),
          'PPO': linear_growth(policy_rows, ('target_velocity_mps',))}
  numbers['linear_r2'] = {k: vars(v) for k, v in fits.items()}
  counts = [_verdict_counts(f, claims.LINEAR_R2) for f in fits.values()]
  both = ('holds' if all(c['holds'] for c in counts) else 'fails'
          if any(c['fails'] for c in counts) else 'undecided')
  rows.append({'claim': 'power grows linearly with velocity',
               'paper': 'linear (Fig. 3, 4)',
               'ours': '; '.join(f'{k}: R² {f.format(3)}'
                                 for k, f in fits.items()),
               **{k: int(both == k) for k in ('holds', 'fails',
                                              'undecided')}})
  if simulate:
    bands = bo_against_grid(report)
    numbers['bo_against_grid'] = bands.to_dict('records')
    held, failed = int(bands['holds'].sum()), int(bands['fails'].sum())
    rows.append({
        'claim': 'BO matches or beats the grid',
        'paper': 'most bands, two outliers (Fig. 2)',
        'ours': (f'BO ≤ {claims.BO_TOLERANCE:g}× the grid\'s APPV (CI) in '
                 f'{held} of {len(bands)} bands, above in {failed}'),
        'holds': int(held >= claims.BO_BANDS_NEEDED),
        'fails': int(len(bands) - failed < claims.BO_BANDS_NEEDED),
        'undecided': int(held < claims.BO_BANDS_NEEDED <=
                         len(bands) - failed)})
    means, difference = gait_type_difference(policy, report)
    numbers['standstill_fraction'] = means
    rows.append({
        'claim': 'concertina-like at low speed, slithering at high speed',
        'paper': 'concertina at 0.05 m/s, slithering at 0.25 m/s (Fig. 2)',
        'ours': (f"joints at rest {means['0.05']:.1%} at 0.05 m/s against "
                 f"{means['0.25']:.1%} at 0.25 m/s; difference "
                 f'{difference.format(3)}'),
        **_verdict_counts(difference, 0.0)})
  gait, margin = head_joint(envelope_rows)
  numbers['head_joint'] = {'gait': gait, 'margin_w': vars(margin)}
  rows.append({
      'claim': 'the head joint spends most power in the best gait at '
               '0.25 m/s',
      'paper': 'joint 1 (Fig. 5)',
      'ours': (f"joint 1 minus the largest other joint: "
               f"{margin.format(2, 'W')} (gait {gait['omega']:.3g}, "
               f"{gait['y']:.3g}, {gait['amplitude_deg']:.3g}°, "
               f"{gait['lambda_deg']:.3g}°)"),
      **_verdict_counts(margin, 0.0)})
  table = pd.DataFrame(rows).assign(scale='true')
  return table[list(COLUMNS)], numbers


def shipped_inputs() -> dict:
  """The shipped replicated run's policy rows and true-scale envelope rows."""
  summary = replicated.shipped_summary()
  if summary is None:
    raise FileNotFoundError('the package ships no replicated run.')
  name = summary['shipped_policy']
  return {'policy': tables.read_table(tables.shipped(
      f'replicated_policy_{replicated._safe_name(name)}.csv')),
          'envelope': tables.read_table(tables.shipped(
              'replicated_envelope_rows_true.csv.gz')),
          'spec': summary['policies'][name]}
