"""`snake-suite robustness`: the shipped controllers on a changed robot.

The paper evaluates its controllers on the nominal robot only. This report
runs the shared protocol (`evaluation.evaluate`) for the shipped PPO policy
and for the most efficient gait-equation set of the shipped grid table at
each target velocity (the least-power set within 0.01 m/s of it, as
Figure 5 picks it), on robustness variants of the task
(`TrackVelocity`'s options):

  nominal          the robot as shipped;
  floor_friction   the wheel-floor sliding friction in place of 1.25;
  mass_scale       every body's mass and inertia times a factor;
  locked_joint     one joint seized at its initial (straight) angle for
                   the whole episode (value: the joint, head joint 1).

Each variant is a fixed value, so every row is one deterministic episode
(the controllers and the seed are those of the nominal protocol). The gait
sets do not track a target; their "tracking error" is the distance from
the target velocity they were chosen for. OUT receives:

  robustness.csv       one row per controller, variant, value and target:
                       velocity_mps, tracking_error_mps, power_w, ...;
  robustness.png/.svg  mean velocity against each variant's value.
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
from snake_suite.experiments import parallel
from snake_suite.protocol import evaluation, tables, unavailable
from snake_suite.utils import fileio, locks
from snake_suite.visualisation import figures, ppo_figures

__all__ = ['RESULTS_CSV', 'FIGURE_STEM', 'COLUMNS', 'NOMINAL', 'Settings',
    'FULL', 'QUICK', 'Variant', 'variants', 'best_gait_specs',
    'evaluate_robustness', 'figure', 'write_report']

RESULTS_CSV = 'robustness.csv'
FIGURE_STEM = 'robustness'
COLUMNS = ('controller', 'spec', 'variant', 'value', 'target_velocity_mps',
           'velocity_mps', 'tracking_error_mps', 'power_w', 'diverged',
           'steps', 'skip', 'seed')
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

  def __post_init__(self):
    # On a frictionless floor the wheels have no grip and every episode
    # diverges (PPO and the gait sets alike): rows of NaN, not a result.
    bad = [f for f in self.frictions if not f > 0]
    if bad:
      raise ValueError(f'floor frictions must be > 0 (--frictions), got '
                       f'{", ".join(f"{f:g}" for f in bad)}: on a '
                       'frictionless floor the simulation diverges in every '
                       'episode.')


# The default: the authors' friction down to about half, +-50 % mass, the
# middle joint seized; the protocol's 1000 steps (about 30 s on 2 cores).
FULL = Settings(targets=(0.1, 0.2), frictions=(0.6, 0.8, 1.0, 1.25),
                mass_scales=(0.5, 1.0, 1.5), locked_joints=(4,),
                steps=evaluation.EPISODE_STEPS, skip=evaluation.SKIP_STEPS)
# `--quick`: one target, the range's ends, short episodes (a few seconds).
QUICK = Settings(targets=(0.1,), frictions=(0.6, 1.25), mass_scales=(0.5, 1.5),
                 locked_joints=(4,), steps=300, skip=100)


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


def best_gait_specs(grid: pd.DataFrame, targets: Sequence[float]
                    ) -> dict[float, str]:
  """Per target, the spec of the least-power grid set within 0.01 m/s.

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
    values = ','.join(f'{float(row[gait.PARAMETER_COLUMNS[p]]):g}'
                      for p in gait.PARAMETERS)
    convention = str(row.get('convention', gait.DEFAULT_CONVENTION))
    specs[float(target)] = f'gait:{values}' + (
        '' if convention == gait.DEFAULT_CONVENTION else f':{convention}')
  return specs


def _evaluate_one(name: str, spec: str, target: float, variant: Variant,
                  steps: int, skip: int, seed: int) -> dict:
  """One row; module level so that worker processes can run it."""
  torch.set_num_threads(1)  # the same arithmetic in every process.
  policy = controllers.resolve(spec).make()
  result = evaluation.evaluate(policy, target_velocity=target, steps=steps,
                               skip=skip, seed=seed,
                               task_kwargs=dict(variant.task_kwargs))
  return {'controller': name, 'spec': spec, 'variant': variant.name,
          'value': variant.value, 'target_velocity_mps': target,
          'velocity_mps': result.velocity_mps,
          'tracking_error_mps': abs(result.velocity_mps - target),
          'power_w': result.power_w, 'diverged': result.diverged,
          'steps': steps, 'skip': skip, 'seed': seed}


def evaluate_robustness(settings: Settings, grid: pd.DataFrame,
                        controller: str = 'ppo:pretrained', seed: int = 0,
                        workers: int = 2, progress: bool = False
                        ) -> pd.DataFrame:
  """Every controller on every variant at every target: the result table.

  The variants' task options are checked (an environment of each is built)
  before any episode runs. Rows come back in a fixed order for any number
  of `workers` (forked processes, one torch thread each).

  Args:
    settings: Targets, variants and protocol length.
    grid: The grid-search table the gait sets are picked from.
    controller: The learned controller's spec (`agents.controllers`).
    seed: The protocol's environment seed.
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
  for variant in found:
    evaluation.make_environment(None, settings.steps, seed,
                                variant.task_kwargs).close()
  gaits = best_gait_specs(grid, settings.targets)
  jobs = []
  for target in settings.targets:
    for name, spec in (('ppo', controller), ('gait', gaits[float(target)])):
      jobs += [(name, spec, float(target), variant, settings.steps,
                settings.skip, seed) for variant in found]
  rows = parallel.run_jobs(_evaluate_one, jobs, workers, 'robustness', 'episode',
                            progress)
  return pd.DataFrame(rows, columns=list(COLUMNS))


def _series(table: pd.DataFrame):
  """(label, rows) per controller and target, in the table's order."""
  keys = table[['controller', 'target_velocity_mps']].drop_duplicates()
  for controller, target in keys.itertuples(index=False):
    rows = table[(table['controller'] == controller) &
                 (table['target_velocity_mps'] == target)]
    yield f'{controller} at {target:g} m/s', float(target), rows


def figure(table: pd.DataFrame) -> Figure:
  """Mean velocity against friction and mass scale; nominal vs locked."""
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
                 grid: pd.DataFrame | None = None, seed: int = 0,
                 workers: int = 2, progress: bool = False) -> pd.DataFrame:
  """Evaluates and writes robustness.csv and the figure into `out`.

  Args:
    out: The folder (created; one run at a time holds its lock).
    settings: See `Settings`; `FULL` by default.
    controller: The learned controller's spec.
    grid: The grid table; None takes the shipped one.
    seed, workers, progress: As `evaluate_robustness`.

  Returns:
    The table written.
  """
  out = pathlib.Path(out)
  if grid is None:
    grid = tables.load_baseline_table('grid')
  with locks.folder_lock(out):
    # A run killed mid-write left its temporary files: clear them (the
    # writers are atomic, so nothing else is torn).
    fileio.remove_torn_writes(out)
    table = evaluate_robustness(settings, grid, controller, seed, workers,
                                progress)
    diverged = table['diverged'].astype(bool)
    written, notes = unavailable.mark(table, {
        column: 'the simulation diverged on this robot, so the episode has '
                'no figures' for column in _FIGURE_COLUMNS})
    tables.write_table(written, out / RESULTS_CSV)
    figures.save_figure(figure(table), str(out / FIGURE_STEM))
  if diverged.any():
    which = ', '.join(dict.fromkeys(
        f'{c} on {v}={x:g}' if v != NOMINAL else f'{c} on {v}'
        for c, v, x in table.loc[diverged, ['controller', 'variant',
                                            'value']].itertuples(index=False)))
    warnings.warn(f'{int(diverged.sum())} of {len(table)} episodes diverged '
                  f'({which}); {"; ".join(notes)}.', stacklevel=2)
  return table
