"""The headline figures and claims under the running MuJoCo release.

Single episodes of this robot are chaotic, and a new simulator release is
one more perturbation: 12.5 % of a 72-set grid sample moved by more than
5 % between MuJoCo 4.0.1 and 4.1.0 (issue 19). The shipped figures were
computed under the lock (`requirements/lock.txt`). This study asks which of
them a user who installs another release would still see.

It re-runs, in the interpreter it is started from, the part of the shipped
replicated run (`experiments.replicated`) that the headline results rest on
(README, "Results"):

* the shipped PPO policy (the run's `shipped_policy`, `ppo:pretrained`) at
  the paper's five targets 0.05-0.25 m/s, K replicates each on the run's
  report seeds: 40 episodes at K = 8;
* every gait of the shipped envelope (chosen under the lock, on the
  selection seeds) on the same report seeds: 23 gaits x 8 = 184 episodes of
  the batched gait engine on the true scale. All of them, not just the
  gaits next to each target, because the chaotic gaits' replicates spread
  over up to 0.1 m/s, so any of them can enter the interpolation bracket of
  some bootstrap resample at any target;
* `replicated.compare` and `replicated.claims` on those episodes: the
  saving at 0.15 m/s with its interval, the per-target verdict (PPO below,
  above, or undecided against the envelope) and the interval of the
  tracking error |mean v - v_t|.

The envelope's selection is not redone: the study measures how the shipped
gaits and the shipped policy behave under another release, not which gaits
that release would pick.

Under the versions the shipped run recorded, every comparison row equals
the shipped one bit for bit (the check is part of the result); under
others each figure is compared with its shipped 95 % interval.

`write` stores one folder per release (`mujoco-<v>_dm-control-<v>`) under
an output folder, and `table_markdown` puts every release found there side
by side.
"""

from __future__ import annotations

import dataclasses
import math
import os
import pathlib
import time
import traceback
from typing import Sequence

import numpy as np
import pandas as pd

from snake_suite.agents import controllers, gait_engine, robust_envelope
from snake_suite.experiments import replicated
from snake_suite.protocol import evaluation, intervals, replicates, tables
from snake_suite.utils import fileio, versions

__all__ = ['PAPER_TARGETS', 'STUDY_SCALE', 'StudyResult', 'run_study',
    'failure_record', 'write', 'read_records', 'table_markdown',
    'EXACT', 'WITHIN_CI', 'OUTSIDE_CI', 'NOT_CHECKED', 'SUMMARY']

PAPER_TARGETS = (0.05, 0.10, 0.15, 0.20, 0.25)  # m/s, the paper's Table 2.
# The suite's task and the scale the policy tracks v_t in: the headline's.
STUDY_SCALE = 'true'
EXACT, WITHIN_CI, OUTSIDE_CI = ('bit-exact', 'within shipped CI',
                                'outside shipped CI')
NOT_CHECKED = 'not checked'
SUMMARY = 'summary.json'
SHIPPED_COMPARISON = 'replicated_comparison.csv'  # package pretrained/.
# The comparison's figures, each with _ci_low and _ci_high columns.
FIGURES = replicated.CHECKED


@dataclasses.dataclass(frozen=True)
class StudyResult:
  """One release's figures.

  Attributes:
    environment: `versions.environment()` of the interpreter that ran it.
    protocol: targets, replicates, steps and skip the episodes used.
    comparison: `replicated.compare` rows, one per target.
    claims: `replicated.claims` of that comparison.
    check: Per target and figure, the shipped and the fresh value and the
      status (EXACT, WITHIN_CI, OUTSIDE_CI, or NOT_CHECKED where the
      shipped run has no such row or used another protocol).
    rows_identical: Per target, whether the whole fresh comparison row
      (every figure, interval and verdict) equals the shipped one; None
      where not checked.
    episodes: Episodes simulated, {'policy': ..., 'envelope': ...}.
    timing: wall_s and the load average at start and end.
  """

  environment: dict
  protocol: dict
  comparison: pd.DataFrame
  claims: pd.DataFrame
  check: pd.DataFrame
  rows_identical: dict[float, bool | None]
  episodes: dict[str, int]
  timing: dict


def _check_targets(targets: Sequence[float]) -> tuple[float, ...]:
  values = tuple(float(t) for t in targets)
  if not values:
    raise ValueError('targets must name at least one target velocity.')
  for t in values:
    if not math.isfinite(t) or t <= 0:
      raise ValueError(f'targets must be finite and > 0 m/s, got {t!r}.')
  if len(set(values)) != len(values):
    raise ValueError(f'targets must not repeat, got {list(values)}.')
  return tuple(sorted(values))


def _shipped_protocol(summary: dict) -> dict:
  return {'replicates': summary['replicates'], 'steps': summary['steps'],
          'skip': summary['skip']}


def run_study(targets: Sequence[float] = PAPER_TARGETS,
              report: replicates.Replicates | None = None,
              steps: int | None = None, skip: int | None = None,
              workers: int = 2, progress: bool = False) -> StudyResult:
  """The shipped policy and envelope at `targets` under this interpreter.

  Args:
    targets: Target velocities, m/s (default: the paper's five).
    report: The replicates (default: the shipped run's report seeds).
    steps, skip: Episode length and discarded start (default: the shipped
      run's). Anything but the shipped protocol is not compared with the
      shipped figures (a small budget checks the command, not the physics).
    workers: Processes for the policy's episodes.
    progress: Progress bars.

  Raises:
    ValueError: Bad targets, steps, skip or workers (named).
    FileNotFoundError: The package ships no replicated run.
  """
  summary = replicated.shipped_summary()
  if summary is None:
    raise FileNotFoundError('the package ships no replicated run '
                            f'({replicated.SHIPPED_SUMMARY}).')
  targets = _check_targets(targets)
  report = report or replicates.Replicates(**summary['replicates'])
  steps = summary['steps'] if steps is None else steps
  skip = summary['skip'] if skip is None else skip
  evaluation.check_protocol(steps, skip)
  protocol = {'replicates': report.as_dict(), 'steps': int(steps),
              'skip': int(skip)}
  load_start = list(os.getloadavg())
  started = time.perf_counter()

  name = summary['shipped_policy']
  policy = controllers.resolve(summary['policies'][name]).make()
  policy_rows = replicated.evaluate_policy(policy, name, targets, report,
                                           steps, skip, workers,
                                           progress=progress)
  gaits = tables.read_table(tables.shipped(
      f'replicated_envelope_{STUDY_SCALE}.csv'))
  envelope_rows = gait_engine.evaluate_replicates(
      gaits[list(robust_envelope.PARAMETERS)], report, steps=steps,
      skip=skip, progress=progress)
  comparison = replicated.compare(policy_rows, envelope_rows, STUDY_SCALE)
  claim_table = replicated.claims({STUDY_SCALE: comparison}, STUDY_SCALE)
  wall_s = time.perf_counter() - started

  environment = versions.environment()
  same_protocol = protocol == _shipped_protocol(summary)
  check, identical = _check(comparison, summary, same_protocol)
  return StudyResult(
      environment=environment, protocol={**protocol,
                                         'targets': list(targets)},
      comparison=comparison, claims=claim_table, check=check,
      rows_identical=identical,
      episodes={'policy': len(policy_rows), 'envelope': len(envelope_rows)},
      timing={'wall_s': wall_s, 'load_average_at_start': load_start,
              'load_average_at_end': list(os.getloadavg())})


def _check(comparison: pd.DataFrame, summary: dict, same_protocol: bool
           ) -> tuple[pd.DataFrame, dict]:
  """Each fresh figure against the shipped comparison row of its target."""
  shipped = tables.read_shipped_table(
      SHIPPED_COMPARISON, ('policy', 'scale', *FIGURES),
      kind='replicated comparison')
  shipped = shipped[(shipped['policy'] == summary['shipped_policy'])
                    & (shipped['scale'] == STUDY_SCALE)]
  rows, identical = [], {}
  for _, fresh in comparison.iterrows():
    target = float(fresh['target_velocity_mps'])
    match = shipped[shipped['target_velocity_mps'] == target]
    old = match.iloc[0] if same_protocol and len(match) == 1 else None
    identical[target] = None if old is None else all(
        _same(old[c], fresh[c]) for c in comparison.columns)
    for figure in FIGURES:
      value = fresh[figure]
      if old is None:
        status, shipped_value = NOT_CHECKED, np.nan
      else:
        shipped_value = old[figure]
        status = _status(old, figure, value)
      rows.append({'target_velocity_mps': target, 'figure': figure,
                   'shipped': shipped_value, 'fresh': value,
                   'status': status})
  return pd.DataFrame(rows), identical


def _same(a, b) -> bool:
  """Equal, bit for bit where numbers (NaN equal to NaN)."""
  if isinstance(a, str) or isinstance(b, str):
    return a == b
  a, b = float(a), float(b)
  return a == b or (math.isnan(a) and math.isnan(b))


def _status(shipped: pd.Series, figure: str, fresh: float) -> str:
  if _same(shipped[figure], fresh):
    return EXACT
  low, high = shipped[f'{figure}_ci_low'], shipped[f'{figure}_ci_high']
  return WITHIN_CI if low <= fresh <= high else OUTSIDE_CI


def release_label(environment: dict) -> str:
  """The folder name of a release's results: 'mujoco-4.0.1_dm-control-1.0.52'
  (both: a MuJoCo release can be tried with more than one dm-control)."""
  return (f"mujoco-{environment.get('mujoco', 'unknown')}_dm-control-"
          f"{environment.get('dm-control', 'unknown')}")


def write(result: StudyResult, out) -> pathlib.Path:
  """Writes one release's results into OUT/`release_label`/ and returns
  that folder: comparison.csv, claims.csv, check.csv and summary.json."""
  folder = pathlib.Path(out) / release_label(result.environment)
  folder.mkdir(parents=True, exist_ok=True)
  tables.write_table(result.comparison, folder / 'comparison.csv')
  tables.write_table(result.claims, folder / 'claims.csv')
  tables.write_table(result.check, folder / 'check.csv')
  statuses = result.check['status'].value_counts().to_dict()
  fileio.write_json(folder / SUMMARY, {
      'environment': result.environment, 'protocol': result.protocol,
      'episodes': result.episodes, 'timing': result.timing,
      'check_counts': {str(k): int(v) for k, v in statuses.items()},
      'rows_identical': {f'{t:g}': v
                         for t, v in result.rows_identical.items()},
      'comparison': _records(result.comparison),
      'claims': _records(result.claims)})
  return folder


def failure_record(out, error: BaseException,
                   environment: dict | None = None) -> pathlib.Path:
  """Records that the study does not run under this release: the exact
  error and its traceback, in OUT/`release_label`/summary.json."""
  environment = environment or versions.environment()
  folder = pathlib.Path(out) / release_label(environment)
  folder.mkdir(parents=True, exist_ok=True)
  fileio.write_json(folder / SUMMARY, {
      'environment': environment,
      'error': f'{type(error).__name__}: {error}',
      'traceback': ''.join(traceback.format_exception(error)),
      'timing': {'load_average_at_end': list(os.getloadavg())}})
  return folder


def _records(table: pd.DataFrame) -> list[dict]:
  """Rows as JSON-safe dicts (NaN as None)."""
  return [{k: (None if isinstance(v, float) and math.isnan(v) else
               v.item() if isinstance(v, np.generic) else v)
           for k, v in row.items()} for row in table.to_dict('records')]


def read_records(out) -> list[dict]:
  """Every release's summary under OUT, oldest release first."""
  found = [fileio.read_json(p) for p in
           sorted(pathlib.Path(out).glob(f'mujoco-*/{SUMMARY}'))]
  return sorted(found, key=lambda r: (
      _version_key(r['environment'].get('mujoco', '')),
      _version_key(r['environment'].get('dm-control', ''))))


def _version_key(text: str) -> tuple:
  parts = []
  for part in text.split('.'):
    digits = ''.join(c for c in part if c.isdigit())
    parts.append(int(digits) if digits else -1)
  return tuple(parts)


def _interval(row: dict, name: str, digits: int, unit: str = '') -> str:
  def number(key):
    value = row.get(key)
    return np.nan if value is None else float(value)
  return intervals.Interval(number(name), number(f'{name}_ci_low'),
                            number(f'{name}_ci_high'),
                            int(row.get('replicates') or 0)).format(
                                digits, unit)


def _claim(record: dict, prefix: str) -> dict:
  return next(c for c in record['claims'] if c['claim'].startswith(prefix))


def _reproduction(record: dict, shipped_versions: dict | None) -> str:
  """'5 of 5 rows bit-exact; figures: ...' against the shipped rows."""
  checked = [v for v in record['rows_identical'].values() if v is not None]
  if not checked:
    return 'not checked (another protocol, or targets the shipped run lacks)'
  verdict, _ = versions.compare(shipped_versions, record['environment'])
  counts = record['check_counts']
  n = sum(counts.values()) - counts.get(NOT_CHECKED, 0)
  text = (f'{sum(checked)} of {len(checked)} rows bit-exact; figures: '
          f'{counts.get(EXACT, 0)} bit-exact, '
          f'{counts.get(WITHIN_CI, 0)} within CI, '
          f'{counts.get(OUTSIDE_CI, 0)} outside CI, of {n}')
  unchecked = len(record['rows_identical']) - len(checked)
  if unchecked:
    text += f'; {unchecked} targets not checked'
  return f'{text} (shipped versions: {verdict})'


def table_markdown(records: Sequence[dict],
                   shipped_versions: dict | None = None) -> str:
  """The releases side by side, as Markdown.

  Three tables: the headline per release (saving at 0.15 m/s, the verdicts'
  counts, the worst tracking error, the check against the shipped rows,
  cost and load); the verdict and saving per target; the tracking error
  per target. A release that did not run has one line with its error.
  """
  if shipped_versions is None:
    shipped_versions = (replicated.shipped_summary() or {}).get('versions')
  ran = [r for r in records if 'error' not in r]
  lines = ['| mujoco | dm-control | numpy | saving at 0.15 m/s (95 % CI) | '
           'PPO below / above / undecided | worst tracking error (m/s) | '
           'against the shipped rows | episodes (policy + envelope) | '
           'wall time | load average (1 min, start-end) |',
           '|---|---|---|---|---|---|---|---|---|---|']
  for r in records:
    env = r['environment']
    head = f"| {env.get('mujoco')} | {env.get('dm-control')} | " \
           f"{env.get('numpy')} |"
    if 'error' in r:
      lines.append(f"{head} does not run: `{r['error']}` | | | | | | |")
      continue
    below = _claim(r, 'PPO uses less power')
    saving = _claim(r, 'PPO saves')
    tracking = _claim(r, 'PPO tracks')
    load = r['timing']
    lines.append(
        f"{head} {saving['ours']} | {below['holds']} / {below['fails']} / "
        f"{below['undecided']} | {tracking['ours']} | "
        f"{_reproduction(r, shipped_versions)} | "
        f"{r['episodes']['policy']} + {r['episodes']['envelope']} | "
        f"{load['wall_s'] / 60:.1f} min | "
        f"{load['load_average_at_start'][0]:.1f}-"
        f"{load['load_average_at_end'][0]:.1f} |")
  if not ran:
    return '\n'.join(lines)
  targets = sorted({row['target_velocity_mps'] for r in ran
                    for row in r['comparison']})
  header = ('| mujoco | ' + ' | '.join(f'{t:g} m/s' for t in targets)
            + ' |\n|---|' + '---|' * len(targets))
  verdicts, tracking = [header], [header]
  for r in ran:
    by_target = {row['target_velocity_mps']: row for row in r['comparison']}
    cells_v, cells_t = [], []
    for t in targets:
      row = by_target.get(t)
      if row is None:
        cells_v.append('')
        cells_t.append('')
        continue
      cells_v.append(f"{_label(row['verdict'])}: "
                     f"{_interval(row, 'saving_pct', 1, '%')}")
      cells_t.append(_interval(row, 'tracking_error', 4))
    name = r['environment'].get('mujoco')
    verdicts.append(f"| {name} | " + ' | '.join(cells_v) + ' |')
    tracking.append(f"| {name} | " + ' | '.join(cells_t) + ' |')
  return '\n'.join([
      *lines, '',
      'PPO against the envelope per target: verdict on the paired '
      'difference, then the saving 1 - P_PPO / P_envelope:', '',
      *verdicts, '', 'Tracking error |mean v - v_t| (m/s, 95 % CI):', '',
      *tracking])


def _label(verdict: str) -> str:
  """'below' (the claim holds), 'above' (fails) or 'undecided'."""
  return {intervals.HOLDS: 'below', intervals.FAILS: 'above'}.get(
      verdict, verdict)
