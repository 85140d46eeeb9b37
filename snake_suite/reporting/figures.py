"""Power-velocity figures of the baselines (the paper's Figure 4).

The pieces are reusable layers, so Figure 3 (grid + BO + PPO) and other
plots stack them on one axis:

    fig, ax = new_figure()
    scatter_power_velocity(ax, grid, **GRID_STYLE)
    plot_envelope(ax, lower_envelope(grid))
    scatter_power_velocity(ax, ppo_rows, **PPO_STYLE)
    save_figure(fig, 'docs/figure3')

`lower_envelope` picks the most efficient (least power) set in each
velocity bin; `envelope_power_at` interpolates it, to compare another
controller with the best gait-equation power at the velocity it achieved.
Figures use matplotlib's object API (no pyplot), which renders headless
with Agg whatever the global backend.
"""

from __future__ import annotations

import argparse
import os
from typing import Sequence

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

DEFAULT_BINS = 25  # equal-width velocity bins from 0 to the fastest set.
FIGURE_SIZE = (6.4, 4.4)  # inches
FORMATS = ('png', 'svg')
DPI = 150
# The paper's markers: blue dots (grid), orange diamonds (BO), red (PPO).
GRID_STYLE = dict(label='grid search', color='tab:blue', marker='.', s=6,
                  alpha=0.35, linewidths=0, rasterized=True)
BAYESOPT_STYLE = dict(label='Bayesian optimisation (best per omega band)',
                      color='tab:orange', marker='D', s=36,
                      edgecolors='black', linewidths=0.5, zorder=4)
BAYESOPT_ALL_STYLE = dict(label='BO evaluations', color='tab:orange',
                          marker='D', s=7, alpha=0.35, linewidths=0,
                          rasterized=True)
PPO_STYLE = dict(label='PPO', color='tab:red', marker='o', s=24,
                 edgecolors='black', linewidths=0.3)
ENVELOPE_STYLE = dict(label='lower envelope (grid)', color='navy', lw=1.5,
                      marker='o', ms=3.5)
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
  from snake_suite.protocol import tables  # pylint: disable=g-import-not-at-top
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


# --- Drawing -----------------------------------------------------------------

def new_figure(size=FIGURE_SIZE):
  """A figure with one power-velocity axis, labelled."""
  fig = Figure(figsize=size, layout='constrained')
  ax = fig.add_subplot()
  ax.set_xlabel('mean velocity v [m/s]')
  ax.set_ylabel('mean power P [W]')
  ax.grid(True, lw=0.3, alpha=0.5)
  return fig, ax


def scatter_power_velocity(ax, table: pd.DataFrame, **style):
  """One point per valid row at (velocity_mps, power_w)."""
  rows = valid_rows(table)
  return ax.scatter(rows[VELOCITY], rows[POWER], **style)


def plot_envelope(ax, envelope: pd.DataFrame, **style):
  """The lower envelope as a line through its points."""
  return ax.plot(envelope[VELOCITY], envelope[POWER],
                 **{**ENVELOPE_STYLE, **style})


def figure4(grid: pd.DataFrame, bayesopt: pd.DataFrame | None = None,
            bins: int | Sequence[float] = DEFAULT_BINS,
            power_limit_w: float | None = None) -> Figure:
  """The paper's Figure 4: grid cloud, its lower envelope, BO diamonds.

  Args:
    grid: Grid-search rows.
    bayesopt: BO rows (every evaluation), or None. The best set of each
      study is drawn as a large diamond, the other evaluations faintly.
    bins: Velocity bins of the envelope.
    power_limit_w: Upper power limit of the axis; default: twice the
      envelope's highest point, so that the efficient region is readable
      (the grid's most wasteful sets lie far above).
  """
  fig, ax = new_figure()
  envelope = lower_envelope(grid, bins)
  scatter_power_velocity(ax, grid, **GRID_STYLE)
  if bayesopt is not None:
    from snake_suite.agents import bayesopt as bo  # pylint: disable=g-import-not-at-top
    scatter_power_velocity(ax, bayesopt, **BAYESOPT_ALL_STYLE)
  plot_envelope(ax, envelope)
  if bayesopt is not None:
    scatter_power_velocity(ax, bo.best_per_study(bayesopt), **BAYESOPT_STYLE)
  if power_limit_w is None:
    power_limit_w = 2.0 * (float(envelope[POWER].max()) if len(envelope)
                           else 1.0)
  ax.set_ylim(0.0, power_limit_w)
  ax.set_xlim(left=0.0)
  ax.set_title('Gait equation: power against velocity')
  ax.legend(loc='upper left', fontsize='small', markerscale=1.5)
  return fig


def save_figure(fig: Figure, stem: str,
                formats: Sequence[str] = FORMATS) -> list[str]:
  """Writes `stem.png`, `stem.svg`; returns the paths."""
  os.makedirs(os.path.dirname(os.path.abspath(stem)), exist_ok=True)
  paths = []
  for fmt in formats:
    path = f'{stem}.{fmt}'
    fig.savefig(path, dpi=DPI, metadata={'Date': None} if fmt == 'svg'
                else None)
    paths.append(path)
  return paths


def add_subparser(subparsers) -> None:
  parser = subparsers.add_parser(
      'figure4', help="the paper's Figure 4: power vs velocity of the grid "
                      'search with BO overlay (PNG and SVG)')
  parser.add_argument('--grid', help='grid table (default: shipped)')
  parser.add_argument('--bayesopt', help='BO table (default: shipped)')
  parser.add_argument('--bins', type=int, default=DEFAULT_BINS)
  parser.add_argument('--out', default='docs/figure4',
                      help='output path without extension')
  parser.set_defaults(func=_main)


def _main(args: argparse.Namespace) -> int:
  from snake_suite.protocol import tables  # pylint: disable=g-import-not-at-top
  from snake_suite.protocol import evaluation  # pylint: disable=g-import-not-at-top
  grid = (evaluation.read_table(args.grid) if args.grid
          else tables.load_baseline_table('grid'))
  bayesopt = (evaluation.read_table(args.bayesopt) if args.bayesopt
              else tables.load_baseline_table('bayesopt'))
  for path in save_figure(figure4(grid, bayesopt, args.bins), args.out):
    print(path)
  return 0
