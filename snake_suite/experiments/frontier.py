"""How little power can a slither take? Every controller against the floor.

Issue 24's table. Per target velocity v_t, on the protocol's 8 report
replicates (the shipped replicated run's seeds, so every comparison is
paired replicate by replicate) and on the true velocity scale:

* the power floor P_floor(v_t) (`energy.power_floor`: what the wheels'
  damping and rolling friction dissipate at that speed, nothing else);
* the grid + BO envelope at v_t (the shipped replicated envelope,
  interpolated between its gaits' replicate means; it tracks by
  construction);
* the CMA-ES wave gait searched for that target (`agents.wave_search`,
  its fresh report replicates);
* PPO with the paper's reward, one row per training seed;
* constrained PPO (`--objective lagrangian`), one row per training seed.

Each controller's row carries its mean velocity and power with 95 %
intervals, its tracking error |v̄ - v_t| and whether it tracks within
0.01 m/s (decided by the interval), P / P_floor at the speed it runs,
its saving against the envelope at that speed (`replicated.compare`, the
headline's comparison), and its paired power difference with the CMA-ES
gait of the same target. `best` names, per target, the controller of
least mean power among those whose tracking interval does not lie above
the tolerance, and says whether that is decided: its paired interval lies
below every other such controller's (below the envelope by `compare`'s
verdict at its own speed).

Nothing here simulates: it reads per-replicate rows (the shipped ones by
default, `shipped_controllers`) and computes the table.
"""

from __future__ import annotations

import dataclasses
import pathlib
import warnings
from typing import Callable, Sequence

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from snake_suite.agents import search
from snake_suite.experiments import replicated, shipped_envelope
from snake_suite.protocol import evaluation, intervals, replicates, tables
from snake_suite.utils import fileio, versions
from snake_suite.visualisation import figures

__all__ = ['TARGETS', 'FAMILIES', 'Controller', 'frontier_table', 'best',
           'format_table', 'figure', 'shipped_controllers', 'ship_wave',
           'load_controllers', 'write_report', 'goals', 'shipped_goals',
           'format_goals', 'format_summary', 'WAVE_ROWS', 'TABLE']

# The five targets (m/s, true velocity): the paper's schedule.
TARGETS = (0.05, 0.10, 0.15, 0.20, 0.25)
TOLERANCE = replicated.TRACKING_TOLERANCE
# Controller families in table order -> label.
FAMILIES = {'envelope': 'grid + BO envelope',
            'wave': 'CMA-ES wave gait',
            'ppo': "PPO, the paper's reward",
            'lagrangian': 'PPO-Lagrangian'}
WAVE_ROWS = 'frontier_wave_rows.csv'     # shipped: the CMA-ES report rows.
WAVE_RUNS = 'frontier_wave_runs.json'    # shipped: their specs and costs.
TABLE = 'frontier.csv'                   # written: the table itself.
# The shipped per-replicate rows of each PPO seed, by family.
# `ppo_ten_targets` trained on the ten-target schedule the PPO-Lagrangian
# seeds train on (one seed of the paper's reward).
PPO_ROWS = {'ppo': {'ppo_seed1': 'replicated_policy_seed1.csv',
                    'ppo_seed2': 'replicated_policy_seed2.csv',
                    'ppo_seed3': 'replicated_policy_seed3.csv',
                    'ppo_ten_targets': 'replicated_policy_ten_targets.csv'},
            'lagrangian': {
                'lagrangian_seed1': 'replicated_policy_lagrangian_seed1.csv',
                'lagrangian_seed2': 'replicated_policy_lagrangian_seed2.csv',
                'lagrangian_seed3': 'replicated_policy_lagrangian_seed3.csv',
                # Seed 3 again, constrained to 0.008 m/s (a margin).
                'lagrangian_tol008_seed3':
                    'replicated_policy_lagrangian_tol008_seed3.csv'}}


@dataclasses.dataclass(frozen=True)
class Controller:
  """One controller's per-replicate rows (columns replicate,
  target_velocity_mps, velocity_mps, power_w), K per target."""

  name: str
  family: str
  rows: pd.DataFrame

  def __post_init__(self):
    if self.family not in FAMILIES or self.family == 'envelope':
      raise ValueError(f'controller {self.name!r}: family must be one of '
                       f"{[f for f in FAMILIES if f != 'envelope']}, got "
                       f'{self.family!r}.')
    missing = {'replicate', 'target_velocity_mps', 'velocity_mps',
               'power_w'} - set(self.rows.columns)
    if missing:
      raise ValueError(f'controller {self.name!r}: its rows lack the '
                       f'columns {sorted(missing)}.')

  def at(self, target: float) -> pd.DataFrame | None:
    """Its rows at `target`, in replicate order (None if it has none)."""
    rows = self.rows[np.isclose(self.rows['target_velocity_mps'], target,
                                rtol=0, atol=1e-9)]
    return rows.sort_values('replicate') if len(rows) else None


def _columns(row: dict, name: str, interval: intervals.Interval) -> None:
  row[name] = interval.estimate
  row[f'{name}_ci_low'] = interval.low
  row[f'{name}_ci_high'] = interval.high


def _tracking(error: intervals.Interval) -> str:
  """'holds' (interval at or below the tolerance), 'fails' (above it),
  else 'undecided': `replicated.tracking`'s rule, for one target."""
  if np.isfinite(error.high) and error.high <= TOLERANCE:
    return intervals.HOLDS
  if np.isfinite(error.low) and error.low > TOLERANCE:
    return intervals.FAILS
  return intervals.UNDECIDED


def frontier_table(controllers: Sequence[Controller],
                   envelope_rows: pd.DataFrame,
                   floor: Callable[[np.ndarray], np.ndarray],
                   targets: Sequence[float] = TARGETS) -> pd.DataFrame:
  """The table of the module doc: one row per (target, controller).

  Args:
    controllers: The controllers; a target a controller has no rows at is
      left out for it.
    envelope_rows: The envelope gaits' report rows (true scale), K per
      gait, on the controllers' replicate seeds.
    floor: P_floor(v) in W, vectorised.
    targets: The targets, m/s.

  Raises:
    ValueError: A controller's replicate count differs from the
      envelope's (they must share the seeds to be paired).
  """
  env_v, env_p = replicated.envelope_arrays(envelope_rows, 'velocity_mps')
  k = len(env_v)
  out = []
  for target in targets:
    target = float(target)
    f_target = float(floor(np.array([target]))[0])
    envelope = intervals.bootstrap(lambda i: replicated.envelope_at(
        np.full(i.shape[:-1], target), np.nanmean(env_v[i], axis=-2),
        np.nanmean(env_p[i], axis=-2)), k)
    row = {'target_velocity_mps': target, 'family': 'envelope',
           'controller': 'envelope', 'replicates': k,
           'floor_at_target_w': f_target}
    _columns(row, 'velocity', intervals.Interval(target, target, target, k))
    _columns(row, 'tracking_error', intervals.Interval(0.0, 0.0, 0.0, k))
    row['tracking'] = intervals.HOLDS
    _columns(row, 'power', envelope)
    _columns(row, 'p_over_floor', intervals.Interval(
        envelope.estimate / f_target, envelope.low / f_target,
        envelope.high / f_target, k))
    out.append(row)
    waves = [c for c in controllers if c.family == 'wave' and
             c.at(target) is not None]
    wave_p = (waves[0].at(target)['power_w'].to_numpy(float)
              if waves else None)
    for controller in controllers:
      rows = controller.at(target)
      if rows is None:
        continue
      v = rows['velocity_mps'].to_numpy(float)
      p = rows['power_w'].to_numpy(float)
      if len(v) != k:
        raise ValueError(f'controller {controller.name!r} has {len(v)} '
                         f'replicates at v_t = {target} but the envelope '
                         f'{k}: they must share the replicate seeds.')
      row = {'target_velocity_mps': target, 'family': controller.family,
             'controller': controller.name, 'replicates': len(v),
             'floor_at_target_w': f_target}
      with warnings.catch_warnings():
        warnings.simplefilter('ignore', RuntimeWarning)
        _columns(row, 'velocity', intervals.mean_interval(v))
        error = intervals.bootstrap(
            lambda i: np.abs(np.nanmean(v[i], axis=-1) - target), len(v))
        _columns(row, 'tracking_error', error)
        row['tracking'] = _tracking(error)
        _columns(row, 'power', intervals.mean_interval(p))
        _columns(row, 'p_over_floor', intervals.bootstrap(
            lambda i: np.nanmean(p[i], axis=-1) /
            floor(np.nanmean(v[i], axis=-1)), len(v)))
        against = replicated.compare(rows, envelope_rows).iloc[0]
        for name in ('saving_pct', 'difference'):
          row[f'{name}_vs_envelope'] = against[name]
          row[f'{name}_vs_envelope_ci_low'] = against[f'{name}_ci_low']
          row[f'{name}_vs_envelope_ci_high'] = against[f'{name}_ci_high']
        row['verdict_vs_envelope'] = against['verdict']
        if wave_p is not None and controller.family != 'wave':
          difference = intervals.bootstrap(
              lambda i: np.nanmean(p[i], axis=-1) -
              np.nanmean(wave_p[i], axis=-1), len(v))
          _columns(row, 'difference_vs_wave', difference)
          row['verdict_vs_wave'] = intervals.verdict(difference)
      out.append(row)
  return pd.DataFrame(out)


def best(table: pd.DataFrame, controllers: Sequence[Controller]
         ) -> pd.DataFrame:
  """Per target: the least-power controller among those that track.

  A controller takes part unless its tracking interval lies above the
  tolerance. The winner is the one of least mean power; `decided` says
  whether its paired power interval lies below each other participant's
  (against the envelope: `compare`'s verdict at its own speed).
  """
  by_name = {c.name: c for c in controllers}
  out = []
  for target, rows in table.groupby('target_velocity_mps', sort=True):
    eligible = rows[rows['tracking'] != intervals.FAILS]
    winner = eligible.loc[eligible['power'].idxmin()]
    beaten, open_ = [], []
    for _, other in eligible.iterrows():
      if other['controller'] == winner['controller']:
        continue
      if winner['family'] == 'envelope':
        below = other['verdict_vs_envelope'] == intervals.FAILS
      elif other['family'] == 'envelope':
        below = winner['verdict_vs_envelope'] == intervals.HOLDS
      else:
        p = by_name[winner['controller']].at(target)['power_w'].to_numpy(float)
        q = by_name[other['controller']].at(target)['power_w'].to_numpy(float)
        below = intervals.verdict(intervals.bootstrap(
            lambda i: p[i].mean(-1) - q[i].mean(-1), len(p))) == \
            intervals.HOLDS
      (beaten if below else open_).append(other['controller'])
    out.append({'target_velocity_mps': target,
                'best': winner['controller'], 'best_family': winner['family'],
                'power': winner['power'],
                'p_over_floor': winner['p_over_floor'],
                'decided': not open_, 'not_excluded': ','.join(open_),
                'excluded_for_tracking': ','.join(
                    rows.loc[rows['tracking'] == intervals.FAILS,
                             'controller'])})
  return pd.DataFrame(out)


def _ci(row, name: str, digits: int) -> str:
  """'estimate [low, high]' of a table row's figure (`Interval.format`)."""
  return intervals.Interval(row[name], row[f'{name}_ci_low'],
                            row[f'{name}_ci_high'],
                            int(row['replicates'])).format(digits)


def format_table(table: pd.DataFrame, winners: pd.DataFrame) -> str:
  """Markdown: per target, each controller's figures, and the winner."""
  lines = ['| v_t (m/s) | controller | v̄ (m/s) | tracks | P (W) | '
           'P / P_floor | saving vs envelope (%) | P − P_wave (W) |',
           '|---|---|---|---|---|---|---|---|']
  for _, r in table.iterrows():
    envelope = r['family'] == 'envelope'
    saving = ('—' if envelope else
              f"{_ci(r, 'saving_pct_vs_envelope', 1)} "
              f"({r['verdict_vs_envelope']})")
    wave = ('—' if envelope or r['family'] == 'wave' or
            'difference_vs_wave' not in r or
            not np.isfinite(r['difference_vs_wave']) else
            f"{_ci(r, 'difference_vs_wave', 1)} ({r['verdict_vs_wave']})")
    lines.append(
        f"| {r['target_velocity_mps']:.2f} | {r['controller']} | "
        f"{'= v_t' if envelope else _ci(r, 'velocity', 4)} | "
        f"{r['tracking']} | {_ci(r, 'power', 2)} | "
        f"{_ci(r, 'p_over_floor', 2)} | {saving} | {wave} |")
  lines += ['', '| v_t (m/s) | P_floor (W) | best | P (W) | P / P_floor | '
            'decided | not excluded | off the tolerance |',
            '|---|---|---|---|---|---|---|---|']
  floors = table.groupby('target_velocity_mps')['floor_at_target_w'].first()
  for _, w in winners.iterrows():
    lines.append(
        f"| {w['target_velocity_mps']:.2f} | "
        f"{floors[w['target_velocity_mps']]:.2f} | {w['best']} | "
        f"{w['power']:.2f} | {w['p_over_floor']:.2f} | "
        f"{'yes' if w['decided'] else 'no'} | {w['not_excluded'] or '—'} | "
        f"{w['excluded_for_tracking'] or '—'} |")
  return '\n'.join(lines)


COLOURS = {'envelope': 'tab:blue', 'wave': 'tab:green', 'ppo': 'tab:red',
           'lagrangian': 'tab:purple'}


def figure(table: pd.DataFrame) -> Figure:
  """P / P_floor against v_t, every controller with its 95 % interval."""
  fig = Figure(figsize=(7.5, 4.5))
  ax = fig.add_subplot()
  names = list(dict.fromkeys(table['controller']))
  others = [n for n in names if n != 'envelope']
  # The envelope at v_t; the others spread around it so bars do not hide.
  offsets = dict(zip(others, np.linspace(-0.008, 0.008, len(others))))
  offsets['envelope'] = 0.0
  labelled = set()
  for name in names:
    offset = offsets[name]
    rows = table[table['controller'] == name]
    family = rows['family'].iloc[0]
    off = rows['tracking'] == intervals.FAILS
    # Filled where it tracks (or is undecided), hollow where it misses.
    for part, hollow in ((rows[~off], False), (rows[off], True)):
      if not len(part):
        continue
      y = part['p_over_floor']
      ax.errorbar(part['target_velocity_mps'] + offset, y,
                  yerr=[y - part['p_over_floor_ci_low'],
                        part['p_over_floor_ci_high'] - y],
                  fmt='s-' if family == 'envelope' else 'o',
                  color=COLOURS[family], ms=4, capsize=2, lw=0.8,
                  mfc='none' if hollow else COLOURS[family],
                  label=None if family in labelled else FAMILIES[family])
      labelled.add(family)
  ax.axhline(1.0, color='k', lw=0.8, ls='--', label='power floor')
  ax.set_xlabel('target velocity v_t (m/s, true velocity)')
  ax.set_ylabel('P / P_floor at the speed run')
  ax.set_title('How far from the floor: 8 replicates, 95 % intervals '
               '(hollow: off the 0.01 m/s tolerance)', fontsize=9)
  ax.legend(fontsize=8)
  ax.grid(alpha=0.3)
  fig.tight_layout()
  return fig


def shipped_controllers() -> tuple[list[Controller], list[str]]:
  """The controllers whose rows the package ships, and what is missing."""
  controllers, missing = [], []
  resource = tables.shipped(WAVE_ROWS)
  if resource.is_file():
    with resource.open('r', encoding='utf-8') as f:
      controllers.append(Controller('wave', 'wave', tables.read_table(f)))
  else:
    missing.append(WAVE_ROWS)
  for family, files in PPO_ROWS.items():
    for name, file in files.items():
      resource = tables.shipped(file)
      if not resource.is_file():
        missing.append(file)
        continue
      with resource.open('r', encoding='utf-8') as f:
        controllers.append(Controller(name, family, tables.read_table(f)))
  return controllers, missing


def shipped_floor() -> Callable[[np.ndarray], np.ndarray]:
  """P_floor of the default snake (its constants read from the model)."""
  constants = evaluation.protocol_constants(evaluation.make_environment())
  return constants.power_floor


def ship_wave(run_dirs: Sequence[str | pathlib.Path], folder) -> list[str]:
  """Adds finished wave-search runs' report rows and results to `folder`
  (`WAVE_ROWS`, `WAVE_RUNS`); each must be reported on the shipped run's
  report replicates, or the pairing would be void.

  A run replaces what `folder` already ships for its target; the other
  targets stay, so searches finished in different sessions add up
  without keeping every run folder.
  """
  shipped_protocol = shipped_envelope.protocol()
  rows, runs = [], {}
  for run_dir in run_dirs:
    run_dir = pathlib.Path(run_dir)
    result = fileio.read_json(run_dir / 'result.json')
    used = replicates.Replicates(**result['report_replicates'])
    if used != shipped_protocol['replicates']:
      raise ValueError(f'{run_dir}: reported on {used}, the shipped '
                       f"envelope on {shipped_protocol['replicates']}.")
    table = tables.read_table(run_dir / 'report_rows.csv')
    rows.append(table)
    sessions = search.read_run_log(str(run_dir))
    runs[f"{result['config']['target_velocity']:.2f}"] = {
        'spec': result['spec'], 'search': result['search'],
        'feasible_in_search': result['feasible_in_search'],
        'confirmation': result.get('confirmation'),
        'report': result['report'],
        'config': result['config'], 'sessions': sessions,
        'wall_s': sum(s['wall_s'] for s in sessions)}
  folder = pathlib.Path(folder)
  if (folder / WAVE_RUNS).is_file() and (folder / WAVE_ROWS).is_file():
    kept = {target: run for target, run in
            fileio.read_json(folder / WAVE_RUNS)['runs'].items()
            if target not in runs}
    old_rows = tables.read_table(folder / WAVE_ROWS)
    rows.insert(0, old_rows[[f'{v:.2f}' in kept for v in
                             old_rows['target_velocity_mps']]])
    runs = dict(sorted({**kept, **runs}.items()))
  tables.write_table(pd.concat(rows, ignore_index=True), folder / WAVE_ROWS)
  # Shipped from the machine that ran them: its versions are theirs.
  fileio.write_json(folder / WAVE_RUNS, {'runs': runs,
                                         'versions': versions.environment()})
  return [WAVE_ROWS, WAVE_RUNS]


def wave_controller(run_dirs: Sequence[str | pathlib.Path]) -> Controller:
  """The CMA-ES gait of finished wave-search runs (one per target), from
  their report rows."""
  rows = []
  for run_dir in run_dirs:
    path = pathlib.Path(run_dir) / 'report_rows.csv'
    if not path.is_file():
      raise FileNotFoundError(f'{run_dir} holds no finished wave search '
                              '(report_rows.csv is missing): run or resume '
                              'it with `snake-suite wave-search`.')
    rows.append(tables.read_table(path))
  return Controller('wave', 'wave', pd.concat(rows, ignore_index=True))


def load_controllers(wave_runs: Sequence[str] = (),
                     rows: Sequence[tuple[str, str, str]] = ()
                     ) -> tuple[list[Controller], list[str]]:
  """The shipped controllers, with `wave_runs` (run folders) in place of
  the shipped CMA-ES rows and `rows` ((family, name, per-replicate CSV))
  added, or in place of the shipped controller of the same name.

  Returns:
    (controllers, the shipped files that are missing and not replaced).
  """
  controllers, missing = shipped_controllers()
  extra = [Controller(name, family, tables.read_table(path))
           for family, name, path in rows]
  if wave_runs:
    extra.append(wave_controller(wave_runs))
    missing = [m for m in missing if m != WAVE_ROWS]
  replaced = {c.name for c in extra}
  kept = [c for c in controllers if c.name not in replaced]
  missing = [m for m in missing
             if not any(m == PPO_ROWS.get(c.family, {}).get(c.name)
                        for c in extra)]
  order = list(FAMILIES)
  return (sorted(kept + extra, key=lambda c: order.index(c.family)),
          missing)


def write_report(out_dir, controllers: Sequence[Controller],
                 envelope_rows: pd.DataFrame | None = None,
                 floor: Callable[[np.ndarray], np.ndarray] | None = None,
                 targets: Sequence[float] = TARGETS
                 ) -> tuple[pd.DataFrame, pd.DataFrame]:
  """Writes `TABLE`, frontier_best.csv, frontier_goals.csv (the shipped
  learned controllers against the goals, `shipped_goals`), frontier.md and
  the figure (frontier.png, .svg) into `out_dir`; returns (table,
  winners)."""
  if envelope_rows is None:
    envelope_rows = shipped_envelope.envelope_rows('true')
  table = frontier_table(controllers, envelope_rows,
                         floor or shipped_floor(), targets)
  winners = best(table, controllers)
  out = pathlib.Path(out_dir)
  out.mkdir(parents=True, exist_ok=True)
  tables.write_table(table, out / TABLE)
  tables.write_table(winners, out / 'frontier_best.csv')
  text = (format_summary(table, winners) + '\n\n' +
          format_table(table, winners))
  learned = shipped_goals()
  if len(learned):
    tables.write_table(learned, out / 'frontier_goals.csv')
    text += '\n\n' + format_goals(learned)
  fileio.write_text(out / 'frontier.md', text + '\n')
  figures.save_figure(figure(table), str(out / 'frontier'))
  return table, winners


# --- The goals, per learned controller ------------------------------

GOAL_RATIO = 0.65  # P / P_envelope at 0.15 m/s, on both scales.
# Shipped replicated comparisons (46 targets, both scales) per family.
COMPARISONS = {'ppo': ('replicated_comparison.csv',
                       'replicated_ten_targets_comparison.csv'),
               'lagrangian': ('replicated_lagrangian_comparison.csv',
                              'replicated_lagrangian_tol008_comparison.csv')}


def goals(comparison: pd.DataFrame, name: str,
          velocity: float = replicated.HEADLINE_VELOCITY) -> dict:
  """One learned controller against the goals, from its 46-target
  comparison in both scales (`replicated.compare` rows of both).

  The ratio P / P_envelope = 1 - saving, at the target where the
  controller runs nearest `velocity` in each scale (the headline's rule);
  'below' counts the targets whose difference interval lies below 0;
  tracking is decided on the true scale (the one it was trained on).
  """
  row = {'controller': name}
  met = True
  for scale in replicated.SCALES:
    table = comparison[comparison['scale'] == scale]
    at = replicated.nearest_target(table, velocity)
    ratio = 1.0 - at['saving_pct'] / 100.0
    high = 1.0 - at['saving_pct_ci_low'] / 100.0
    row[f'ratio_{scale}'] = ratio
    row[f'ratio_{scale}_ci_low'] = 1.0 - at['saving_pct_ci_high'] / 100.0
    row[f'ratio_{scale}_ci_high'] = high
    counts = table['verdict'].value_counts()
    row[f'below_{scale}'] = int(counts.get(intervals.HOLDS, 0))
    row[f'above_{scale}'] = int(counts.get(intervals.FAILS, 0))
    row[f'undecided_{scale}'] = int(counts.get(intervals.UNDECIDED, 0))
    row['targets'] = len(table)
    met &= bool(np.isfinite(high) and high <= GOAL_RATIO)
    met &= row[f'below_{scale}'] == len(table)
  tracking = replicated.tracking(comparison[comparison['scale'] == 'true'])
  row['tracks'] = tracking['holds']
  row['worst_tracking_error'] = float(comparison.loc[
      comparison['scale'] == 'true', 'tracking_error'].max())
  row['meets_goals'] = met and tracking['holds'] == row['targets']
  return row


def shipped_goals() -> pd.DataFrame:
  """`goals` of every shipped learned controller (paper's reward seeds,
  PPO-Lagrangian seeds where shipped)."""
  rows = []
  for family, files in COMPARISONS.items():
    for file in files:
      resource = tables.shipped(file)
      if not resource.is_file():
        continue
      with resource.open('r', encoding='utf-8') as f:
        table = tables.read_table(f)
      for name, comparison in table.groupby('policy', sort=True):
        rows.append({'family': family, **goals(comparison, name)})
  return pd.DataFrame(rows)


def format_goals(table: pd.DataFrame) -> str:
  """Markdown: each learned controller against the goals."""
  lines = ['| controller | P / P_envelope at 0.15 m/s, true | paper scale | '
           'below / above / undecided (true; paper) | tracks within '
           '0.01 m/s | all goals |', '|---|---|---|---|---|---|']
  for _, r in table.iterrows():
    ratios = [f"{r[f'ratio_{s}']:.3f} [{r[f'ratio_{s}_ci_low']:.3f}, "
              f"{r[f'ratio_{s}_ci_high']:.3f}]" for s in replicated.SCALES]
    counts = '; '.join(f"{r[f'below_{s}']}/{r[f'above_{s}']}/"
                       f"{r[f'undecided_{s}']}" for s in replicated.SCALES)
    lines.append(f"| {r['controller']} | {ratios[0]} | {ratios[1]} | "
                 f"{counts} | {r['tracks']} of {r['targets']} (worst "
                 f"{r['worst_tracking_error']:.4f} m/s) | "
                 f"{'met' if r['meets_goals'] else 'not met'} |")
  return '\n'.join(lines)


_MARKS = {intervals.HOLDS: '', intervals.UNDECIDED: ' ?',
          intervals.FAILS: ' ✗'}


def format_summary(table: pd.DataFrame, winners: pd.DataFrame) -> str:
  """Markdown, one row per target: P / P_floor of every controller (its
  95 % interval in `format_table`), marked ' ?' where its tracking is
  undecided and ' ✗' where it misses the tolerance, and the best."""
  order = list(FAMILIES)
  families = dict(zip(table['controller'], table['family']))
  names = sorted(dict.fromkeys(table['controller']),
                 key=lambda n: order.index(families[n]))  # stable.
  lines = ['| v_t (m/s) | P_floor (W) | ' + ' | '.join(names) + ' | best |',
           '|---' * (len(names) + 3) + '|']
  by = table.set_index(['target_velocity_mps', 'controller'])
  for _, w in winners.iterrows():
    target = w['target_velocity_mps']
    cells = []
    for name in names:
      if (target, name) not in by.index:
        cells.append('—')
        continue
      r = by.loc[(target, name)]
      cells.append(f"{r['p_over_floor']:.2f}{_MARKS[r['tracking']]}")
    floor = by.loc[(target, 'envelope'), 'floor_at_target_w']
    decided = '' if w['decided'] else f" (not excluded: {w['not_excluded']})"
    lines.append(f'| {target:.2f} | {floor:.2f} | ' + ' | '.join(cells) +
                 f" | {w['best']}, {w['power']:.2f} W{decided} |")
  return '\n'.join(lines)
