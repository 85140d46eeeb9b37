"""The comparison and the claims on replicates, each with its interval.

A figure here is a mean over the protocol's K replicate episodes
(`protocol.replicates`) with a 95 % bootstrap interval
(`protocol.intervals`), and a claim is decided by its interval: "PPO uses
less power than the envelope at v_t" holds where the interval of the
difference P_PPO - P_envelope(v_PPO) lies below 0, fails where it lies
above, and is undecided where it contains 0.

The envelope's power at the policy's velocity is interpolated through the
envelope gaits' replicate means; the bootstrap resamples the replicate
seeds of the policy and of every envelope gait together (replicate r with
replicate r), so the interval carries the spread of both.

Every figure names its velocity scale: 'true' is the centre of mass's
progress (the suite's task), 'paper' the authors' reading (the scale of
every velocity in the paper; `snake_suite.tasks.snake`).
"""

from __future__ import annotations

import contextlib
import importlib.util
import json
import os
import pathlib
import shutil
import time
import warnings
from typing import Mapping, Sequence

import numpy as np
import pandas as pd

from snake_suite import suite
from snake_suite.agents import controllers, gait_engine, robust_envelope
from snake_suite.experiments import parallel, ppo_report
from snake_suite.protocol import (
  envelope,
  evaluation,
  intervals,
  replicates,
  tables,
)
from snake_suite.utils import fileio, locks, versions

__all__ = ['SCALES', 'evaluate_policy', 'envelope_arrays', 'envelope_at',
           'compare', 'tracking', 'nearest_target', 'claims',
    'HEADLINE_VELOCITY', 'TRACKING_TOLERANCE', 'seed_spread',
    'format_comparison', 'format_claims']

HEADLINE_VELOCITY = 0.15  # m/s, the paper's savings example.
TRACKING_TOLERANCE = 0.01  # m/s
# Scale name -> the velocity reading it is measured in.
SCALES = {'true': 'com_progress', 'paper': 'authors'}


def trained_scale(policy) -> str | None:
  """The scale `policy` was trained to track v_t in ('true' or 'paper'):
  the scale of the reading its training reward used
  (`VelocityConfig.reward_velocity`); None where it has no training config
  (a gait, a user's policy) or its reading is on neither scale."""
  config = getattr(policy, 'config', None)
  if config is None:
    return None
  kwargs = (config.get('task_kwargs') if isinstance(config, Mapping)
            else getattr(config, 'task_kwargs', None)) or {}
  by_reading = {reading: scale for scale, reading in SCALES.items()}
  return by_reading.get(kwargs.get('reward_velocity', SCALES['true']))


def _evaluate_one(policy, target: float, steps: int, skip: int, seed: int,
                  replicate: int, name: str, task: suite.TaskSpec) -> dict:
  row, _ = ppo_report.episode_row(policy, target, steps, skip, seed, name,
                                  task, False)
  row['replicate'] = replicate
  return row


def evaluate_policy(policy, name: str,
                    targets: Sequence[float] = ppo_report.TARGET_VELOCITIES,
                    report: replicates.Replicates = replicates.REPORT,
                    steps: int = evaluation.EPISODE_STEPS,
                    skip: int = evaluation.SKIP_STEPS,
                    workers: int = ppo_report.DEFAULT_WORKERS,
                    task: suite.TaskSpec | None = None,
                    progress: bool = False) -> pd.DataFrame:
  """A controller at every target on every replicate, one row each.

  The K x targets episodes are independent and share `workers` processes;
  the rows come back target by target, in seed order, whatever `workers`.
  """
  if not isinstance(workers, int) or workers < 1:
    raise ValueError(f'workers must be an integer >= 1, got {workers!r}.')
  task = task or suite.TaskSpec()
  spec = suite.TaskSpec(task.domain, task.task,
                        report.task_kwargs(task.task_kwargs))
  jobs = [(policy, float(t), steps, skip, seed, r, name, spec)
          for t in targets for r, seed in enumerate(report.seeds)]
  rows = parallel.run_jobs(_evaluate_one, jobs, workers, 'evaluation',
                           'episode', progress)
  return tables.results_table(rows, leading=('replicate',))


def _by_replicate(rows: pd.DataFrame, column: str) -> np.ndarray:
  """`column` of rows as a (replicates,) array in replicate order."""
  return rows.sort_values('replicate')[column].to_numpy(np.float64)


def envelope_arrays(envelope_rows: pd.DataFrame, column: str
                     ) -> tuple[np.ndarray, np.ndarray]:
  """(velocity, power), each (replicates, gaits), of the envelope's rows."""
  keys = [c for c in ('omega', 'y', 'amplitude_deg', 'lambda_deg')
          if c in envelope_rows]
  if not len(envelope_rows):
    return np.empty((0, 0)), np.empty((0, 0))
  wide_v = envelope_rows.pivot_table(index='replicate', columns=keys,
                                     values=column, aggfunc='first')
  wide_p = envelope_rows.pivot_table(index='replicate', columns=keys,
                                     values='power_w', aggfunc='first')
  return wide_v.to_numpy(np.float64), wide_p.to_numpy(np.float64)


def envelope_at(velocity, v, p) -> np.ndarray:
  """The envelope curve through gait means at `velocity`, row by row.

  Args:
    velocity: Query velocities, shape (...).
    v, p: The gaits' mean velocities and powers, shape (..., gaits); NaN
      gaits are left out.

  Returns:
    Linear interpolation between the gaits bracketing each query (sorted
    by velocity), shape (...); NaN outside a row's range (never
    extrapolated) or where the row has no gait.
  """
  velocity = np.asarray(velocity, dtype=np.float64)
  v, p = np.asarray(v, dtype=np.float64), np.asarray(p, dtype=np.float64)
  if v.shape[-1] == 0:
    return np.full(velocity.shape, np.nan)
  v = np.where(np.isfinite(p), v, np.nan)
  order = np.argsort(v, axis=-1, kind='stable')  # NaN sort last.
  xs = np.take_along_axis(v, order, -1)
  fs = np.take_along_axis(p, order, -1)
  valid = np.isfinite(xs).sum(-1)
  below = (xs <= velocity[..., None]).sum(-1)  # NaN compares False.
  last = np.maximum(valid - 1, 0)
  lo = np.clip(below - 1, 0, None)
  hi = np.minimum(below, last)
  x0 = np.take_along_axis(xs, lo[..., None], -1)[..., 0]
  x1 = np.take_along_axis(xs, hi[..., None], -1)[..., 0]
  f0 = np.take_along_axis(fs, lo[..., None], -1)[..., 0]
  f1 = np.take_along_axis(fs, hi[..., None], -1)[..., 0]
  with np.errstate(invalid='ignore', divide='ignore'):
    t = np.where(x1 > x0, (velocity - x0) / (x1 - x0), 0.0)
  top = np.take_along_axis(xs, last[..., None], -1)[..., 0]
  inside = (valid > 0) & (below >= 1) & (velocity <= top)
  return np.where(inside, f0 + t * (f1 - f0), np.nan)


def compare(policy_rows: pd.DataFrame, envelope_rows: pd.DataFrame,
            scale: str = 'true') -> pd.DataFrame:
  """Per target: the policy against the envelope, with intervals.

  Args:
    policy_rows: `evaluate_policy` rows (K per target).
    envelope_rows: The envelope gaits' report rows, K per gait, on the same
      replicate seeds (`robust_envelope.select(...).report_rows`).
    scale: 'true' or 'paper' (`SCALES`): the reading both velocities are
      taken in.

  Returns:
    One row per target: the policy's velocity, its tracking error
    |mean v - v_t| and power, the envelope's power at the policy's
    velocity, the difference, the saving (1 - P / P_envelope, %), each as
    estimate with `_ci_low` and `_ci_high`, and the verdict on the
    difference ('holds': PPO below the envelope).
  """
  if scale not in SCALES:
    raise ValueError(f'scale must be one of {sorted(SCALES)}, got '
                     f'{scale!r}.')
  column = evaluation.reading_column(SCALES[scale])
  env_v, env_p = envelope_arrays(envelope_rows, column)
  out = []
  for target, rows in policy_rows.groupby('target_velocity_mps', sort=True):
    v = _by_replicate(rows, column)
    p = _by_replicate(rows, 'power_w')
    if not env_v.size:  # an empty envelope: nothing to compare with.
      env_v = env_p = np.empty((len(v), 0))
    if len(v) != len(env_v):
      raise ValueError(f'{len(v)} policy replicates at v_t = {target} but '
                       f'{len(env_v)} envelope replicates: they must share '
                       'the same replicate seeds.')

    # Vectorised over resamples: i has shape (..., replicates).
    def envelope(i):
      return envelope_at(np.nanmean(v[i], axis=-1),
                          np.nanmean(env_v[i], axis=-2),
                          np.nanmean(env_p[i], axis=-2))

    n = len(v)
    with np.errstate(invalid='ignore', divide='ignore'), \
        warnings.catch_warnings():
      warnings.simplefilter('ignore', RuntimeWarning)  # all-NaN means.
      figures = {
          'velocity': intervals.mean_interval(v),
          'tracking_error': intervals.bootstrap(
              lambda i: np.abs(np.nanmean(v[i], axis=-1) - target), n),
          'power': intervals.mean_interval(p),
          'envelope_power': intervals.bootstrap(envelope, n),
          'difference': intervals.bootstrap(
              lambda i: np.nanmean(p[i], axis=-1) - envelope(i), n),
          'saving_pct': intervals.bootstrap(
              lambda i: 100.0 * (1.0 - np.nanmean(p[i], axis=-1) /
                                 envelope(i)), n),
      }
    row = {'scale': scale, 'target_velocity_mps': float(target),
           'replicates': n}
    for name, interval in figures.items():
      row[name] = interval.estimate
      row[f'{name}_ci_low'] = interval.low
      row[f'{name}_ci_high'] = interval.high
    row['verdict'] = intervals.verdict(figures['difference'])
    out.append(row)
  return pd.DataFrame(out)


def tracking(comparison: pd.DataFrame,
             tolerance: float = TRACKING_TOLERANCE) -> dict[str, int]:
  """How many targets track within `tolerance`: holds where the interval of
  |mean v - v_t| lies below it, fails where it lies above."""
  low, high = (comparison['tracking_error_ci_low'],
               comparison['tracking_error_ci_high'])
  holds = int((high <= tolerance).sum())
  fails = int((low > tolerance).sum())
  return {'holds': holds, 'fails': fails,
          'undecided': int(len(comparison) - holds - fails)}


def nearest_target(comparison: pd.DataFrame, velocity: float) -> pd.Series:
  """The target where the policy's mean velocity, in the table's scale,
  is nearest `velocity`: on the paper's scale a policy trained on true
  velocity runs at 0.15 m/s of the authors' reading at another v_t."""
  return comparison.loc[(comparison['velocity'] - velocity).abs().idxmin()]


def claims(comparisons: Mapping[str, pd.DataFrame],
           tracked_scale: str = 'true') -> pd.DataFrame:
  """The paper's quantitative claims, decided on their intervals.

  Args:
    comparisons: Scale name -> `compare` table of the shipped policy.
    tracked_scale: The scale the policy was trained to track v_t in; the
      tracking claim is decided there only (a policy tracking true
      velocity is off target in the authors' reading by construction).

  Returns:
    One row per claim and scale: the claim, the paper's figure, ours with
    its interval, and how many targets hold, fail or are undecided.
  """
  rows = []
  for scale, table in comparisons.items():
    counts = table['verdict'].value_counts()
    rows.append({
        'claim': 'PPO uses less power than the best gait at v_t',
        'scale': scale, 'paper': 'every target but one near 0.02 m/s',
        'ours': (f"below at {counts.get(intervals.HOLDS, 0)} of "
                 f"{len(table)} targets"),
        'holds': int(counts.get(intervals.HOLDS, 0)),
        'fails': int(counts.get(intervals.FAILS, 0)),
        'undecided': int(counts.get(intervals.UNDECIDED, 0))})
    at = nearest_target(table, HEADLINE_VELOCITY)
    saving = intervals.Interval(at['saving_pct'], at['saving_pct_ci_low'],
                                at['saving_pct_ci_high'], at['replicates'])
    rows.append({
        'claim': f'PPO saves 35-65 % at {HEADLINE_VELOCITY} m/s',
        'scale': scale, 'paper': '35-65 %',
        'ours': saving.format(1, '%'),
        'holds': int(np.isfinite(saving.low) and saving.low >= 35.0),
        'fails': int(np.isfinite(saving.high) and saving.high < 35.0),
        'undecided': int(not (np.isfinite(saving.low) and (
            saving.low >= 35.0 or saving.high < 35.0)))})
    if scale != tracked_scale:
      continue
    counts = tracking(table)
    worst = table.loc[table['tracking_error'].idxmax()]
    rows.append({
        'claim': f'PPO tracks v_t within {TRACKING_TOLERANCE} m/s',
        'scale': scale, 'paper': '(Figure 3: on target)',
        'ours': (f"worst error {worst['tracking_error']:.4f} "
                 f"[{worst['tracking_error_ci_low']:.4f}, "
                 f"{worst['tracking_error_ci_high']:.4f}] m/s at "
                 f"{worst['target_velocity_mps']:g} m/s"),
        **counts})
  return pd.DataFrame(rows)


def seed_spread(comparisons: Mapping[str, pd.DataFrame],
                velocity: float = HEADLINE_VELOCITY) -> pd.DataFrame:
  """The saving at `velocity` per training seed, with its episode interval,
  and the spread across seeds (rows 'mean' and 'range' at the end)."""
  rows = []
  for name, table in comparisons.items():
    at = nearest_target(table, velocity)
    rows.append({'policy': name, 'saving_pct': at['saving_pct'],
                 'saving_pct_ci_low': at['saving_pct_ci_low'],
                 'saving_pct_ci_high': at['saving_pct_ci_high'],
                 'targets_below_envelope': int(
                     (table['verdict'] == intervals.HOLDS).sum())})
  table = pd.DataFrame(rows)
  if len(table) > 1:
    values = table['saving_pct'].to_numpy(float)
    table = pd.concat([table, pd.DataFrame([
        {'policy': 'across seeds: mean', 'saving_pct': float(values.mean())},
        {'policy': 'across seeds: sd', 'saving_pct': float(values.std(ddof=1))},
        {'policy': 'across seeds: min', 'saving_pct': float(values.min())},
        {'policy': 'across seeds: max', 'saving_pct': float(values.max())},
    ])], ignore_index=True)
  return table


def scale_mapping(sources: Mapping[str, pd.DataFrame]) -> pd.DataFrame:
  """The paper's scale against true velocity, as measured: per source
  (a policy's targets, the envelope's gaits), the ratio of each point's
  mean velocity in the authors' reading to its mean true velocity, and
  that ratio's median, quartiles and range over the points."""
  rows = []
  for name, table in sources.items():
    keys = [c for c in ('target_velocity_mps', 'omega', 'y', 'amplitude_deg',
                        'lambda_deg') if c in table]
    means = table.groupby(keys)[['velocity_mps',
                                 'authors_velocity_mps']].mean()
    means = means[means['velocity_mps'] > 0]
    ratio = (means['authors_velocity_mps'] / means['velocity_mps']).to_numpy()
    if not len(ratio):
      continue
    q1, median, q3 = np.percentile(ratio, [25, 50, 75])
    rows.append({'source': name, 'points': len(ratio), 'median': median,
                 'q1': q1, 'q3': q3, 'min': float(ratio.min()),
                 'max': float(ratio.max())})
  return pd.DataFrame(rows)


def _ci(row, name: str, digits: int) -> str:
  return intervals.Interval(row[name], row[f'{name}_ci_low'],
                            row[f'{name}_ci_high'],
                            int(row.get('replicates', 0))).format(digits)


def format_comparison(comparison: pd.DataFrame) -> str:
  """A comparison table as Markdown, every figure with its interval."""
  lines = ['| v_t (m/s) | PPO v (m/s) | PPO P (W) | best gait P (W) | '
           'saving (%) | verdict |', '|---|---|---|---|---|---|']
  for _, r in comparison.iterrows():
    lines.append(f"| {r['target_velocity_mps']:.3f} | {_ci(r, 'velocity', 4)}"
                 f" | {_ci(r, 'power', 2)} | {_ci(r, 'envelope_power', 2)} | "
                 f"{_ci(r, 'saving_pct', 1)} | {r['verdict']} |")
  return '\n'.join(lines)


def format_claims(table: pd.DataFrame) -> str:
  """The claims table as Markdown."""
  lines = ['| claim | scale | paper | ours (95 % CI) | holds / fails / '
           'undecided |', '|---|---|---|---|---|']
  for _, r in table.iterrows():
    lines.append(f"| {r['claim']} | {r['scale']} | {r['paper']} | "
                 f"{r['ours']} | {r['holds']} / {r['fails']} / "
                 f"{r['undecided']} |")
  return '\n'.join(lines)


# --- The experiment: envelope, policies, comparisons, claims ----------------

POLICY_FOLDER = 'policies'
ENVELOPE_FOLDER = 'envelope'
SUMMARY = 'summary.json'


def _safe_name(name: str) -> str:
  return ''.join(c if c.isalnum() or c in '-_.' else '_' for c in name)


def run_experiment(out, policies: Mapping[str, str],
                   variants: Mapping[str, str] | None = None,
                   table: pd.DataFrame | None = None,
                   report: replicates.Replicates = replicates.REPORT,
                   selection: replicates.Replicates | None = None,
                   targets: Sequence[float] = ppo_report.TARGET_VELOCITIES,
                   bins=None, top: int | None = None,
                   steps: int = evaluation.EPISODE_STEPS,
                   skip: int = evaluation.SKIP_STEPS,
                   workers: int = ppo_report.DEFAULT_WORKERS,
                   progress: bool = True) -> dict:
  """The replicated comparison of `policies` with the gait envelope.

  Every stage writes its rows into `out` atomically and a rerun reuses
  them, so a killed run resumes (one process per folder):

    envelope/            the envelope's candidates on the selection seeds
                         and the chosen gaits on the report seeds, in both
                         scales (`robust_envelope.select`);
    policies/NAME.csv    each policy at every target on every replicate;
    comparison.csv       per policy, scale and target: figures with CIs;
    claims.csv, seeds.csv, summary.json, report.md.

  Args:
    out: The run folder.
    policies: Display name -> controller spec; the first is the shipped
      policy the claims are stated for, the rest are other training seeds
      of its configuration (their spread is reported in seeds.csv).
    variants: Other configurations, compared the same way but not counted
      as seeds.
    table: The single-episode search tables (default: the shipped grid and
      BO tables).
    report, selection: Replicates (selection defaults to the envelope's).
    targets, bins, top, steps, skip, workers: The protocol and its sizes.

  Returns:
    The summary (also written to summary.json).
  """
  if not policies:
    raise ValueError('policies must name at least one controller.')
  variants = dict(variants or {})
  made = {name: controllers.resolve(spec).make()
          for name, spec in {**policies, **variants}.items()}
  # The claims are stated for true velocity: a policy trained on the
  # authors' reading belongs in `shipped_envelope.run(tracked_scale='paper')`.
  for name, policy in made.items():
    scale = trained_scale(policy)
    if scale not in (None, 'true'):
      raise ValueError(
          f'{name} was trained to track v_t on the {scale} scale; this run '
          'states its claims for true velocity: compare it against the '
          'shipped envelope (replicates --against-shipped) instead.')
  out = pathlib.Path(out)
  if table is None:
    table = pd.concat([tables.load_baseline_table('grid'),
                       tables.load_baseline_table('bayesopt')],
                      ignore_index=True)
  selection = selection or robust_envelope.SELECTION
  bins = envelope.DEFAULT_BINS if bins is None else bins
  top = robust_envelope.TOP_CANDIDATES if top is None else top
  envelopes = {}
  for scale, reading in SCALES.items():
    with _timed(out, f'envelope ({scale} scale)'):
      envelopes[scale] = robust_envelope.select(
          table, bins, top, selection, report, reading, steps, skip,
          out_dir=out / ENVELOPE_FOLDER, progress=progress)
  comparisons: dict[str, dict[str, pd.DataFrame]] = {}
  rows_of: dict[str, pd.DataFrame] = {}
  if set(variants) & set(policies):
    raise ValueError(f'names {sorted(set(variants) & set(policies))} are '
                     'both a policy and a variant.')
  with locks.folder_lock(out / POLICY_FOLDER):
    for name, policy in made.items():
      path = out / POLICY_FOLDER / f'{_safe_name(name)}.csv'
      if path.exists():
        rows = tables.read_table(path, tables.RESULTS_REQUIRED,
                                 kind='policy replicate table')
      else:
        with _timed(out, f'policy {name}'):
          rows = evaluate_policy(policy, name, targets, report, steps, skip,
                                 workers, progress=progress)
          tables.write_table(rows, path)
      rows_of[name] = rows
      comparisons[name] = {scale: compare(rows, envelopes[scale].report_rows,
                                          scale) for scale in SCALES}
  comparison = pd.concat(
      [t.assign(policy=name) for name, by_scale in comparisons.items()
       for t in by_scale.values()], ignore_index=True)
  tables.write_table(comparison, out / 'comparison.csv')
  shipped = next(iter(policies))
  claim_table = claims(comparisons[shipped])
  tables.write_table(claim_table, out / 'claims.csv')
  spreads = pd.concat([seed_spread({n: comparisons[n][scale]
                                    for n in policies}).assign(scale=scale)
                       for scale in SCALES], ignore_index=True)
  tables.write_table(spreads, out / 'seeds.csv')
  for scale, found in envelopes.items():
    tables.write_table(found.summary, out / f'envelope_{scale}.csv')
  mapping = scale_mapping({
      **{f'policy {name}': rows_of[name] for name in rows_of},
      'envelope gaits (true scale)': envelopes['true'].report_rows})
  tables.write_table(mapping, out / 'scale_mapping.csv')
  summary = {
      'policies': dict(policies), 'variants': variants,
      'shipped_policy': shipped,
      'replicates': report.as_dict(), 'selection': selection.as_dict(),
      'top_candidates': int(top), 'bins': bins if np.ndim(bins) == 0 else
      list(map(float, bins)), 'steps': steps, 'skip': skip,
      'targets': [float(t) for t in targets],
      'versions': versions.environment(),
      'claims': claim_table.to_dict('records'),
      'scale_mapping': mapping.to_dict('records'),
      'timings': _timings(out),
  }
  fileio.write_text(out / SUMMARY, json.dumps(
      summary, indent=2, default=float) + '\n')
  fileio.write_text(out / 'report.md', _markdown(
      summary, comparisons, claim_table, spreads, envelopes))
  return summary


TIMINGS = 'timings.json'


@contextlib.contextmanager
def _timed(out, stage: str):
  """Adds this invocation's wall time of `stage` (and the load) to
  OUT/timings.json: a resumed run's stages sum over its invocations."""
  started = time.perf_counter()
  yield
  path = pathlib.Path(out) / TIMINGS
  found = _timings(out)
  found.setdefault(stage, []).append({
      'wall_s': time.perf_counter() - started,
      'load_average_at_end': list(os.getloadavg())})
  fileio.write_text(path, json.dumps(found, indent=2) + '\n')


def _timings(out) -> dict:
  path = pathlib.Path(out) / TIMINGS
  return json.loads(path.read_text()) if path.exists() else {}


def _markdown(summary, comparisons, claim_table, spreads, envelopes) -> str:
  """report.md of a replicated run."""
  shipped = summary['shipped_policy']
  r = summary['replicates']
  parts = [
      '# Replicated comparison (95 % bootstrap intervals)', '',
      f"Every figure is a mean over {r['k']} episodes (seeds "
      f"{r['first_seed']}..{r['first_seed'] + r['k'] - 1}, initial joint "
      f"angles ~ N(0, ({r['joint_noise_rad']:g} rad)^2)), "
      f"{summary['steps']} steps, the first {summary['skip']} discarded. "
      'The envelope was chosen on other seeds '
      f"({summary['selection']['first_seed']}..) among the "
      f"{summary['top_candidates']} least-power sets per velocity bin of "
      'the single-episode grid and BO tables.', '',
      f"Versions: {summary['versions']}", '',
      '## Claims', '', format_claims(claim_table), '',
      '## Training seeds: saving at 0.15 m/s', '',
      spreads.to_markdown(index=False, floatfmt='.2f')
      if _has_tabulate() else spreads.to_string(index=False), '']
  parts += ["## The paper's scale against true velocity", '',
            'Mean velocity in the authors\' reading over mean true velocity, '
            'per point:', '', '| source | points | median | IQR | range |',
            '|---|---|---|---|---|']
  for m in summary['scale_mapping']:
    parts.append(f"| {m['source']} | {m['points']} | {m['median']:.3f} | "
                 f"{m['q1']:.3f}-{m['q3']:.3f} | {m['min']:.3f}-"
                 f"{m['max']:.3f} |")
  parts.append('')
  for scale in SCALES:
    parts += [f'## {shipped} against the envelope, {scale} scale', '',
              format_comparison(comparisons[shipped][scale]), '']
  return '\n'.join(parts)


def _has_tabulate() -> bool:
  return importlib.util.find_spec('tabulate') is not None


# --- Shipped results and `reproduce`'s check of them -------------------------

SHIPPED_SUMMARY = 'replicated_summary.json'
SHIPPED_SELECTION = 'replicated_selection.csv.gz'
_SHIPPED_TABLES = {  # run folder file -> shipped file (package pretrained/).
    'comparison.csv': 'replicated_comparison.csv',
    'claims.csv': 'replicated_claims.csv',
    'seeds.csv': 'replicated_seeds.csv',
    'envelope_true.csv': 'replicated_envelope_true.csv',
    'envelope_paper.csv': 'replicated_envelope_paper.csv',
    'scale_mapping.csv': 'replicated_scale_mapping.csv',
}
# The figures of a comparison row `check_shipped` compares.
CHECKED = ('velocity', 'tracking_error', 'power', 'envelope_power',
           'difference', 'saving_pct')
REPRODUCED, WITHIN_CI, DIFFERS = 'reproduced', 'reproduced within CI', (
    'differs')


def ship(run_dir, folder) -> list[str]:
  """Copies a finished run's results into `folder` (the package's
  `pretrained/`) under the names `check_shipped` reads.

  The envelope's report rows and each policy's rows go along, so that the
  intervals can be recomputed from the shipped files alone.
  """
  run_dir, folder = pathlib.Path(run_dir), pathlib.Path(folder)
  summary = json.loads((run_dir / SUMMARY).read_text())
  written = []
  for source, target in _SHIPPED_TABLES.items():
    shutil.copyfile(run_dir / source, folder / target)
    written.append(target)
  for scale, reading in SCALES.items():
    rows = _report_rows(run_dir, reading)
    name = f'replicated_envelope_rows_{scale}.csv.gz'
    tables.write_table(rows, folder / name)
    written.append(name)
  # The candidates' selection episodes: what the envelope was chosen on,
  # and where `experiments.robustness` picks its gaits.
  selection = _replicate_rows(run_dir / ENVELOPE_FOLDER / 'selection')
  if len(selection):
    tables.write_table(selection, folder / SHIPPED_SELECTION)
    written.append(SHIPPED_SELECTION)
  for name in (*summary['policies'], *summary.get('variants', {})):
    target = f'replicated_policy_{_safe_name(name)}.csv'
    shutil.copyfile(run_dir / POLICY_FOLDER / f'{_safe_name(name)}.csv',
                    folder / target)
    written.append(target)
  (folder / SHIPPED_SUMMARY).write_text(json.dumps(summary, indent=2) + '\n')
  return [SHIPPED_SUMMARY, *written]


def _replicate_rows(folder: pathlib.Path) -> pd.DataFrame:
  """The per-seed tables of an envelope folder, in seed order, as one."""
  files = sorted(folder.glob('replicate_seed*.csv.gz'), key=lambda p: int(
      p.name[len('replicate_seed'):].split('.')[0]))
  if not files:  # an empty envelope simulates nothing.
    return pd.DataFrame(columns=['replicate', *evaluation.RESULT_COLUMNS])
  return pd.concat([tables.read_table(p) for p in files],
                   ignore_index=True)


def _report_rows(run_dir, reading: str) -> pd.DataFrame:
  return _replicate_rows(
      pathlib.Path(run_dir) / ENVELOPE_FOLDER / f'report_{reading}')


def shipped_summary() -> dict | None:
  """The shipped replicated run's summary, None if the package lacks it."""
  try:
    return json.loads(tables.shipped(SHIPPED_SUMMARY).read_text())
  except FileNotFoundError:
    return None


def check_shipped(workers: int = ppo_report.DEFAULT_WORKERS,
                  progress: bool = True) -> tuple[pd.DataFrame, dict]:
  """Re-simulates the shipped replicated comparison and checks each figure.

  The shipped policy's K episodes at every target and the envelope gaits'
  K episodes are simulated afresh (the envelope's selection is not: it
  only chose which gaits these are), then compared, figure by figure,
  with the shipped comparison: under the versions the run recorded
  (`requirements/lock.txt`) a figure must be bit-exact ('reproduced');
  under others, or where the run recorded none ('versions unknown'), it
  must lie within the shipped 95 % interval ('reproduced within CI').

  Returns:
    (one row per checked figure: scale, target, figure, shipped, fresh,
    status; a dict with the versions' verdict and the counts).
  """
  summary = shipped_summary()
  if summary is None:
    raise FileNotFoundError('the package ships no replicated run '
                            f'({SHIPPED_SUMMARY}).')
  verdict, changed = versions.compare(summary.get('versions'))
  report = replicates.Replicates(**summary['replicates'])
  steps, skip = summary['steps'], summary['skip']
  name = summary['shipped_policy']
  shipped = tables.read_shipped_table(
      _SHIPPED_TABLES['comparison.csv'], ('policy', 'scale', *CHECKED),
      kind='replicated comparison')
  shipped = shipped[shipped['policy'] == name]
  policy = controllers.resolve(summary['policies'][name]).make()
  rows = evaluate_policy(policy, name, summary['targets'], report, steps,
                         skip, workers, progress=progress)
  checks, fresh_comparisons = [], {}
  for scale in SCALES:
    # Read as is: an envelope may be empty (no gait moved forward in the
    # reading), which a results table's validation would refuse.
    gaits = tables.read_table(tables.shipped(
        f'replicated_envelope_{scale}.csv'))
    envelope_rows = gait_engine.evaluate_replicates(
        gaits[list(robust_envelope.PARAMETERS)], report, steps=steps,
        skip=skip, progress=progress)
    fresh = compare(rows, envelope_rows, scale)
    fresh_comparisons[scale] = fresh
    old = shipped[shipped['scale'] == scale].reset_index(drop=True)
    if not np.array_equal(old['target_velocity_mps'].to_numpy(float),
                          fresh['target_velocity_mps'].to_numpy(float)):
      raise ValueError(f'the shipped {scale}-scale comparison covers other '
                       'targets than its summary lists: the shipped files '
                       'do not belong together.')
    for (_, a), (_, b) in zip(old.iterrows(), fresh.iterrows()):
      for figure in CHECKED:
        checks.append({
            'scale': scale, 'target_velocity_mps': b['target_velocity_mps'],
            'figure': figure, 'shipped': a[figure], 'fresh': b[figure],
            'status': _status(verdict, a, b[figure], figure)})
  table = pd.DataFrame(checks)
  counts = table['status'].value_counts().to_dict()
  return table, {'versions': verdict, 'changed': changed,
                 'shipped_versions': summary.get('versions'),
                 'counts': counts, 'claims': claims(fresh_comparisons),
                 'comparisons': fresh_comparisons}


def _status(verdict: str, shipped: pd.Series, fresh: float,
            figure: str) -> str:
  value = shipped[figure]
  if verdict == versions.SAME:
    same = (fresh == value) or (np.isnan(fresh) and np.isnan(value))
    return REPRODUCED if same else DIFFERS
  low, high = shipped[f'{figure}_ci_low'], shipped[f'{figure}_ci_high']
  if np.isnan(value) and np.isnan(fresh):
    return WITHIN_CI
  return WITHIN_CI if low <= fresh <= high else DIFFERS
