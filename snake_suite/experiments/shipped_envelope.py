"""Any controller against the shipped envelope, without recomputing it.

The replicated run (`replicated.run_experiment`) spends most of its time
choosing the gait envelope: 231 candidates on selection seeds, then the
chosen gaits on the report seeds, in both velocity scales. The package
ships those report rows (`replicated_envelope_rows_{scale}.csv.gz`), so a
new controller (another training seed, a variant trained in the authors'
reading, a user's own policy) can be compared with the same envelope on
the same replicate seeds: only its own K x targets episodes are simulated.

The protocol (replicates, steps, skip) is the shipped run's, because the
paired bootstrap pairs replicate r of the controller with replicate r of
every envelope gait; a different K, seed or episode length would compare
unlike things, so it cannot be chosen here.
"""

from __future__ import annotations

import json
import pathlib
import shutil
from typing import Mapping, Sequence

import pandas as pd

from snake_suite.agents import controllers
from snake_suite.experiments import ppo_report, replicated
from snake_suite.protocol import replicates, tables
from snake_suite.utils import fileio, locks, versions

__all__ = ['SHIPPED_RUNS', 'envelope_rows', 'format_shipped', 'protocol',
           'resolve_tracked_scale', 'run', 'ship', 'shipped', 'trained_scale']

SUMMARY = 'summary.json'


def protocol() -> dict:
  """The shipped replicated run's protocol: replicates, steps, skip,
  targets and the versions its rows were made under."""
  summary = replicated.shipped_summary()
  if summary is None:
    raise FileNotFoundError('the package ships no replicated run '
                            f'({replicated.SHIPPED_SUMMARY}).')
  return {'replicates': replicates.Replicates(**summary['replicates']),
          'steps': int(summary['steps']), 'skip': int(summary['skip']),
          'targets': [float(t) for t in summary['targets']],
          'versions': summary.get('versions')}


def envelope_rows(scale: str) -> pd.DataFrame:
  """The shipped envelope gaits' report rows in `scale` ('true' or
  'paper'), K per gait."""
  if scale not in replicated.SCALES:
    raise ValueError(f'scale must be one of {sorted(replicated.SCALES)}, '
                     f'got {scale!r}.')
  return tables.read_table(
      tables.shipped(f'replicated_envelope_rows_{scale}.csv.gz'))


# The scale a policy was trained in (defined beside the scales it maps to).
trained_scale = replicated.trained_scale


def resolve_tracked_scale(policies: Mapping[str, object],
                          tracked_scale: str | None) -> str:
  """The scale the tracking claim is decided in: `tracked_scale` if given,
  else the one the policies were trained in ('true' where none says).

  Raises:
    ValueError: An unknown scale; policies trained in different scales; or
      `tracked_scale` contradicting a policy's training, which would decide
      its tracking claim on a reading it never tracked.
  """
  if tracked_scale is not None and tracked_scale not in replicated.SCALES:
    raise ValueError(f'tracked_scale must be one of '
                     f'{sorted(replicated.SCALES)}, got {tracked_scale!r}.')
  trained = {name: replicated.trained_scale(policy)
             for name, policy in policies.items()}
  known = {scale for scale in trained.values() if scale is not None}
  if len(known) > 1:
    raise ValueError('the policies were trained in different scales '
                     f'({trained}); compare them in separate runs.')
  if tracked_scale is None:
    return known.pop() if known else 'true'
  for name, scale in trained.items():
    if scale is not None and scale != tracked_scale:
      raise ValueError(f'{name} was trained to track v_t on the {scale} '
                       f'scale, not {tracked_scale!r}: drop tracked_scale '
                       'or name its own.')
  return tracked_scale


def run(out, policies: Mapping[str, str], tracked_scale: str | None = None,
        targets: Sequence[float] | None = None,
        workers: int = ppo_report.DEFAULT_WORKERS,
        progress: bool = True) -> dict:
  """Evaluates `policies` on the shipped protocol and compares each with
  the shipped envelope in both scales. Resumable: a policy whose rows are
  in OUT/policies is not simulated again.

  Args:
    out: The run folder.
    policies: Display name -> controller spec (`agents.controllers`). With
      more than one, they are taken as training seeds of one configuration
      and their spread is reported (seeds.csv).
    tracked_scale: The scale the policies were trained to track v_t in
      ('true': the suite's task; 'paper': trained with
      `reward_velocity='authors'`); the tracking claim is decided there.
      None: read from the PPO policies' training configs
      (`resolve_tracked_scale`).
    targets: Target velocities (default: the shipped run's 46).
    workers: Evaluation processes.

  Returns:
    The summary (also OUT/summary.json): per policy its claims, the seeds'
    spread per scale, the protocol and the running versions.
  """
  if not policies:
    raise ValueError('policies must name at least one controller.')
  made = {name: controllers.resolve(spec).make()
          for name, spec in policies.items()}
  tracked_scale = resolve_tracked_scale(made, tracked_scale)
  shipped = protocol()
  targets = shipped['targets'] if targets is None else [
      float(t) for t in targets]
  envelopes = {scale: envelope_rows(scale) for scale in replicated.SCALES}
  out = pathlib.Path(out)
  folder = out / replicated.POLICY_FOLDER
  comparisons: dict[str, dict[str, pd.DataFrame]] = {}
  with locks.folder_lock(folder):
    for name in policies:
      path = folder / f'{replicated._safe_name(name)}.csv'
      if path.exists():
        rows = tables.read_table(path, tables.RESULTS_REQUIRED,
                                 kind='policy replicate table')
      else:
        rows = replicated.evaluate_policy(
            made[name], name, targets, shipped['replicates'], shipped['steps'],
            shipped['skip'], workers, progress=progress)
        tables.write_table(rows, path)
      comparisons[name] = {
          scale: replicated.compare(rows, envelopes[scale], scale)
          for scale in replicated.SCALES}
  comparison = pd.concat(
      [t.assign(policy=name) for name, by_scale in comparisons.items()
       for t in by_scale.values()], ignore_index=True)
  tables.write_table(comparison, out / 'comparison.csv')
  claim_table = pd.concat(
      [replicated.claims(by_scale, tracked_scale).assign(policy=name)
       for name, by_scale in comparisons.items()], ignore_index=True)
  tables.write_table(claim_table, out / 'claims.csv')
  spreads = pd.concat(
      [replicated.seed_spread({n: comparisons[n][scale] for n in policies}
                              ).assign(scale=scale)
       for scale in replicated.SCALES], ignore_index=True)
  tables.write_table(spreads, out / 'seeds.csv')
  summary = {
      'policies': dict(policies), 'tracked_scale': tracked_scale,
      'envelope': 'the shipped replicated run\'s envelope gaits '
                  '(replicated_envelope_rows_{scale}.csv.gz)',
      'replicates': shipped['replicates'].as_dict(),
      'steps': shipped['steps'], 'skip': shipped['skip'],
      'targets': targets, 'envelope_versions': shipped['versions'],
      'versions': versions.environment(),
      'claims': claim_table.to_dict('records'),
  }
  fileio.write_text(out / SUMMARY, json.dumps(
      summary, indent=2, default=float) + '\n')
  return summary


# --- Shipping a run's results into the package ------------------------------

_TABLES = ('comparison.csv', 'claims.csv', 'seeds.csv')
# The runs the package ships under `ship`'s labels, which `reproduce`
# reports: the policies trained on the authors' reading, the ten-target
# variant, the PPO-Lagrangian seeds and the one trained with a tolerance
# margin (docs/frontier.md).
SHIPPED_RUNS = ('authors', 'ten_targets', 'lagrangian', 'lagrangian_tol008')


def _check_label(label: str) -> None:
  if not label or replicated._safe_name(label) != label:
    raise ValueError(f'label must be a non-empty name of letters, digits, '
                     f"'-', '_' or '.', got {label!r}.")


def ship(run_dir, folder, label: str) -> list[str]:
  """Copies a finished run into `folder` (the package's `pretrained/`) as
  `replicated_{label}_*` and each policy's rows as
  `replicated_policy_{name}.csv`, so its intervals can be recomputed from
  the shipped files alone; returns the names written."""
  _check_label(label)
  run_dir, folder = pathlib.Path(run_dir), pathlib.Path(folder)
  summary = json.loads((run_dir / SUMMARY).read_text())
  written = []
  for name in _TABLES:
    target = f'replicated_{label}_{name}'
    shutil.copyfile(run_dir / name, folder / target)
    written.append(target)
  for name in summary['policies']:
    target = f'replicated_policy_{replicated._safe_name(name)}.csv'
    shutil.copyfile(
        run_dir / replicated.POLICY_FOLDER /
        f'{replicated._safe_name(name)}.csv', folder / target)
    written.append(target)
  target = f'replicated_{label}_summary.json'
  (folder / target).write_text(json.dumps(summary, indent=2) + '\n')
  return [target, *written]


def shipped(label: str) -> dict | None:
  """The summary of the run shipped as `label`, None if not shipped."""
  _check_label(label)
  try:
    return json.loads(
        tables.shipped(f'replicated_{label}_summary.json').read_text())
  except FileNotFoundError:
    return None


def format_shipped(label: str) -> str | None:
  """The claims of the run shipped as `label`, per policy, as Markdown
  (None if not shipped): what `reproduce` reports for a shipped variant
  without simulating it again."""
  summary = shipped(label)
  if summary is None:
    return None
  table = tables.read_table(tables.shipped(f'replicated_{label}_claims.csv'))
  names = ', '.join(f'`{name}` ({spec})'
                    for name, spec in summary['policies'].items())
  lines = [f"Policies {names}, "
           f"trained to track v_t on the {summary['tracked_scale']} scale; "
           f"{summary['replicates']['k']} replicates per target, against the "
           'shipped envelope (from the shipped files, not re-simulated).']
  for name in summary['policies']:
    lines += ['', f'`{name}`:', '', replicated.format_claims(
        table[table['policy'] == name])]
  return '\n'.join(lines)
