"""The paper's Figures 3 and 5: the PPO controller against the gait equation.

Figure 3 stacks `figures`' layers: grid-search points, BO diamonds and PPO
points on one power-velocity axis. Figure 5 compares the per-joint power
profile of PPO at 0.25 m/s with the most efficient gait-equation set at the
same speed (read from the result tables, which hold every set's profile).
"""

from __future__ import annotations

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from snake_suite.agents.bayesopt import best_per_study
from snake_suite.protocol import evaluation
from snake_suite.protocol.envelope import (
  DEFAULT_BINS,
  POWER,
  VELOCITY,
  lower_envelope,
  valid_rows,
)
from snake_suite.visualisation import figures

FIGURE5_VELOCITY = 0.25  # m/s, the paper's Figure 5.
# Gait-equation sets within this of the speed count as "at that speed".
SPEED_TOLERANCE = 0.01  # m/s


def figure3(ppo_rows: pd.DataFrame, grid: pd.DataFrame | None = None,
            bayesopt: pd.DataFrame | None = None,
            bins: int = DEFAULT_BINS) -> Figure:
  """Power against velocity: grid points, BO diamonds, PPO points.

  The axes span the PPO's velocities (plus a margin) and a few times the
  least power there, so that the efficient region is readable; the grid's
  faster and more wasteful sets lie outside.

  Args:
    ppo_rows: The PPO evaluation table (one row per target velocity).
    grid: Grid-search table, or None to leave it out.
    bayesopt: BO table (every evaluation), or None.
    bins: Velocity bins of the grid's lower envelope.
  """
  fig, ax = figures.new_figure()
  ppo_valid = valid_rows(ppo_rows)
  v_max = 1.2 * float(ppo_valid[VELOCITY].max()) if len(
      ppo_valid) else None
  tops = [float(ppo_valid[POWER].max())] if len(ppo_valid) else []
  if grid is not None:
    figures.scatter_power_velocity(ax, grid, **figures.GRID_STYLE)
    envelope = lower_envelope(grid, bins)
    figures.plot_envelope(ax, envelope)
    shown = envelope if v_max is None else envelope[
        envelope[VELOCITY] <= v_max]
    if len(shown):
      tops.append(float(shown[POWER].max()))
  if bayesopt is not None:
    # As in Figure 4: every BO evaluation faintly, each study's best large.
    figures.scatter_power_velocity(ax, bayesopt, **figures.BAYESOPT_ALL_STYLE)
    figures.scatter_power_velocity(ax, best_per_study(bayesopt),
                                   **figures.BAYESOPT_STYLE)
  figures.scatter_power_velocity(ax, ppo_rows, **figures.PPO_STYLE)
  ax.set_ylim(0.0, 3.0 * max(tops) if tops else None)
  ax.set_xlim(0.0, v_max)
  ax.set_title('Power against velocity: gait equation and PPO')
  ax.legend(loc='upper left', fontsize='small', markerscale=1.5)
  return fig


def most_efficient_at(table: pd.DataFrame, velocity: float,
                      tolerance: float = SPEED_TOLERANCE) -> pd.Series | None:
  """The least-power valid row within `tolerance` of `velocity` (or None)."""
  rows = valid_rows(table)
  rows = rows[(rows[VELOCITY] - velocity).abs() <= tolerance]
  return None if not len(rows) else rows.loc[rows[POWER].idxmin()]


def profile(row: pd.Series) -> np.ndarray:
  """The per-joint power profile of a table row, head joint first, W.

  One value per joint of the snake the row's table holds
  (`evaluation.table_joints`), whatever its size.
  """
  columns = [c for c in evaluation.profile_columns(
      evaluation.table_joints(row.index)) if c in row.index]
  return row[columns].to_numpy(dtype=float)


def figure5(ppo_row: pd.Series, gait_row: pd.Series | None) -> Figure:
  """Per-joint power of PPO and of the best gait-equation set, bar chart."""
  fig = Figure(figsize=figures.FIGURE_SIZE, layout='constrained')
  ax = fig.add_subplot()
  ppo_profile = profile(ppo_row)
  joints = np.arange(1, len(ppo_profile) + 1)
  series = [('PPO', ppo_row, ppo_profile, figures.PPO_STYLE['color'])]
  if gait_row is not None:
    series.insert(0, ('gait equation (most efficient)', gait_row,
                      profile(gait_row), figures.GRID_STYLE['color']))
  width = 0.8 / len(series)
  for i, (name, row, values, color) in enumerate(series):
    label = (f'{name}: v = {row[VELOCITY]:.3f} m/s, '
             f'P = {row[POWER]:.2f} W')
    ax.bar(joints + (i - (len(series) - 1) / 2) * width, values, width,
           label=label, color=color, edgecolor='black', linewidth=0.3)
  ax.set_xticks(joints)
  ax.set_xlabel('joint (1 = head)')
  ax.set_ylabel('mean joint power [W]')
  ax.set_title(f'Power profile at {FIGURE5_VELOCITY:g} m/s')
  ax.grid(True, axis='y', lw=0.3, alpha=0.5)
  ax.legend(loc='upper right', fontsize='small')
  return fig
