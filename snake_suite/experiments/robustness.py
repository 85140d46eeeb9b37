"""`snake-suite robustness`: the shipped controllers on a changed robot.

The paper evaluates its controllers on the nominal robot only. This report
runs the shared protocol (`evaluation.evaluate`) for the shipped PPO policy
and for the most efficient gait-equation set at each target velocity (the
least-power set within 0.01 m/s of it, as Figure 5 picks it, among the
shipped envelope's candidates by their selection-replicate means:
`gait_table`), on robustness variants of the task
(`TrackVelocity`'s options):

  nominal          the robot as shipped;
  floor_friction   the wheel-floor sliding friction in place of 1.25;
  mass_scale       every body's mass and inertia times a factor;
  locked_joint     one joint seized at its initial (straight) angle for
                   the whole episode (value: the joint, head joint 1).

Each variant is a fixed value; each point (controller, variant, value,
target) is the protocol's K replicate episodes (`replicates.REPORT`: seeds
0..7 from joint angles perturbed by 1e-3 rad), because one episode of this
robot is one draw from a wide distribution. The gait sets do not track a
target; their "tracking error" is the distance from the target velocity
they were chosen for. OUT receives:

  robustness.csv          one row per replicate of each point (its `seed`):
                          velocity_mps, tracking_error_mps, power_w, ...;
  robustness_summary.csv  one row per point: each figure's mean and 95 %
                          interval (`replicates.summarise_table`);
  robustness.png/.svg     mean velocity against each variant's value.
"""

from __future__ import annotations

import dataclasses
import math
import pathlib
import warnings
from typing import Mapping, Sequence

import numpy as np
import pandas as pd
import torch
from matplotlib.figure import Figure

from snake_suite.agents import controllers, gait
from snake_suite.experiments import parallel, replicated
from snake_suite.protocol import evaluation, replicates, tables, unavailable
from snake_suite.utils import fileio, locks
from snake_suite.visualisation import figures, ppo_figures

__all__ = ['RESULTS_CSV', 'SUMMARY_CSV', 'FIGURE_STEM', 'COLUMNS',
    'POINT_COLUMNS', 'NOMINAL', 'Settings', 'FULL', 'QUICK', 'Variant',
    'variants', 'gait_table', 'best_gait_specs', 'evaluate_robustness',
    'summarise', 'figure', 'write_report']

RESULTS_CSV = 'robustness.csv'
SUMMARY_CSV = 'robustness_summary.csv'
FIGURE_STEM = 'robustness'
COLUMNS = ('controller', 'spec', 'variant', 'value', 'target_velocity_mps',
           'velocity_mps', 'tracking_error_mps', 'power_w', 'diverged',
           'steps', 'skip', 'seed')
# The columns that name a point; its K replicates share them.
POINT_COLUMNS = ('controller', 'spec', 'variant', 'value',
                 'target_velocity_mps', 'steps', 'skip')
NOMINAL = 'nominal'
# The figures a diverged episode lacks (written 'n/a', `unavailable.mark`).
_FIGURE_COLUMNS = ('velocity_mps', 'tracking_error_mps', 'power_w')


@dataclasses.dataclass(frozen=True)
class Settings:
  """What a robustness run evaluates."""

  targets: tuple[float, ...]  # m/s
  frictions: tuple[float, ...]  # wheel-floor sliding friction
  mass_scales: tuple[float, ...]
  locked_joints: tuple[int, ...]  # 1..n_joints, head joint 1
  steps: int
  skip: int
  replicates: replicates.Replicates = replicates.REPORT

  def __post_init__(self):
    if not isinstance(self.replicates, replicates.Replicates):
      raise ValueError(f'replicates must be a protocol.replicates.Replicates, '
                       f'got {self.replicates!r}.')
    # On a frictionless floor the wheels have no grip and every episode
    # diverges (PPO and the gait sets alike): rows of NaN, not a result.
    bad = [f for f in self.frictions if not f > 0]
    if bad:
      raise ValueError(f'floor frictions must be > 0 (--frictions), got '
                       f'{", ".join(f"{f:g}" for f in bad)}: on a '
                       'frictionless floor the simulation diverges in every '
                       'episode.')


# The default: the authors' friction down to about half, +-50 % mass, the
# middle joint seized; the protocol's 1000 steps and K = 8 replicates (288
# episodes, a few minutes on 2 cores).
FULL = Settings(targets=(0.1, 0.2), frictions=(0.6, 0.8, 1.0, 1.25),
                mass_scales=(0.5, 1.0, 1.5), locked_joints=(4,),
                steps=evaluation.EPISODE_STEPS, skip=evaluation.SKIP_STEPS)
# `--quick`: one target, the range's ends, short episodes, two replicates
# (seconds; two so that the intervals exist, not to be cited).
QUICK = Settings(targets=(0.1,), frictions=(0.6, 1.25), mass_scales=(0.5, 1.5),
                 locked_joints=(4,), steps=300, skip=100,
                 replicates=replicates.Replicates(k=2))


@dataclasses.dataclass(frozen=True)
class Variant:
  """One robot: a name, the option's value and the task options."""

  name: str
  value: float
  task_kwargs: Mapping


def variants(settings: Settings) -> list[Variant]:
  """The nominal robot, then each friction, mass scale and locked joint."""
  found = [Variant(NOMINAL, math.nan, {})]
  found += [Variant('floor_friction', float(f), {'floor_friction': float(f)})
            for f in settings.frictions]
  found += [Variant('mass_scale', float(s), {'mass_scale': float(s)})
            for s in settings.mass_scales]
  found += [Variant('locked_joint', float(j), {'damaged_joints': [
      {'joint': int(j), 'mode': 'locked'}]}) for j in settings.locked_joints]
  return found


def gait_table() -> pd.DataFrame:
  """The replicated envelope's candidates, each its means over the 4
  selection replicates the shipped envelope was chosen on
  (`replicated_selection.csv.gz`): where the gait sets come from by
  default. The robustness rows are then measured on the report seeds, so
  choosing and reporting never share an episode; the single-episode grid
  would pick the luckiest draw near each target, and the envelope's 24
  chosen gaits leave gaps wider than 0.01 m/s (none near 0.2 m/s)."""
  rows = tables.read_shipped_table(replicated.SHIPPED_SELECTION,
                                   kind='replicated selection')
  return replicates.summarise_table(rows, list(gait.PARAMETERS),
                                    ('velocity_mps', 'power_w'))


def _exact(value: float) -> str:
  """The shortest text that reads back as `value`: '50' for a grid value,
  all the digits of a BO set's (6 significant digits would run another
  gait than the table's)."""
  short = f'{value:g}'
  return short if float(short) == value else repr(value)


def best_gait_specs(grid: pd.DataFrame, targets: Sequence[float]
                    ) -> dict[float, str]:
  """Per target, the spec of the least-power set of `grid` (a gait table:
  the grid search's, or `gait_table()`) within 0.01 m/s.

  Raises:
    ValueError: No set of the table runs within 0.01 m/s of a target.
  """
  specs = {}
  for target in targets:
    row = ppo_figures.most_efficient_at(grid, float(target))
    if row is None:
      raise ValueError(f'no gait-equation set of the grid table runs within '
                       f'{ppo_figures.SPEED_TOLERANCE} m/s of the target '
                       f'{target:g} m/s; choose other --targets.')
    values = ','.join(_exact(float(row[gait.PARAMETER_COLUMNS[p]]))
                      for p in gait.PARAMETERS)
    convention = str(row.get('convention', gait.DEFAULT_CONVENTION))
    specs[float(target)] = f'gait:{values}' + (
        '' if convention == gait.DEFAULT_CONVENTION else f':{convention}')
  return specs


def _evaluate_one(name: str, spec: str, target: float, variant: Variant,
                  steps: int, skip: int, seed: int,
                  report: replicates.Replicates) -> dict:
  """One replicate's row; module level so that worker processes can run
  it."""
  torch.set_num_threads(1)  # the same arithmetic in every process.
  policy = controllers.resolve(spec).make()
  result = evaluation.evaluate(policy, target_velocity=target, steps=steps,
                               skip=skip, seed=seed,
                               task_kwargs=report.task_kwargs(
                                   variant.task_kwargs))
  return {'controller': name, 'spec': spec, 'variant': variant.name,
          'value': variant.value, 'target_velocity_mps': target,
          'velocity_mps': result.velocity_mps,
          'tracking_error_mps': abs(result.velocity_mps - target),
          'power_w': result.power_w, 'diverged': result.diverged,
          'steps': steps, 'skip': skip, 'seed': seed}


def evaluate_robustness(settings: Settings, grid: pd.DataFrame,
                        controller: str = 'ppo:pretrained',
                        workers: int = 2, progress: bool = False
                        ) -> pd.DataFrame:
  """Every controller on every variant at every target, K replicates each:
  the result table, one row per replicate.

  The variants' task options are checked (an environment of each is built)
  before any episode runs. Rows come back in a fixed order for any number
  of `workers` (forked processes, one torch thread each).

  Args:
    settings: Targets, variants, protocol length and replicates.
    grid: The gait table the gait sets are picked from (`gait_table()`).
    controller: The learned controller's spec (`agents.controllers`).
    workers: Evaluation processes.
    progress: Show a progress bar.

  Raises:
    ValueError: Bad settings or options (named), or a target without a
      gait set near it.
  """
  evaluation.check_protocol(settings.steps, settings.skip)
  if not isinstance(workers, int) or workers < 1:
    raise ValueError(f'workers must be an integer >= 1, got {workers!r}.')
  if not settings.targets:
    raise ValueError('targets must hold at least one target velocity.')
  controllers.resolve(controller)  # a bad spec fails before any work.
  found = variants(settings)
  report = settings.replicates
  for variant in found:
    evaluation.make_environment(None, settings.steps, report.first_seed,
                                report.task_kwargs(variant.task_kwargs)
                                ).close()
  gaits = best_gait_specs(grid, settings.targets)
  jobs = []
  for target in settings.targets:
    for name, spec in (('ppo', controller), ('gait', gaits[float(target)])):
      jobs += [(name, spec, float(target), variant, settings.steps,
                settings.skip, seed, report)
               for variant in found for seed in report.seeds]
  rows = parallel.run_jobs(_evaluate_one, jobs, workers, 'robustness', 'episode',
                            progress)
  return pd.DataFrame(rows, columns=list(COLUMNS))


def summarise(table: pd.DataFrame) -> pd.DataFrame:
  """One row per point: each figure's mean over its replicates and 95 %
  interval (`replicates.summarise_table`; diverged replicates left out and
  counted)."""
  return replicates.summarise_table(table, POINT_COLUMNS, _FIGURE_COLUMNS)


def _series(table: pd.DataFrame):
  """(label, rows) per controller and target, in the table's order, from a
  `summarise` table (one row per point)."""
  keys = table[['controller', 'target_velocity_mps']].drop_duplicates()
  for controller, target in keys.itertuples(index=False):
    rows = table[(table['controller'] == controller) &
                 (table['target_velocity_mps'] == target)]
    yield f'{controller} at {target:g} m/s', float(target), rows


def figure(table: pd.DataFrame) -> Figure:
  """Mean velocity (over the replicates) against friction and mass scale;
  nominal vs locked. `table`: a `summarise` table."""
  fig = Figure(figsize=(12.0, 4.0), layout='constrained')
  axes = fig.subplots(1, 3, sharey=True)
  panels = (('floor_friction', 'wheel-floor sliding friction', 1.25),
            ('mass_scale', 'mass and inertia scale', 1.0))
  colors = {}
  for ax, (variant, label, nominal_x) in zip(axes, panels):
    for name, target, rows in _series(table):
      shown = rows[rows['variant'] == variant].sort_values('value')
      line, = ax.plot(shown['value'], shown['velocity_mps'], marker='o',
                      ls='-' if name.startswith('ppo') else '--',
                      color=colors.get(name), label=name)
      colors[name] = line.get_color()
      nominal = rows[rows['variant'] == NOMINAL]
      ax.plot([nominal_x] * len(nominal), nominal['velocity_mps'], marker='*',
              ms=11, ls='none', color=line.get_color())
      ax.axhline(target, color='grey', lw=0.5, ls=':')
    ax.set_xlabel(f'{label} (star: nominal)')
    ax.grid(True, lw=0.3, alpha=0.5)
  axes[0].set_ylabel('mean forward velocity [m/s]')
  axes[0].legend(fontsize='small')
  ax = axes[2]
  labels, nominal_v, locked_v = [], [], []
  locked_joints = sorted(table.loc[table['variant'] == 'locked_joint',
                                   'value'].unique())
  for name, _, rows in _series(table):
    labels.append(name)
    nominal_v.append(float(rows.loc[rows['variant'] == NOMINAL,
                                    'velocity_mps'].iloc[0]))
    locked_v.append([float(rows.loc[(rows['variant'] == 'locked_joint') &
                                    (rows['value'] == j),
                                    'velocity_mps'].iloc[0])
                     for j in locked_joints])
  x = np.arange(len(labels))
  width = 0.8 / (1 + len(locked_joints))
  ax.bar(x, nominal_v, width, label='nominal', color='tab:green')
  for k, joint in enumerate(locked_joints):
    ax.bar(x + (k + 1) * width, [v[k] for v in locked_v], width,
           label=f'joint {joint:g} locked', color='tab:red', alpha=0.6 + 0.4 *
           (k == 0))
  ax.set_xticks(x + width * len(locked_joints) / 2, labels, rotation=20,
                fontsize='small')
  ax.legend(fontsize='small')
  ax.grid(True, axis='y', lw=0.3, alpha=0.5)
  fig.suptitle('Robustness: mean velocity on changed robots (dotted: '
               'targets)')
  return fig


def write_report(out: str | pathlib.Path, settings: Settings = FULL,
                 controller: str = 'ppo:pretrained',
                 grid: pd.DataFrame | None = None,
                 workers: int = 2, progress: bool = False
                 ) -> tuple[pd.DataFrame, pd.DataFrame]:
  """Evaluates and writes robustness.csv, its summary and the figure into
  `out`.

  Args:
    out: The folder (created; one run at a time holds its lock).
    settings: See `Settings`; `FULL` by default.
    controller: The learned controller's spec.
    grid: The gait table; None takes the shipped replicated envelope
      (`gait_table`).
    workers, progress: As `evaluate_robustness`.

  Returns:
    (the per-replicate table, its `summarise` table), as written.
  """
  out = pathlib.Path(out)
  if grid is None:
    grid = gait_table()
  with locks.folder_lock(out):
    # A run killed mid-write left its temporary files: clear them (the
    # writers are atomic, so nothing else is torn).
    fileio.remove_torn_writes(out)
    table = evaluate_robustness(settings, grid, controller, workers,
                                progress)
    diverged = table['diverged'].astype(bool)
    written, notes = unavailable.mark(table, {
        column: 'the simulation diverged on this robot, so the episode has '
                'no figures' for column in _FIGURE_COLUMNS})
    tables.write_table(written, out / RESULTS_CSV)
    summary = summarise(table)
    tables.write_table(summary, out / SUMMARY_CSV)
    figures.save_figure(figure(summary), str(out / FIGURE_STEM))
  if diverged.any():
    which = ', '.join(dict.fromkeys(
        f'{c} on {v}={x:g}' if v != NOMINAL else f'{c} on {v}'
        for c, v, x in table.loc[diverged, ['controller', 'variant',
                                            'value']].itertuples(index=False)))
    warnings.warn(f'{int(diverged.sum())} of {len(table)} episodes diverged '
                  f'({which}); {"; ".join(notes)}.', stacklevel=2)
  return table, summary
