"""The lower envelope: the most efficient gait-equation set per velocity.

The paper compares PPO with the least power any gait needs at the velocity
PPO reached. `lower_envelope` picks the least-power row in each velocity
bin of a results table (grid, BO or both); `envelope_power_at` interpolates
it at another controller's achieved velocity, never extrapolating.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np
import pandas as pd

from snake_suite.protocol import tables

__all__ = ['DEFAULT_BINS', 'VELOCITY', 'POWER', 'valid_rows',
    'velocity_bin_edges', 'lower_envelope', 'default_envelope',
    'envelope_power_at']

DEFAULT_BINS = 25  # equal-width velocity bins from 0 to the fastest set.
VELOCITY = 'velocity_mps'
POWER = 'power_w'


def valid_rows(table: pd.DataFrame) -> pd.DataFrame:
  """Rows that moved forward with finite figures and did not diverge."""
  ok = np.isfinite(table[VELOCITY]) & np.isfinite(table[POWER])
  ok &= table[VELOCITY] > 0
  if 'diverged' in table:
    ok &= ~table['diverged'].astype(bool)
  return table[ok]


def velocity_bin_edges(table: pd.DataFrame,
                       bins: int | Sequence[float] = DEFAULT_BINS
                       ) -> np.ndarray:
  """Bin edges: `bins` equal bins over (0, fastest], or the edges given."""
  if np.ndim(bins) == 0:
    if int(bins) < 1:
      raise ValueError(f'bins must be >= 1, got {bins}.')
    rows = valid_rows(table)
    top = float(rows[VELOCITY].max()) if len(rows) else 1.0
    return np.linspace(0.0, top, int(bins) + 1)
  edges = np.asarray(bins, dtype=float)
  if edges.ndim != 1 or len(edges) < 2 or np.any(np.diff(edges) <= 0):
    raise ValueError('bin edges must be an increasing 1-D sequence.')
  return edges


def lower_envelope(table: pd.DataFrame,
                   bins: int | Sequence[float] = DEFAULT_BINS
                   ) -> pd.DataFrame:
  """The least-power row in each velocity bin: the most efficient gaits.

  Args:
    table: Result rows (any controller) with velocity_mps and power_w.
    bins: Number of equal-width bins from 0 to the fastest valid row, or
      explicit edges in m/s (right edge inclusive in the last bin).

  Returns:
    One row per non-empty bin, sorted by velocity, with all of `table`'s
    columns after `velocity_bin_lo_mps` and `velocity_bin_hi_mps`.
  """
  rows = valid_rows(table).reset_index(drop=True)  # labels may repeat.
  edges = velocity_bin_edges(table, bins)
  index = np.digitize(rows[VELOCITY], edges[1:-1], right=True)
  inside = (rows[VELOCITY] >= edges[0]) & (rows[VELOCITY] <= edges[-1])
  rows, index = rows[inside.to_numpy()], index[inside.to_numpy()]
  if not len(rows):
    return pd.DataFrame(columns=['velocity_bin_lo_mps',
                                 'velocity_bin_hi_mps', *table.columns])
  best = rows.groupby(index)[POWER].idxmin()
  envelope = rows.loc[best.to_numpy()].copy()
  envelope.insert(0, 'velocity_bin_hi_mps', edges[best.index.to_numpy() + 1])
  envelope.insert(0, 'velocity_bin_lo_mps', edges[best.index.to_numpy()])
  return envelope.sort_values(VELOCITY).reset_index(drop=True)


def default_envelope(bins: int | Sequence[float] = DEFAULT_BINS
                     ) -> pd.DataFrame:
  """The envelope of the shipped grid and BO tables together."""
  table = pd.concat([tables.load_baseline_table('grid'),
                     tables.load_baseline_table('bayesopt')],
                    ignore_index=True)
  return lower_envelope(table, bins)


def envelope_power_at(velocity, envelope: pd.DataFrame | None = None
                      ) -> np.ndarray | float:
  """The best gait-equation power at a velocity, by linear interpolation.

  Args:
    velocity: m/s, scalar or array.
    envelope: A `lower_envelope` table; default: the shipped grid + BO.

  Returns:
    W; NaN outside the envelope's velocity range (no extrapolation).
  """
  envelope = default_envelope() if envelope is None else envelope
  v = envelope[VELOCITY].to_numpy(dtype=float)
  p = envelope[POWER].to_numpy(dtype=float)
  order = np.argsort(v)
  v, p = v[order], p[order]
  query = np.asarray(velocity, dtype=float)
  out = np.interp(query, v, p) if len(v) else np.full(query.shape, np.nan)
  out = np.where((query >= v[0]) & (query <= v[-1]), out, np.nan) if len(
      v) else out
  return out if out.ndim else float(out)
