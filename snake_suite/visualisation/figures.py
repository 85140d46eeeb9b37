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

import os
from typing import Sequence

import pandas as pd
from matplotlib.figure import Figure

from snake_suite.agents.bayesopt import best_per_study
from snake_suite.protocol.envelope import (
  DEFAULT_BINS,
  POWER,
  VELOCITY,
  lower_envelope,
  valid_rows,
)
from snake_suite.utils import fileio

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


# What Figure 4 reads of a BO table: each study's best evaluation.
BAYESOPT_COLUMNS = (VELOCITY, POWER, 'study', 'objective_value')


def require_columns(table: pd.DataFrame, columns: Sequence[str],
                    what: str) -> None:
  """Raises ValueError naming the `columns` that `table` lacks."""
  missing = [c for c in columns if c not in table.columns]
  if missing:
    raise ValueError(f'{what} lacks the column'
                     f'{"s" if len(missing) > 1 else ""} {", ".join(missing)}'
                     f' (it has {", ".join(map(str, table.columns)) or "none"}'
                     ').')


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

  Raises:
    ValueError: A table lacks a column the figure needs (the message names
      it; `tables.table_or_shipped` also names the file).
  """
  require_columns(grid, (VELOCITY, POWER), 'the grid table')
  if bayesopt is not None:
    require_columns(bayesopt, BAYESOPT_COLUMNS, 'the BO table')
  fig, ax = new_figure()
  envelope = lower_envelope(grid, bins)
  scatter_power_velocity(ax, grid, **GRID_STYLE)
  if bayesopt is not None:
    scatter_power_velocity(ax, bayesopt, **BAYESOPT_ALL_STYLE)
  plot_envelope(ax, envelope)
  if bayesopt is not None:
    scatter_power_velocity(ax, best_per_study(bayesopt), **BAYESOPT_STYLE)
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
  """Writes `stem.png`, `stem.svg`, each atomically; returns the paths."""
  os.makedirs(os.path.dirname(os.path.abspath(stem)), exist_ok=True)
  paths = []
  for fmt in formats:
    path = f'{stem}.{fmt}'
    with fileio.atomic_path(path) as tmp:
      fig.savefig(tmp, format=fmt, dpi=DPI,
                  metadata={'Date': None} if fmt == 'svg' else None)
    paths.append(path)
  return paths

