"""The paper's claims, each measured: the claims table of `report.md`.

Bing et al. (2019) state six results; each function here turns one into a
number with a stated criterion, so that "holds" or "does not hold" is a
measurement, not a reading of a figure:

1. power grows linearly with velocity: slope and R^2 of a least-squares line
   through the gait envelope and through PPO (criterion R^2 >= 0.9);
2. BO matches or beats the grid: per omega band, BO's least APPV against the
   grid's least APPV among its sets in that band (criterion: BO <= 1.05 x
   grid in at least 10 of 12 bands; the paper reports two outliers);
3. PPO saves 35-65 % at 0.15 m/s against the most efficient gait (criterion:
   saving >= 35 %);
4. PPO uses less power than the gait equation across the range (criterion:
   at every compared target; the paper shows one outlier near 0.02 m/s);
5. concertina-like at low speed, slithering at high speed: the fraction of
   joint samples near standstill (|dphi| < 0.2 rad/s) and the number of body
   waves (half the sign changes of the joint angles along the body) of the
   PPO gait at 0.05 and 0.25 m/s (criterion: more standstill at 0.05);
6. the head joint spends most power in the best gait's profile at 0.25 m/s
   (criterion: joint 1 has the largest mean power).
"""

from __future__ import annotations

import dataclasses
from typing import Callable, Sequence

import dm_env
import numpy as np
import pandas as pd

from snake_suite.protocol import evaluation
from snake_suite.tasks import snake

LINEAR_R2 = 0.9
BO_TOLERANCE = 1.05
BO_BANDS_NEEDED = 10
PAPER_SAVING = (35.0, 65.0)  # percent at 0.15 m/s.
STANDSTILL_RAD_S = 0.2  # |dphi| below this counts as a joint at rest.
GAIT_TYPE_VELOCITIES = (0.05, 0.25)


@dataclasses.dataclass(frozen=True)
class Claim:
  """One row of the claims table."""

  claim: str
  paper: str
  ours: str
  holds: bool
  command: str = 'snake-suite reproduce'


def linear_fit(velocity, power) -> tuple[float, float, float]:
  """(slope W per m/s, intercept W, R^2) of a least-squares line."""
  v = np.asarray(velocity, dtype=float)
  p = np.asarray(power, dtype=float)
  ok = np.isfinite(v) & np.isfinite(p)
  v, p = v[ok], p[ok]
  if len(v) < 3:
    return float('nan'), float('nan'), float('nan')
  slope, intercept = np.polyfit(v, p, 1)
  residual = p - (slope * v + intercept)
  total = ((p - p.mean()) ** 2).sum()
  r2 = 1.0 - (residual ** 2).sum() / total if total > 0 else float('nan')
  return float(slope), float(intercept), float(r2)


def bo_against_grid(grid: pd.DataFrame, bayesopt: pd.DataFrame
                    ) -> pd.DataFrame:
  """Per band: the least APPV of BO and of the grid's sets in the band.

  Band k holds omega in [k/4, (k+1)/4]; the grid's omega (k+1)/4 is the one
  grid value inside it (its lower edge belongs to the band below).
  """
  rows = []
  for band, bo in bayesopt.groupby('band'):
    omega = (int(band) + 1) * 0.25
    in_band = grid[np.isclose(grid['omega'], omega)]
    best_bo = _least_appv(bo)
    best_grid = _least_appv(in_band)
    rows.append({'band': int(band), 'omega_range':
                 f'{band / 4:g}-{(band + 1) / 4:g}',
                 'bo_appv_j_per_m': best_bo, 'grid_appv_j_per_m': best_grid,
                 'bo_over_grid': best_bo / best_grid})
  return pd.DataFrame(rows)


def _least_appv(table: pd.DataFrame) -> float:
  ok = table[(~table['diverged'].astype(bool)) &
             (table['velocity_mps'] >= 0.005)]
  return float(ok['appv_j_per_m'].min()) if len(ok) else float('nan')


def gait_type(policy: Callable[[dm_env.TimeStep], np.ndarray],
              target_velocity: float, steps: int = 400, skip: int = 200,
              seed: int = 0, task_kwargs: dict | None = None
              ) -> dict[str, float]:
  """Standstill fraction and body waves of a controller's gait.

  Runs one protocol episode at `target_velocity` (`evaluation.evaluate`)
  and measures it with `gait_measures`; a reused evaluated episode gives
  the same numbers without simulating.

  Raises:
    SimulationDivergedError: The episode diverged: no gait to measure.
  """
  result, trajectory = evaluation.evaluate(
      policy, target_velocity, steps, skip, seed, task_kwargs,
      trajectory=True)
  if result.diverged:
    raise snake.SimulationDivergedError(
        f'the episode at v_t = {target_velocity} m/s diverged after '
        f'{trajectory.steps} of {steps} steps: no gait to measure.')
  return gait_measures(trajectory.joint_angle, trajectory.joint_velocity,
                       skip)


def gait_measures(joint_angle: np.ndarray, joint_velocity: np.ndarray,
                  skip: int) -> dict[str, float]:
  """`gait_type`'s figures from an episode's observed joint angles and
  velocities (steps, joints; a `Trajectory`'s): after `skip` steps, the
  mean over steps of the fraction of joints with |dphi| < STANDSTILL_RAD_S,
  and of the number of waves along the body (half the sign changes of
  phi_1..N, ignoring joints within 1e-3 rad of zero)."""
  phi = np.asarray(joint_angle, dtype=np.float64)[skip:]
  dphi = np.asarray(joint_velocity, dtype=np.float64)[skip:]
  still = np.mean(np.abs(dphi) < STANDSTILL_RAD_S, axis=-1)
  waves = [np.count_nonzero(np.diff(np.sign(p[np.abs(p) > 1e-3]))) / 2.0
           for p in phi]
  return {'standstill_fraction': float(np.mean(still)),
          'body_waves': float(np.mean(waves))}


def measure(comparison: pd.DataFrame, ppo_rows: pd.DataFrame,
            envelope: pd.DataFrame, grid: pd.DataFrame,
            bayesopt: pd.DataFrame | None,
            gait_types: dict[float, dict[str, float]],
            profile_row: pd.Series) -> tuple[list[Claim], dict]:
  """Every claim, with the numbers behind it (for summary.json)."""
  claims, numbers = [], {}
  env_fit = linear_fit(envelope['velocity_mps'], envelope['power_w'])
  ppo_fit = linear_fit(ppo_rows['velocity_mps'], ppo_rows['power_w'])
  numbers['linear_fit'] = {'envelope': env_fit, 'ppo': ppo_fit}
  claims.append(Claim(
      'power grows linearly with velocity',
      'linear (Fig. 3, 4)',
      f'gait envelope: {env_fit[0]:.0f} W per m/s, R² {env_fit[2]:.3f}; '
      f'PPO: {ppo_fit[0]:.0f} W per m/s, R² {ppo_fit[2]:.3f}',
      bool(env_fit[2] >= LINEAR_R2 and ppo_fit[2] >= LINEAR_R2)))

  if bayesopt is not None and 'band' in bayesopt:
    bands = bo_against_grid(grid, bayesopt)
    numbers['bo_against_grid'] = bands.to_dict('records')
    better = int((bands['bo_over_grid'] <= BO_TOLERANCE).sum())
    claims.append(Claim(
        'BO matches or beats the grid', 'most bands, two outliers (Fig. 2)',
        f'BO ≤ {BO_TOLERANCE:g}× the grid\'s least APPV in {better} of '
        f'{len(bands)} bands (BO/grid {bands["bo_over_grid"].min():.2f}–'
        f'{bands["bo_over_grid"].max():.2f})',
        better >= min(BO_BANDS_NEEDED, len(bands))))

  row = comparison.loc[(comparison['target_velocity_mps'] - 0.15)
                       .abs().idxmin()]
  claims.append(Claim(
      'PPO saves 35–65 % at 0.15 m/s', '35–65 %',
      f'{row["saving_pct"]:.0f} % ({row["ppo_power_w"]:.1f} W against '
      f'{row["gait_power_w"]:.1f} W)',
      bool(row['saving_pct'] >= PAPER_SAVING[0])))

  finite = comparison.dropna(subset=['saving_pct'])
  losing = finite[finite['saving_pct'] <= 0]
  numbers['targets_where_ppo_loses'] = losing[
      'target_velocity_mps'].tolist()
  lost = ', '.join(f'{v:.3f}' for v in losing['target_velocity_mps'])
  claims.append(Claim(
      'PPO uses less power than the gait equation across the range',
      'all but one outlier near 0.02 m/s (Fig. 3)',
      f'at {len(finite) - len(losing)} of {len(finite)} targets'
      + (f' (not at {lost} m/s)' if len(losing) else ''),
      len(losing) == 0))

  low, high = (gait_types[v] for v in GAIT_TYPE_VELOCITIES)
  numbers['gait_type'] = {str(v): gait_types[v] for v in gait_types}
  claims.append(Claim(
      'concertina-like at low speed, slithering at high speed',
      'concertina at 0.05 m/s, slithering at 0.25 m/s (Fig. 2)',
      f'joints at rest {low["standstill_fraction"]:.0%} at 0.05 m/s against '
      f'{high["standstill_fraction"]:.0%} at 0.25 m/s; body waves '
      f'{low["body_waves"]:.1f} against {high["body_waves"]:.1f}',
      bool(low['standstill_fraction'] > high['standstill_fraction'])))

  profile = [float(profile_row[c]) for c in profile_row.index
             if str(c).startswith('power_j')]
  top = int(np.argmax(profile)) + 1
  numbers['best_gait_profile_w'] = profile
  claims.append(Claim(
      'the head joint spends most power in the best gait at 0.25 m/s',
      'joint 1 (Fig. 5)',
      f'joint {top} ({max(profile):.1f} W of {sum(profile):.1f} W; joint 1: '
      f'{profile[0]:.1f} W)', top == 1))
  return claims, numbers


def format_table(claims: Sequence[Claim]) -> str:
  lines = ['| claim | paper | ours | holds | measured by |',
           '|---|---|---|---|---|']
  for c in claims:
    lines.append(f'| {c.claim} | {c.paper} | {c.ours} | '
                 f'{"holds" if c.holds else "does not hold"} | '
                 f'`{c.command}` |')
  return '\n'.join(lines)
