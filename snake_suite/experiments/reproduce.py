"""`snake-suite reproduce`: the paper's comparison, figures and headline.

Quick path (the default): the shipped PPO policy and the shipped baseline
tables, but every figure rests on fresh simulation. It evaluates the policy
at the paper's target velocities, re-evaluates the most efficient
gait-equation sets (the lower envelope of the shipped grid and BO tables)
with the batched engine, and writes a report folder:

  figure3/4/5.png|svg   the paper's Figures 3, 4 and 5;
  figure3_replicated.png|svg   Figure 3 from the shipped replicated run,
                        on true velocity and the paper's scale, with CIs;
  comparison.csv        per target: PPO velocity and power, the best
                        gait-equation power at the same velocity, saving,
                        P / P_floor;
  ppo_results.csv, envelope_results.csv   the fresh result rows;
  report.md             the figures, the table and the headline;
  episodes.rrd          Rerun recording of both controllers at 0.05 and
                        0.25 m/s.

Each PPO episode is simulated once: the recording and the gait-type claim
read the evaluated episodes at 0.05 and 0.25 m/s (`evaluate_policy`'s
`trajectories`), so at the paper's budget the report steps 46 PPO episodes,
the envelope's sets (batched) and the 2 recorded gait episodes.

Full path (`--full`): grid search, BO, PPO training and evaluation from
scratch with the paper's budgets (or `--budget small`, a smoke test of
minutes), each stage resumable in its own sub-folder; then the same report
from the fresh artefacts.
"""

from __future__ import annotations

import dataclasses
import datetime
import json
import os
import pathlib
import platform
import time
from typing import Any, Callable, Mapping, Sequence

import numpy as np
import pandas as pd
import tqdm

from snake_suite.agents import (
  bayesopt,
  controllers,
  gait,
  gait_engine,
  ppo,
  search,
)
from snake_suite.experiments import (
  claims,
  frontier,
  ppo_report,
  replicated,
  replicated_figures,
)
from snake_suite.protocol import evaluation, tables, unavailable
from snake_suite.protocol.envelope import envelope_power_at, lower_envelope
from snake_suite.utils import fileio, locks
from snake_suite.visualisation import figures, ppo_figures

PAPER_SAVING = (0.35, 0.65)  # the paper's savings at 0.15 m/s.
HEADLINE_VELOCITY = 0.15  # m/s
RECORD_VELOCITIES = (0.05, 0.25)  # m/s, the paper's Figure 2 speeds.
DEFAULT_OUT = 'snake_report'
COMPARISON_CSV = 'comparison.csv'
VARIANTS_FILE = 'ppo_variants.json'  # shipped PPO variants, in pretrained/.


@dataclasses.dataclass(frozen=True)
class Budget:
  """How much of each stage to run; `PAPER` is the paper's protocol."""

  grid_values: Mapping[str, Sequence[float]] | None  # None: Table 1.
  bo_bands: Sequence[int] | None  # None: the 12 omega bands.
  bo_startup: int
  bo_guided: int
  ppo_timesteps: int
  ppo_overrides: Mapping[str, Any]
  targets: Sequence[float] | None  # None: the paper's evaluation speeds.
  steps: int
  skip: int
  record_steps: int | None  # None: a whole episode.


PAPER = Budget(grid_values=None, bo_bands=None, bo_startup=10,
               bo_guided=100, ppo_timesteps=3_000_000, ppo_overrides={},
               targets=None, steps=evaluation.EPISODE_STEPS,
               skip=evaluation.SKIP_STEPS, record_steps=None)
SMALL = Budget(
    grid_values={'omega': (1.0, 2.0), 'y': (0.2,),
                 'amplitude_deg': (60.0, 120.0), 'lambda_deg': (60.0,)},
    bo_bands=(4,), bo_startup=3, bo_guided=2, ppo_timesteps=512,
    ppo_overrides={'num_workers': 0, 'envs_per_worker': 2, 'num_steps': 128,
                   'episode_steps': 60, 'warmup_episodes': 1},
    targets=(0.05, 0.15, 0.25), steps=60, skip=10, record_steps=20)
BUDGETS = {'paper': PAPER, 'small': SMALL}


@dataclasses.dataclass
class Artefacts:
  """What the report is built from."""

  policy: Callable
  policy_name: str
  grid: pd.DataFrame
  bayesopt: pd.DataFrame | None
  provenance: dict


# --- Inputs ------------------------------------------------------------------

def shipped_artefacts(controller: str = 'ppo:pretrained') -> Artefacts:
  """The package's baseline tables and a controller (the shipped policy).

  Args:
    controller: A controller spec (`agents.controllers.resolve`).

  Raises:
    ValueError: The shipped tables or policy were made on another robot
      than the default one (their model fingerprints differ).
  """
  check_shipped_model()
  return Artefacts(
      policy=controllers.resolve(controller).make(), policy_name=controller,
      grid=tables.load_baseline_table('grid'),
      bayesopt=tables.load_baseline_table('bayesopt'),
      provenance={'source': 'shipped', **tables.baseline_metadata()})


def check_shipped_model() -> str:
  """The default robot's fingerprint, if every shipped artefact shares it.

  Raises:
    ValueError: Naming the artefact that belongs to another robot.
  """
  current = evaluation.model_fingerprint(evaluation.make_environment())
  meta = tables.baseline_metadata()
  found = {'grid table': meta['grid']['settings'].get('model_sha256'),
           'BO tables': meta['bayesopt']['settings'].get('model_sha256'),
           'PPO policy': ppo.pretrained_metadata().get('model_sha256')}
  for name, sha in found.items():
    if sha != current:
      raise ValueError(
          f'the shipped {name} was made on another robot (model '
          f'{str(sha)[:12]}) than the default one ({current[:12]}); rerun '
          'with --full to recompute it on this one.')
  return current


def compute_artefacts(work: pathlib.Path, budget: Budget, seed: int = 0,
                      progress: bool = True) -> Artefacts:
  """Runs grid search, BO and PPO training into `work` (each resumable)."""
  with locks.folder_lock(work):  # one --full run per work folder.
    protocol = dict(steps=budget.steps, skip=budget.skip, seed=seed)
    stages = tqdm.tqdm(total=3, desc='reproduce --full', unit='stage',
                       disable=not progress, position=0)
    stages.set_postfix_str('grid search')
    grid = search.grid_search(
        str(work / 'grid'), values=budget.grid_values or gait.TABLE1_VALUES,
        progress=progress, **protocol)
    stages.update()
    stages.set_postfix_str('Bayesian optimisation')
    bo = bayesopt.bayesopt(
        str(work / 'bayesopt'),
        bands=budget.bo_bands or bayesopt.ALL_BANDS,
        n_startup=budget.bo_startup, n_guided=budget.bo_guided,
        progress=progress, **protocol)
    stages.update()
    stages.set_postfix_str('PPO training')
    config = ppo.PPOConfig(total_timesteps=budget.ppo_timesteps,
                           **budget.ppo_overrides)
    ppo.train.run(config, work / 'ppo', progress=progress)
    stages.update()
    stages.close()
  return Artefacts(
      policy=ppo.load_policy(work / 'ppo' / ppo.train.CHECKPOINT),
      policy_name=f'ppo:{work / "ppo"}', grid=grid, bayesopt=bo,
      provenance={'source': f'computed in {work}',
                  'budget': _jsonable(dataclasses.asdict(budget))})


def estimate_seconds(budget: Budget, env_steps_per_s: float,
                     rollout_steps_per_s: float, ppo_steps_per_s: float
                     ) -> dict[str, float]:
  """Seconds per stage from measured throughputs, before anything runs."""
  values = budget.grid_values or gait.TABLE1_VALUES
  n_grid = int(np.prod([len(v) for v in values.values()]))
  n_bo = len(budget.bo_bands or range(gait.N_OMEGA_BANDS)) * (
      budget.bo_startup + budget.bo_guided)
  n_targets = len(_targets(budget))
  return {
      'grid search': n_grid * budget.steps / rollout_steps_per_s,
      'Bayesian optimisation': n_bo * budget.steps / rollout_steps_per_s,
      'PPO training': budget.ppo_timesteps / ppo_steps_per_s,
      'evaluation': n_targets * budget.steps / env_steps_per_s,
  }


# --- The report --------------------------------------------------------------

def _targets(budget: Budget) -> tuple[float, ...]:
  return tuple(budget.targets or ppo_report.TARGET_VELOCITIES)


def fresh_envelope(grid: pd.DataFrame, bayesopt: pd.DataFrame | None,
                   budget: Budget, seed: int = 0
                   ) -> tuple[pd.DataFrame, float]:
  """Re-simulates the most efficient gait sets; returns them and the drift.

  Returns:
    The lower envelope of the re-evaluated sets, and the largest relative
    change of velocity or power against the tables (0 when the tables came
    from this model and protocol).
  """
  given = [t for t in (grid, bayesopt) if t is not None]
  shipped = lower_envelope(pd.concat(given, ignore_index=True))
  params = shipped[[gait.PARAMETER_COLUMNS[p] for p in gait.PARAMETERS]]
  with gait_engine.BatchedEngine(steps=budget.steps, skip=budget.skip,
                             seed=seed) as engine:
    fresh = engine.evaluate(params.reset_index(drop=True))
  drift = 0.0
  for column in ('velocity_mps', 'power_w'):
    old = shipped[column].to_numpy(dtype=float)
    new = fresh[column].to_numpy(dtype=float)
    drift = max(drift, float(np.nanmax(np.abs(new - old) /
                                       np.maximum(np.abs(old), 1e-12))))
  return lower_envelope(fresh, bins=_edges(shipped)), drift


def _edges(envelope: pd.DataFrame) -> np.ndarray:
  """The velocity bin edges an envelope was built on."""
  return np.union1d(envelope['velocity_bin_lo_mps'],
                    envelope['velocity_bin_hi_mps'])


def _replicated_figure3(out: pathlib.Path) -> None:
  """Figure 3 on both scales from the shipped replicated files (drawn,
  not simulated), where the package ships them."""
  if replicated.shipped_summary() is None:
    print('figure3_replicated: this installation ships no replicated run.')
    return
  replicated_figures.shipped_figure3_scales(
      str(out / 'figure3_replicated'), replicated_figures.shipped_extras())


def comparison_table(ppo_rows: pd.DataFrame, envelope: pd.DataFrame
                     ) -> pd.DataFrame:
  """Per target: PPO against the best gait-equation power at its speed."""
  table = pd.DataFrame({
      'target_velocity_mps': ppo_rows['target_velocity_mps'],
      'ppo_velocity_mps': ppo_rows['velocity_mps'],
      'ppo_velocity_error_mps': (ppo_rows['velocity_mps'] -
                                 ppo_rows['target_velocity_mps']).abs(),
      'ppo_power_w': ppo_rows['power_w'],
      'gait_power_w': envelope_power_at(
          ppo_rows['velocity_mps'].to_numpy(dtype=float), envelope),
      'ppo_p_over_floor': ppo_rows['p_over_floor'],
  })
  table['saving_pct'] = 100.0 * (1.0 - table['ppo_power_w'] /
                                 table['gait_power_w'])
  # The best gait's distance from the power floor at the same speed.
  constants = evaluation.protocol_constants(evaluation.make_environment())
  floor = constants.power_floor(table['ppo_velocity_mps'].to_numpy(float))
  with np.errstate(divide='ignore', invalid='ignore'):
    table['gait_p_over_floor'] = table['gait_power_w'] / floor
  return table.reset_index(drop=True)


def headline(comparison: pd.DataFrame) -> dict:
  """The saving at the target nearest 0.15 m/s, against the paper's."""
  row = comparison.loc[(comparison['target_velocity_mps'] -
                        HEADLINE_VELOCITY).abs().idxmin()]
  finite = comparison['saving_pct'].dropna()
  return {
      'target_velocity_mps': float(row['target_velocity_mps']),
      'ppo_velocity_mps': float(row['ppo_velocity_mps']),
      'ppo_power_w': float(row['ppo_power_w']),
      'gait_power_w': float(row['gait_power_w']),
      'saving_pct': float(row['saving_pct']),
      'paper_saving_pct': [100 * s for s in PAPER_SAVING],
      'targets_compared': int(len(finite)),
      'targets_where_ppo_saves': int((finite > 0).sum()),
      'max_velocity_error_mps': float(
          comparison['ppo_velocity_error_mps'].max()),
  }


def record_both(artefacts: Artefacts, envelope: pd.DataFrame, budget: Budget,
                path: pathlib.Path, seed: int = 0,
                trajectories: Mapping[float, evaluation.Trajectory] | None =
                None) -> list[str]:
  """Records PPO and the best gait at 0.05 and 0.25 m/s into one .rrd.

  PPO's episodes are taken from `trajectories` (its evaluated episodes:
  the same seed and task, `budget.steps` long) where they hold the
  velocity, else simulated. The gaits' are simulated: the envelope's
  batched re-evaluation ran them at the task's default v_t and keeps no
  poses, so no evaluated episode is theirs.
  """
  # Local: recording needs Rerun, which only this stage of reproduce uses.
  from snake_suite.visualisation import recording, replay
  episodes = {}
  for v in RECORD_VELOCITIES:
    gait_row = envelope.loc[(envelope['velocity_mps'] - v).abs().idxmin()]
    params = {p: float(gait_row[gait.PARAMETER_COLUMNS[p]])
              for p in gait.PARAMETERS}
    learned = controllers.Controller(
        name='ppo', spec=artefacts.policy_name, make=lambda: artefacts.policy,
        metadata={'controller': artefacts.policy_name})
    for name, controller in ((f'ppo_{v:g}', learned),
                             (f'gait_{v:g}',
                              controllers.gait_controller(params))):
      _, episodes[name] = replay.record(
          controller, v, seed, budget.record_steps,
          trajectory=(trajectories or {}).get(v) if controller is learned
          else None)
  recording.save_rrd(path, episodes)
  return list(episodes)


def _gait_type(policy, velocity: float, budget: Budget, seed: int,
               trajectory: evaluation.Trajectory | None) -> dict[str, float]:
  """`claims.gait_type` of the evaluated episode where it ran to the end
  (it is the episode `gait_type` would simulate), else simulated."""
  if trajectory is not None and trajectory.steps == budget.steps:
    return claims.gait_measures(trajectory.joint_angle,
                                trajectory.joint_velocity, budget.skip)
  return claims.gait_type(policy, velocity, budget.steps, budget.skip, seed)


def format_comparison(comparison: pd.DataFrame) -> str:
  """The comparison as a Markdown table."""
  lines = ['| v_t (m/s) | PPO v (m/s) | PPO P (W) | best gait P (W) | saving '
           '| PPO P / P_floor | gait P / P_floor |',
           '|---|---|---|---|---|---|---|']
  for _, r in comparison.iterrows():
    saving = ('n/a' if not np.isfinite(r['saving_pct'])
              else f'{r["saving_pct"]:.0f} %')
    gait_p = ('n/a' if not np.isfinite(r['gait_power_w'])
              else f'{r["gait_power_w"]:.3f}')
    lines.append(f'| {r["target_velocity_mps"]:.3f} | '
                 f'{r["ppo_velocity_mps"]:.3f} | {r["ppo_power_w"]:.3f} | '
                 f'{gait_p} | {saving} | {r["ppo_p_over_floor"]:.2f} | '
                 f'{r["gait_p_over_floor"]:.2f} |')
  return '\n'.join(lines)


def write_report(out: pathlib.Path, artefacts: Artefacts, budget: Budget,
                 seed: int = 0, record: bool = True,
                 progress: bool = True) -> dict:
  """Evaluates, draws and writes the report folder; returns the headline."""
  out.mkdir(parents=True, exist_ok=True)
  started = time.perf_counter()
  # The episodes at the recorded and gait-type speeds are kept, so that the
  # recording and the gait-type claim reuse them instead of simulating them
  # again (the same policy, target, seed, task and steps).
  ppo_rows, trajectories = ppo_report.evaluate_policy(
      artefacts.policy, artefacts.policy_name, _targets(budget), seed=seed,
      steps=budget.steps, skip=budget.skip, progress=progress,
      trajectories=claims.GAIT_TYPE_VELOCITIES + (
          RECORD_VELOCITIES if record else ()))
  envelope, drift = fresh_envelope(artefacts.grid, artefacts.bayesopt,
                                   budget, seed)
  tables.write_table(ppo_rows, out / 'ppo_results.csv')
  tables.write_table(envelope, out / 'envelope_results.csv')
  comparison = comparison_table(ppo_rows, envelope)
  outside = ("PPO's velocity lies outside the gait envelope's range "
             f"[{envelope['velocity_mps'].min():.4f}, "
             f"{envelope['velocity_mps'].max():.4f}] m/s (never "
             'extrapolated)') if len(envelope) else 'the envelope is empty'
  written, notes = unavailable.mark(comparison, {
      'gait_power_w': outside, 'saving_pct': outside,
      'gait_p_over_floor': outside})
  tables.write_table(written, out / COMPARISON_CSV)
  for line in notes:
    print(f'{COMPARISON_CSV}: {line}')

  figures.save_figure(figures.figure4(artefacts.grid, artefacts.bayesopt),
                      str(out / 'figure4'))
  figures.save_figure(ppo_figures.figure3(ppo_rows, artefacts.grid,
                                          artefacts.bayesopt),
                      str(out / 'figure3'))
  ppo_row = ppo_rows.loc[(ppo_rows['target_velocity_mps'] -
                          ppo_figures.FIGURE5_VELOCITY).abs().idxmin()]
  gait_row = ppo_figures.most_efficient_at(
      pd.concat([artefacts.grid, envelope], ignore_index=True),
      ppo_row['velocity_mps'])
  figures.save_figure(ppo_figures.figure5(ppo_row, gait_row),
                      str(out / 'figure5'))
  _replicated_figure3(out)
  frontier_section = _frontier(out)
  recorded = (record_both(artefacts, envelope, budget, out / 'episodes.rrd',
                          seed, trajectories) if record else [])
  gait_types = {v: _gait_type(artefacts.policy, v, budget, seed,
                              trajectories.get(v))
                for v in claims.GAIT_TYPE_VELOCITIES}
  measured, claim_numbers = claims.measure(
      comparison, ppo_rows, envelope, artefacts.grid, artefacts.bayesopt,
      gait_types, gait_row)

  summary = headline(comparison)
  summary.update(
      claims=[dataclasses.asdict(c) for c in measured],
      claim_numbers=claim_numbers,
      envelope_drift=drift, recorded=recorded,
      wall_time_s=time.perf_counter() - started,
      date=datetime.date.today().isoformat(),
      machine=f'{platform.machine()}, {platform.processor() or "cpu"}, '
              f'{_cpu_count()} cores, Python {platform.python_version()}',
      steps=budget.steps, skip=budget.skip, seed=seed,
      provenance=artefacts.provenance)
  variants = variant_table(envelope)
  summary['ppo_variants'] = variants.to_dict('records')
  fileio.write_text(out / 'summary.json',
                    json.dumps(_jsonable(summary), indent=2) + '\n')
  fileio.write_text(out / 'report.md',
                    _markdown(summary, comparison, measured, variants) +
                    frontier_section)
  return summary


def _frontier(out: pathlib.Path) -> str:
  """The power-floor table from the shipped replicate rows (no simulation;
  `experiments.frontier`) and its report section."""
  controllers, missing = frontier.shipped_controllers()
  table, winners = frontier.write_report(out, controllers)
  left_out = (f"\n\nNot shipped with this installation, left out: "
              f"{', '.join(missing)}." if missing else '')
  return f"""
## Beyond the paper: how far from the power floor

Per target, on the shipped replicated run's 8 report replicates (95 %
intervals; true velocity): the power floor, the grid + BO envelope, the
CMA-ES wave gait, PPO with the paper's reward and PPO-Lagrangian, one row
per training seed (`snake-suite frontier --out DIR`; docs/frontier.md).{left_out}

{(out / 'frontier.md').read_text()}
![P / P_floor](frontier.png)
"""


VELOCITY_TASK = 'snake/track_velocity'


def velocity_variants(catalogue: dict) -> dict:
  """The catalogue's policies for the paper's task (an entry without a
  'task' is one) that ship a single-episode 46-target table ('results');
  the tracking policy is reported with its task, and the extra training
  seeds with the replicated run (their 'replicated' table)."""
  return {name: entry for name, entry in catalogue.items()
          if entry.get('task', VELOCITY_TASK) == VELOCITY_TASK
          and 'results' in entry}


def variant_table(envelope: pd.DataFrame) -> pd.DataFrame:
  """The shipped PPO variants side by side, from their shipped evaluations.

  Each variant's 46-target table was measured by `snake-suite evaluate` (the
  command is in `pretrained/ppo_variants.json`); its power is compared here
  with this report's envelope, so every row uses the same baseline.
  """
  try:
    catalogue = tables.read_shipped_json(VARIANTS_FILE)
  except FileNotFoundError:
    return pd.DataFrame()
  rows = []
  for name, entry in velocity_variants(catalogue).items():
    table = tables.read_shipped_table(entry['results'])
    ratio = table['power_w'] / envelope_power_at(
        table['velocity_mps'].to_numpy(), envelope)
    error = (table['velocity_mps'] - table['target_velocity_mps']).abs()
    at = (table['target_velocity_mps'] - HEADLINE_VELOCITY).abs().idxmin()
    rows.append({
        'variant': name, 'training': entry['training'],
        'targets': len(table),
        'below_envelope': int((ratio < 1).sum()),
        'max_velocity_error_mps': float(error.max()),
        'within_0_01_mps': int((error <= 0.01).sum()),
        'power_ratio_at_0_15': float(ratio.loc[at]),
        'failing_targets_mps': ' '.join(
            f'{v:g}' for v in table.loc[~(ratio < 1),
                                        'target_velocity_mps']),
        'command': entry['command']})
  return pd.DataFrame(rows)


def format_variants(variants: pd.DataFrame) -> str:
  """The variants as a Markdown table."""
  if not len(variants):
    return '(no PPO variants shipped)'
  lines = ['| variant | training | below envelope | max tracking error (m/s) '
           '| P / envelope at 0.15 m/s | targets at or above envelope |',
           '|---|---|---|---|---|---|']
  for r in variants.to_dict('records'):
    lines.append(f"| `{r['variant']}` | {r['training']} | "
                 f"{r['below_envelope']} / {r['targets']} | "
                 f"{r['max_velocity_error_mps']:.4f} | "
                 f"{r['power_ratio_at_0_15']:.2f} | "
                 f"{r['failing_targets_mps'] or 'none'} |")
  return '\n'.join(lines)


def _cpu_count() -> int:
  return len(os.sched_getaffinity(0)) if hasattr(os, 'sched_getaffinity') \
      else os.cpu_count() or 1


def _markdown(summary: dict, comparison: pd.DataFrame, measured,
              variants: pd.DataFrame) -> str:
  low, high = summary['paper_saving_pct']
  return f"""# snake_suite: reproduction of Bing et al. (IJCAI 2019)

Measured on {summary['date']} ({summary['machine']}); protocol: episodes of
{summary['steps']} steps, the first {summary['skip']} discarded, seed
{summary['seed']}. Baselines: {summary['provenance'].get('source')}; their
most efficient sets were re-simulated for this report (largest change
against the tables: {summary['envelope_drift']:.2e} relative).

## Headline

At v_t = {summary['target_velocity_mps']:.3f} m/s the PPO policy runs at
{summary['ppo_velocity_mps']:.3f} m/s with {summary['ppo_power_w']:.3f} W;
the most efficient gait-equation set at that speed needs
{summary['gait_power_w']:.3f} W: a saving of **{summary['saving_pct']:.0f} %**
(the paper: {low:.0f}–{high:.0f} %). PPO uses less power than the best gait
at {summary['targets_where_ppo_saves']} of {summary['targets_compared']}
compared targets; its largest tracking error is
{summary['max_velocity_error_mps']:.4f} m/s.

## The paper's claims

{claims.format_table(measured)}

## PPO variants

The shipped policy is `ppo:pretrained`; the others ship beside it
(`snake_suite/pretrained/`), each evaluated at the 46 targets by the
command in `ppo_variants.json` and compared here with this report's
envelope.

{format_variants(variants)}

## Figure 3: power against velocity

![Figure 3](figure3.png)

The same on replicates (K episodes per point, 95 % CIs), on true velocity
and on the paper's scale (the authors' velocity reading), drawn from the
shipped replicated run:

![Figure 3 on replicates](figure3_replicated.png)

## Figure 4: the gait-equation baselines

![Figure 4](figure4.png)

## Figure 5: power profile at 0.25 m/s

![Figure 5](figure5.png)

## Comparison

{format_comparison(comparison)}

Episodes of both controllers at 0.05 and 0.25 m/s: `rerun episodes.rrd`.
"""


def _jsonable(value):
  if isinstance(value, Mapping):
    return {str(k): _jsonable(v) for k, v in value.items()}
  if isinstance(value, (list, tuple)):
    return [_jsonable(v) for v in value]
  if isinstance(value, (float, np.floating)):
    return float(value) if np.isfinite(value) else None  # JSON has no NaN.
  if isinstance(value, np.integer):
    return value.item()
  if isinstance(value, pathlib.Path):
    return str(value)
  return value


# --- CLI ---------------------------------------------------------------------
