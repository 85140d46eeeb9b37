"""Figure 3 on replicates, on both velocity scales side by side.

The paper's Figure 3 plots power against velocity for the gait equation
and PPO. Its velocity axis is the authors' reading (about 0.75 x the true
progress; `snake_suite.tasks.snake`), ours is the centre of mass's
progress. Here one panel per scale shows the replicated envelope's gaits
and each controller's points at the 46 targets, every point a mean over
the protocol's K episodes with its 95 % interval on both axes, so a reader
sees where the paper's 0.15 m/s lies on our axis and how wide each point
is.
"""

from __future__ import annotations

from typing import Mapping

import pandas as pd
from matplotlib.figure import Figure

from snake_suite.experiments import replicated, shipped_envelope
from snake_suite.protocol import evaluation, replicates, tables
from snake_suite.visualisation import figures

__all__ = ['figure3_scales', 'shipped_figure3_scales', 'shipped_extras']

SCALE_TITLES = {'true': 'true velocity (centre-of-mass progress)',
                'paper': "the paper's scale (the authors' reading)"}
# One colour per controller, in the order given; the first is PPO's red.
COLOURS = ('tab:red', 'tab:green', 'tab:purple', 'tab:brown', 'tab:pink')


def _errorbar(ax, points: pd.DataFrame, column: str, **style) -> None:
  x, y = points[column], points['power_w']
  ax.errorbar(x, y,
              xerr=[x - points[f'{column}_ci_low'],
                    points[f'{column}_ci_high'] - x],
              yerr=[y - points['power_w_ci_low'],
                    points['power_w_ci_high'] - y],
              ls='none', capsize=0, elinewidth=0.6, **style)


def figure3_scales(policies: Mapping[str, pd.DataFrame],
                   envelopes: Mapping[str, pd.DataFrame]) -> Figure:
  """Power against velocity on both scales, every point with its CIs.

  Args:
    policies: Name -> per-replicate rows at the targets
      (`replicated.evaluate_policy`).
    envelopes: Scale -> the envelope gaits' summary rows in that scale
      (`replicated_envelope_{scale}.csv`: means and CI columns).
  """
  if not policies:
    raise ValueError('policies must hold at least one controller.')
  fig = Figure(figsize=(11.0, 4.6), layout='constrained')
  axes = fig.subplots(1, len(replicated.SCALES), sharey=True)
  summaries = {name: replicates.summarise_table(
      rows, ('target_velocity_mps',),
      ('velocity_mps', 'authors_velocity_mps', 'power_w'))
      for name, rows in policies.items()}
  top = max(float(s['power_w_ci_high'].max()) for s in summaries.values())
  for ax, (scale, reading) in zip(axes, replicated.SCALES.items()):
    column = evaluation.reading_column(reading)
    gaits = envelopes.get(scale)
    if gaits is not None and len(gaits):
      gaits = gaits.sort_values(column)
      ax.plot(gaits[column], gaits['power_w'], color='navy', lw=1.2,
              marker='o', ms=3, label='replicated envelope (grid + BO)')
      _errorbar(ax, gaits, column, color='navy')
    for colour, (name, points) in zip(COLOURS, summaries.items()):
      _errorbar(ax, points, column, color=colour, marker='o', ms=3.5,
                label=name)
    ax.axvline(replicated.HEADLINE_VELOCITY, color='grey', lw=0.6, ls=':')
    ax.set_xlabel(f'mean velocity [m/s], {SCALE_TITLES[scale]}')
    ax.set_xlim(left=0.0)
    ax.grid(True, lw=0.3, alpha=0.5)
    ax.set_title(f'{scale} scale')
  axes[0].set_ylabel('mean power P [W]')
  axes[0].set_ylim(0.0, 1.15 * top)
  axes[0].legend(loc='upper left', fontsize='small')
  fig.suptitle('Figure 3 on replicates: mean of K episodes, 95 % CIs; '
               'dotted: 0.15 m/s')
  return fig


# Runs shipped by `shipped_envelope.ship` whose first policy the figure
# adds: the variant trained in the authors' reading.
EXTRA_RUNS = ('authors',)


def shipped_extras() -> dict[str, str]:
  """Name -> shipped per-replicate table of each `EXTRA_RUNS` run's first
  policy, for those the package ships."""
  extras = {}
  for label in EXTRA_RUNS:
    summary = shipped_envelope.shipped(label)
    if summary:
      name = next(iter(summary['policies']))
      extras[name] = f'replicated_policy_{replicated._safe_name(name)}.csv'
  return extras


def shipped_figure3_scales(stem: str,
                           extra: Mapping[str, str] | None = None
                           ) -> list[str]:
  """Draws the figure from the shipped replicated files (no simulation)
  and writes `stem`.png/.svg.

  Args:
    stem: Output path without suffix.
    extra: More controllers: name -> shipped per-replicate table
      (e.g. a variant's `replicated_policy_*.csv`).
  """
  summary = replicated.shipped_summary()
  if summary is None:
    raise FileNotFoundError('the package ships no replicated run '
                            f'({replicated.SHIPPED_SUMMARY}).')
  name = summary['shipped_policy']
  files = {f'PPO {name} (shipped)':
           f'replicated_policy_{replicated._safe_name(name)}.csv',
           **dict(extra or {})}
  policies = {n: tables.read_table(tables.shipped(f))
              for n, f in files.items()}
  envelopes = {scale: tables.read_table(
      tables.shipped(f'replicated_envelope_{scale}.csv'))
      for scale in replicated.SCALES}
  return figures.save_figure(figure3_scales(policies, envelopes), stem)
