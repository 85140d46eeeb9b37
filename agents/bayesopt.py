"""Bayesian optimisation of the gait equation (paper section 4.2), with Optuna.

    snake-suite bayesopt --out runs/bayesopt

The protocol of the authors' code: 12 studies, study k drawing omega from
the band [k/4, (k+1)/4] (k = 0..11) and y, A and lambda within their bounds
(`gait.BO_BOUNDS`: y 0.1-0.5, A 40-130 deg, lambda 40-190 deg), each with 10
exploration and 100 guided evaluations.

Objective (`--objective`):
* 'appv' (default), the paper's stated purpose, "minimum power consumption
  at different velocities": APPV P / v in J/m, minimised. Also 'cot' and
  'p_over_floor'. The GP models log10 of it, which has the same minimiser and
  keeps one very wasteful gait from flattening the model. Gaits that do not
  move forward (v < MIN_PROGRESS_MPS) or diverge get the finite penalty
  PENALTY[objective] (above every forward gait's value), and values above
  the penalty are capped to it, so the GP never sees inf.
* 'velocity', what the authors' code actually returned to its optimiser:
  the mean velocity of the head towards its target point
  (`head_progress_mps`, from fresh positions), maximised; or
  'authors_velocity', the same read as their code read it
  (`authors_velocity_mps`, the step's end one substep stale: exactly what
  their optimiser was given). Diverged gaits score 0.

Choices:
* Library: Optuna's `GPSampler` (a Gaussian process with log EI, fitted by
  Optuna; no GP code here) over an SQLite study per band.
* Exploration: the first `n_startup` evaluations of each study are a
  seeded Latin hypercube, enqueued into the study when it is created
  (`GPSampler(n_startup_trials=...)` then models from the 11th evaluation).
* Parallelism: the studies advance in lockstep: each round asks one
  evaluation of every unfinished study and evaluates the round as one batch
  in the batched engine (or as Ray tasks). Each study stays sequential.
* Reproducible and resumable: each proposal comes from a sampler seeded by
  (seed, study, trial number), so it depends only on the study's history,
  which the database holds. A killed run loses nothing: evaluations asked
  but not told (RUNNING) are evaluated again from their stored parameters
  (the simulation is deterministic), then the run goes on. A trial killed
  before all its parameters were stored (inside `ask`) keeps its number
  and gets the parameters its ask was giving it: its enqueued startup
  point, the GP's proposal if the sampler had recorded it, else a new
  proposal from the same seeded sampler on the same history. So a killed
  and resumed run ends with the same studies and tables as an
  uninterrupted one (discarding the trial instead would shift the trial
  numbers, hence the seeds, and lose an enqueued startup point).
* One run per folder at a time: the run holds the folder's lock
  (`snake_suite.utils.locks`); two processes telling the same studies
  would interleave their trials.

Outputs in `--out`: `bayesopt.db` (the studies), `bayesopt_results.csv`
(every evaluation, the grid's columns plus `study`, `band`, `trial`,
`objective`), `bayesopt_best.csv` (the best set per band).
"""

from __future__ import annotations

import json
import os
import sqlite3
import time
import warnings
from typing import Mapping, Sequence

import mujoco
import numpy as np
import optuna
import pandas as pd
import sqlalchemy.exc
import tqdm
from scipy.stats import qmc

from snake_suite.agents import gait, gait_engine, search
from snake_suite.protocol import evaluation, replicates, tables
from snake_suite.utils import locks

KIND = 'bayesopt'
DATABASE = 'bayesopt.db'
RESULTS_TABLE = 'bayesopt_results.csv'
BEST_TABLE = 'bayesopt_best.csv'
N_STARTUP = 10  # the paper's exploration samples per trial.
N_GUIDED = 100  # the paper's exploitation samples per trial.
OPTIMISED = ('omega', 'y', 'amplitude_deg', 'lambda_deg')
# Objective name -> result column. All but 'velocity' are minimised.
OBJECTIVES = {'appv': 'appv_j_per_m', 'cot': 'cot',
              'p_over_floor': 'p_over_floor', 'velocity': 'head_progress_mps',
              'authors_velocity': 'authors_velocity_mps'}
MAXIMISED = ('velocity', 'authors_velocity')
MIN_PROGRESS_MPS = 0.005  # below this a gait counts as not moving forward.
# Finite stand-ins for "no progress", above every forward gait's value: on
# the authors' robot the gaits draw up to ~200 W, so at 5 mm/s APPV stays
# below 4e4 J/m; the COT penalty is the APPV one over m g (m = 29 kg); the
# power floor vanishes as v -> 0, so P / P_floor gets a far larger one.
PENALTY = {'appv': 1e5, 'cot': 1e5 / (29.0 * 9.81), 'p_over_floor': 1e9}


def study_name(band: int) -> str:
  return f'band_{band:02d}'


def metric_name(objective: str) -> str:
  """What a study minimises, named (optuna-dashboard shows it): the GP's
  value is log10 of a minimised objective, or minus the velocity."""
  column = OBJECTIVES[objective]
  return (f'-{column}' if objective in MAXIMISED else f'log10({column})')


def study_attributes(band: int, bounds: Mapping, objective: str,
                     settings: Mapping) -> dict:
  """The user attributes a band's study carries, so that the database
  explains itself in optuna-dashboard without the run's manifest."""
  return {'band': int(band),
          'omega_band_pi_rad_s': [float(b) for b in bounds['omega']],
          'bounds': {k: [float(b) for b in v] for k, v in bounds.items()},
          'objective': objective, 'objective_column': OBJECTIVES[objective],
          'objective_transform': ('negate' if objective in MAXIMISED
                                  else 'log10'),
          'metric_name': metric_name(objective),
          'protocol': {key: settings[key] for key in (
              'steps', 'skip', 'seed', 'convention', 'n_startup', 'n_guided',
              'task_kwargs') if key in settings}}


def label_study(study, attributes: Mapping) -> None:
  """Writes `attributes` and the metric name into an Optuna study (read
  only by people and dashboards: the sampler ignores them)."""
  for key, value in attributes.items():
    study.set_user_attr(key, value)
  with warnings.catch_warnings():
    warnings.simplefilter('ignore', optuna.exceptions.ExperimentalWarning)
    study.set_metric_names([attributes['metric_name']])


def check_objective(objective: str) -> str:
  if objective not in OBJECTIVES:
    raise ValueError(f'objective must be one of {sorted(OBJECTIVES)}, got '
                     f'{objective!r}.')
  return objective


def objective_value(row: Mapping, objective: str) -> float:
  """The objective's value for a row: penalised and capped when minimised.

  'velocity' is the raw head-progress velocity, 0 for a diverged gait.
  """
  if objective in MAXIMISED:
    value = float(row[OBJECTIVES[objective]])
    return value if (not bool(row['diverged']) and np.isfinite(value)) else 0.0
  penalty = PENALTY[objective]
  value = float(row[OBJECTIVES[objective]])
  if (bool(row['diverged']) or not np.isfinite(row['velocity_mps']) or
      row['velocity_mps'] < MIN_PROGRESS_MPS or not np.isfinite(value)):
    return penalty
  return min(value, penalty)


def study_value(objective_value_: float, objective: str) -> float:
  """What the GP sees (always minimised): log10 of a minimised objective,
  minus the velocity."""
  if objective in MAXIMISED:
    return -float(objective_value_)
  return float(np.log10(objective_value_))


def band_bounds(band: int, convention: str
                ) -> dict[str, tuple[float, float]]:
  """The search box of one band's study."""
  return {'omega': gait.omega_band(band), **gait.BO_BOUNDS[convention]}


def startup_points(n: int, seed: int, bounds: Mapping[str, tuple[float, float]]
                   ) -> list[dict[str, float]]:
  """A seeded Latin hypercube over the optimised parameters' bounds."""
  unit = qmc.LatinHypercube(d=len(OPTIMISED), seed=seed).random(n)
  lo = np.array([bounds[k][0] for k in OPTIMISED])
  hi = np.array([bounds[k][1] for k in OPTIMISED])
  points = qmc.scale(unit, lo, hi)
  return [dict(zip(OPTIMISED, map(float, p))) for p in points]


def _distributions(bounds):
  return {k: optuna.distributions.FloatDistribution(*bounds[k])
          for k in OPTIMISED}


# Where GPSampler records a trial's proposal (as JSON in system attributes
# KEY:0, KEY:1, ...) before the trial's parameters are stored: private to
# optuna (optuna.samplers._gp.sampler._RELATIVE_PARAMS_KEY, optuna 4-5).
# Should it move, a trial killed in that window is proposed afresh, and
# tests/bayesopt_resume_test.py fails.
_GP_PROPOSAL_KEY = 'gp:relative_params'


def _recorded_proposal(system_attrs: Mapping) -> dict:
  """The GP's proposal recorded with a trial, {} if none (or unreadable)."""
  parts = []
  while part := system_attrs.get(f'{_GP_PROPOSAL_KEY}:{len(parts)}'):
    parts.append(part)
  try:
    proposal = json.loads(''.join(parts)) if parts else {}
  except ValueError:
    return {}
  return proposal if isinstance(proposal, dict) else {}


def derived_seed(*keys: int) -> int:
  """A 32-bit seed from (seed, study, trial...): independent streams."""
  return int(np.random.SeedSequence(list(keys)).generate_state(1)[0])


class _Study:
  """One band's Optuna study and its reproducible proposals."""

  def __init__(self, storage, band: int, seed: int, n_startup: int,
               n_total: int, bounds, objective: str):
    self._optuna = optuna
    self.index = self.band = band
    self._seed, self._n_startup, self._n_total = seed, n_startup, n_total
    self._objective = objective
    self._bounds = dict(bounds)
    self._distributions = _distributions(bounds)
    self._storage = storage
    self.study = optuna.create_study(storage=storage,
                                     study_name=study_name(band),
                                     direction='minimize',
                                     load_if_exists=True)
    self._study_id = storage.get_study_id_from_name(study_name(band))
    # Enqueue what a killed run may not have (enqueuing is per trial).
    trials = self.study.get_trials(deepcopy=False)
    points = startup_points(n_startup, derived_seed(seed, band), bounds)
    for point in points[len(trials):]:
      self.study.enqueue_trial(point)

  def trials(self, state):
    return self.study.get_trials(deepcopy=False, states=(state,))

  @property
  def n_startup(self) -> int:
    return self._n_startup

  @property
  def n_complete(self) -> int:
    return len(self.trials(self._optuna.trial.TrialState.COMPLETE))

  def next_trial(self):
    """A stale RUNNING trial to finish, a new one, or None when done.

    Returns:
      (trial number, {parameter: value}) or None.
    """
    state = self._optuna.trial.TrialState
    running = self.trials(state.RUNNING)
    if running:
      return running[0].number, self._finish_ask(running[0])
    if self.n_complete >= self._n_total:
      return None
    # The trial `ask` creates gets this number: no trial is RUNNING, and the
    # only other trials are told or enqueued (startup points, whose
    # parameters are fixed, so their sampler's seed is never used).
    self._seed_sampler(len(self.study.get_trials(deepcopy=False)))
    trial = self.study.ask(self._distributions)
    return trial.number, dict(trial.params)

  def _seed_sampler(self, number: int) -> None:
    """A fresh GPSampler for trial `number`: nothing carried between asks."""
    with warnings.catch_warnings():
      # deterministic_objective is experimental; the simulation is exact.
      warnings.simplefilter('ignore',
                            self._optuna.exceptions.ExperimentalWarning)
      self.study.sampler = self._optuna.samplers.GPSampler(
          seed=derived_seed(self._seed, self.index, number),
          n_startup_trials=self._n_startup, deterministic_objective=True)

  def _finish_ask(self, frozen) -> dict[str, float]:
    """A RUNNING trial's parameters, completing those a kill left unstored.

    A kill inside `ask` leaves the trial RUNNING with some or none of its
    parameters. They are stored now as that ask would have stored them, so
    the trial keeps its number (and later trials their seeds):
    * an enqueued startup point: its fixed parameters (the point was taken
      off the queue, so asking anew would skip it);
    * a GP trial whose proposal GPSampler had recorded: that proposal (the
      sampler would count the recorded trial as pending and propose
      elsewhere);
    * otherwise a new proposal from the sampler the ask had, seeded by the
      trial's number, on the same history (the trial itself, unfinished and
      without parameters, is not part of it).
    """
    if all(k in frozen.params for k in OPTIMISED):
      return dict(frozen.params)
    trial_id = self._storage.get_trial_id_from_study_id_trial_number(
        self._study_id, frozen.number)
    proposal = _recorded_proposal(frozen.system_attrs)
    if 'fixed_params' not in frozen.system_attrs and all(
        k in frozen.params or k in proposal for k in OPTIMISED):
      for k in OPTIMISED:
        if k not in frozen.params:
          distribution = self._distributions[k]
          self._storage.set_trial_param(
              trial_id, k, distribution.to_internal_repr(proposal[k]),
              distribution)
    else:
      self._seed_sampler(frozen.number)
      trial = self._optuna.trial.Trial(self.study, trial_id)
      for k in OPTIMISED:  # as `ask` suggests its fixed distributions.
        trial.suggest_float(k, *self._bounds[k])
    params = self._storage.get_trial(trial_id).params
    return {k: params[k] for k in OPTIMISED}

  def tell(self, number: int, objective: float, row: Mapping) -> None:
    """Stores the evaluation's row with the trial, then tells the GP."""
    trial_id = self._storage.get_trial_id_from_study_id_trial_number(
        self._study_id, number)
    for key, item in row.items():
      if key not in gait.PARAMETER_COLUMNS.values():
        self._storage.set_trial_user_attr(trial_id, key, _jsonable(item))
    self._storage.set_trial_user_attr(trial_id, 'objective_value',
                                      float(objective))
    self.study.tell(number, study_value(objective, self._objective))


def _jsonable(value):
  if isinstance(value, (np.bool_, bool)):
    return bool(value)
  if isinstance(value, (np.integer,)):
    return int(value)
  if isinstance(value, (np.floating, float)):
    return float(value)
  return value


def objective_replicates(k: int) -> replicates.Replicates:
  """The replicates a K-episode objective averages: the protocol's
  perturbation on the selection seeds, so that figures reported on the
  report seeds are never the ones the search maximised."""
  return replicates.Replicates(k=k, first_seed=replicates.SELECTION_SEED)


def bayesopt_settings(bands, convention, n_startup, n_guided, objective, steps,
                      skip, seed, task_kwargs, k: int = 1) -> dict:
  extra = {} if k == 1 else {  # K = 1 keeps older folders resumable.
      'replicates': objective_replicates(k).as_dict()}
  return {**extra, 'bands': [int(k) for k in bands], 'convention': convention,
          'bounds': {study_name(k): {name: [float(b) for b in bounds]
                                     for name, bounds in
                                     band_bounds(k, convention).items()}
                     for k in bands},
          'n_startup': n_startup, 'n_guided': n_guided,
          'objective': objective,
          'objective_transform': ('negate' if objective in MAXIMISED
                                  else 'log10'),
          'min_progress_mps': MIN_PROGRESS_MPS,
          'penalty': PENALTY.get(objective), 'steps': steps, 'skip': skip,
          'seed': seed, 'task_kwargs': dict(task_kwargs or {}),
          'sampler': 'optuna.samplers.GPSampler',
          'mujoco_version': mujoco.__version__,
          'model_sha256': search.model_sha256(steps, seed, task_kwargs)}


ALL_BANDS = tuple(range(gait.N_OMEGA_BANDS))


def bayesopt(out_dir: str, *,
             bands: Sequence[int] = ALL_BANDS,
             convention: str = gait.DEFAULT_CONVENTION,
             n_startup: int = N_STARTUP, n_guided: int = N_GUIDED,
             objective: str = 'appv', steps: int = evaluation.EPISODE_STEPS,
             skip: int = evaluation.SKIP_STEPS, seed: int = 0,
             nthread: int = gait_engine.DEFAULT_THREADS,
             executor: str = 'local', address: str | None = None,
             task_kwargs: Mapping | None = None, progress: bool = True,
             max_rounds: int | None = None,
             replicate_episodes: int = 1) -> pd.DataFrame | None:
  """Runs (or resumes) the paper's 12 BO trials into `out_dir`.

  Args:
    out_dir: The run's folder.
    bands: The omega bands, one study each (0-based: band k draws omega in
      [k/4, (k+1)/4]).
    convention: The gait equation's convention (`gait.CONVENTIONS`).
    n_startup: Exploration evaluations per study.
    n_guided: GP-guided evaluations per study.
    objective: A key of `OBJECTIVES`.
    steps, skip, seed: The protocol; `seed` also seeds the samplers.
    nthread: Rollout threads (local) or local Ray CPUs.
    executor: 'local' or 'ray'.
    address: A running Ray cluster (ray only).
    task_kwargs: Task or snake constants.
    progress: Show a tqdm bar.
    max_rounds: Stop after this many rounds (tests; None: until done).
    replicate_episodes: K. 1: each evaluation is one episode from the
      unperturbed start (the paper's protocol). K > 1: the objective is the
      mean over K episodes from the perturbed starts of
      `objective_replicates(K)` (single episodes of fast gaits are chaotic,
      so a single-episode search chases lucky draws); each row is then the
      replicates' mean, with `replicates` and the objective's sd across
      them. Costs K times the simulation.

  Returns:
    Every evaluation as a table once all studies are done, else None.

  Raises:
    ValueError: Bad arguments, or `out_dir` holds a different run.
    locks.FolderLockedError: Another process is running in `out_dir` (a
      ValueError).
  """
  check_objective(objective)
  gait.check_convention(convention)
  if (isinstance(replicate_episodes, bool) or not isinstance(
      replicate_episodes, (int, np.integer)) or replicate_episodes < 1):
    raise ValueError('replicate_episodes must be an integer >= 1, got '
                     f'{replicate_episodes!r}.')
  if n_startup < 1 or n_guided < 0:
    raise ValueError(f'need n_startup >= 1 and n_guided >= 0, got '
                     f'{n_startup}, {n_guided}.')
  evaluation.check_protocol(steps, skip)
  search.check_executor(executor, address)
  bands = [int(k) for k in bands]
  if not bands:
    raise ValueError('bands must name at least one omega band.')
  if len(set(bands)) != len(bands):
    raise ValueError(f'bands must not repeat, got {bands}.')
  for k in bands:
    gait.omega_band(k)  # validates
  settings = bayesopt_settings(bands, convention, n_startup, n_guided,
                               objective, steps, skip, seed, task_kwargs,
                               int(replicate_episodes))
  with locks.folder_lock(out_dir):
    search.claim_folder(out_dir, KIND, settings)
    return _run_studies(out_dir, settings, nthread=nthread,
                        executor=executor, address=address,
                        progress=progress, max_rounds=max_rounds)


def _run_studies(out_dir: str, settings: Mapping, *, nthread: int,
                 executor: str, address: str | None, progress: bool,
                 max_rounds: int | None) -> pd.DataFrame | None:
  """`bayesopt` in a claimed folder whose lock this process holds.

  Takes the run's parameters from `settings`, the manifest's, so that the
  run computes exactly what its folder claims.
  """
  bands, convention = settings['bands'], settings['convention']
  n_startup, n_guided = settings['n_startup'], settings['n_guided']
  objective, seed = settings['objective'], settings['seed']
  steps, skip = settings['steps'], settings['skip']
  task_kwargs = settings['task_kwargs']
  optuna.logging.set_verbosity(optuna.logging.WARNING)
  database = os.path.abspath(os.path.join(out_dir, DATABASE))
  n_total = n_startup + n_guided
  storage_errors = (sqlalchemy.exc.SQLAlchemyError,
                    optuna.exceptions.OptunaError)
  try:
    storage = optuna.storages.RDBStorage(f'sqlite:///{database}')
    studies = [_Study(storage, k, seed, n_startup, n_total,
                      band_bounds(k, convention), objective) for k in bands]
    for s in studies:
      label_study(s.study, study_attributes(
          s.band, band_bounds(s.band, convention), objective, settings))
  except storage_errors as e:
    raise storage_error(database, e) from e
  started, start_time = search.utc_now(), time.perf_counter()
  done = sum(min(s.n_complete, n_total) for s in studies)
  bar = tqdm.tqdm(total=n_total * len(studies), initial=done, unit='eval',
                  desc='bayesopt', disable=not progress)
  engine_kwargs = {'steps': steps, 'skip': skip, 'seed': seed,
                   'convention': convention,
                   'task_kwargs': dict(task_kwargs or {})}
  if 'replicates' in settings:  # one engine per replicate seed.
    replicate_set = replicates.Replicates(**settings['replicates'])
    per_seed = [{**engine_kwargs, 'seed': s,
                 'task_kwargs': replicate_set.task_kwargs(task_kwargs)}
                for s in replicate_set.seeds]
  else:
    per_seed = [engine_kwargs]
  runners = None
  rounds = 0
  try:
    while max_rounds is None or rounds < max_rounds:
      try:
        batch = [(s, s.next_trial()) for s in studies]
      except storage_errors as e:
        raise storage_error(database, e) from e
      batch = [(s, t) for s, t in batch if t is not None]
      if not batch:
        break
      if runners is None:
        runners = [search.make_executor(executor, kwargs, nthread, address)
                   for kwargs in per_seed]
      params = pd.DataFrame([{gait.PARAMETER_COLUMNS[k]: p[k]
                              for k in OPTIMISED} for _, (_, p) in batch])
      table = replicate_mean([search.run_batch(r, params) for r in runners],
                             OBJECTIVES[objective])
      for (s, (number, _)), row in zip(batch, table.to_dict('records')):
        try:
          s.tell(number, objective_value(row, objective), row)
        except storage_errors as e:
          raise storage_error(database, e) from e
      bar.update(len(batch))
      rounds += 1
  finally:
    bar.close()
    for r in runners or ():
      r.close()
  search.check_claimed(out_dir)  # else the log would recreate the folder.
  search.log_run(out_dir, {'started': started,
                           'wall_s': time.perf_counter() - start_time,
                           'rounds': rounds, 'executor': executor,
                           'nthread': nthread,
                           'load_average_at_end': list(os.getloadavg())})
  if any(s.n_complete < n_total or s.next_trial() is not None
         for s in studies):
    return None
  table = results_table(studies, objective)
  tables.write_table(table, os.path.join(out_dir, RESULTS_TABLE))
  tables.write_table(best_per_study(table),
                     os.path.join(out_dir, BEST_TABLE))
  return table


# Columns that name an episode rather than measure it: kept from the first
# replicate (so `seed` is the first of the K consecutive seeds).
_IDENTITY_COLUMNS = ['seed', 'steps', 'skip', 'target_velocity_mps']


def replicate_mean(tables: Sequence[pd.DataFrame], column: str
                   ) -> pd.DataFrame:
  """Row i of the result: the mean of row i over the replicates' tables.

  One table is returned as it is (the single-episode protocol, bit for
  bit). Otherwise numeric columns are averaged over the replicates that
  did not diverge, `diverged` says whether any did, and `replicates` and
  `<column>_sd` (the objective column's sd across replicates, ddof 1) are
  added.
  """
  if len(tables) == 1:
    return tables[0]
  stacked = pd.concat(tables, keys=range(len(tables)),
                      names=['replicate', 'row'])
  diverged = stacked['diverged'].astype(bool)
  kept = stacked[~diverged]
  numeric = kept.select_dtypes('number').groupby(level='row')
  out = tables[0].copy()
  means = numeric.mean().reindex(out.index)
  for name in means.columns.difference(_IDENTITY_COLUMNS):
    out[name] = means[name]
  out['diverged'] = diverged.groupby(level='row').any().to_numpy()
  out['replicates'] = len(tables)
  out[f'{column}_sd'] = numeric[column].std(ddof=1).reindex(
      out.index).to_numpy()
  return out


# SQLite's result codes for a database file that is damaged: only these
# make deleting it the advice. Every other failure (SQLITE_FULL, SQLITE_IOERR
# under a file-size limit, SQLITE_READONLY_DBMOVED once the folder is deleted,
# SQLITE_CANTOPEN, SQLITE_BUSY) leaves a healthy database that resumes once
# the cause is gone.
_CORRUPT_CODES = ('SQLITE_CORRUPT', 'SQLITE_NOTADB')


def _sqlite_error(error: BaseException):
  """The sqlite3.Error behind an SQLAlchemy or Optuna error, or None."""
  seen = set()
  while error is not None and id(error) not in seen:
    seen.add(id(error))
    if isinstance(error, sqlite3.Error):
      return error
    orig = getattr(error, 'orig', None)  # SQLAlchemy's DBAPIError.
    if isinstance(orig, sqlite3.Error):
      return orig
    error = error.__cause__ or error.__context__
  return None


def storage_error(database: str, error: BaseException) -> ValueError:
  """The one-line error for a failure of the studies' database.

  "Corrupt, delete it" only where SQLite says the file is damaged (its
  `sqlite_errorname`, Python 3.11); otherwise the database could not be
  read or written, which says so and keeps it: deleting a healthy database
  would throw the studies away.
  """
  sqlite = _sqlite_error(error)
  name = getattr(sqlite, 'sqlite_errorname', None)
  detail = ' '.join(str(sqlite or error).split()) or type(error).__name__
  if name in _CORRUPT_CODES:
    return ValueError(f'{database} is not a readable Optuna database '
                      f'({name}: {detail}); it is corrupt: restore it, or '
                      'delete it to restart the studies.')
  folder = os.path.dirname(database)
  if not os.path.isfile(os.path.join(folder, search.MANIFEST)):
    cause = (f'{folder} was deleted or emptied while the run was going: the '
             'studies since the last rerun are lost; rerun into an empty or '
             'new folder')
  else:
    cause = ('is the disk full, a file-size limit (ulimit -f) reached, or '
             'the folder not writable? The database is kept: fix the cause '
             'and rerun the same command to resume; do not delete it')
  return ValueError(f'{database} could not be written or read '
                    f'({name or type(error).__name__}: {detail}); {cause}.')


def results_table(studies, objective: str) -> pd.DataFrame:
  """Every completed evaluation from the studies' databases, in order."""
  rows = []
  for s in studies:
    for trial in s.trials(optuna.trial.TrialState.COMPLETE):
      rows.append({
          'study': study_name(s.band), 'band': s.band, 'trial': trial.number,
          **{gait.PARAMETER_COLUMNS[k]: trial.params[k] for k in OPTIMISED},
          **trial.user_attrs,
          'objective': objective,
          'phase': 'startup' if trial.number < s.n_startup else 'guided'})
  leading = ('study', 'band', 'trial') + tuple(
      gait.PARAMETER_COLUMNS.values())
  return tables.results_table(rows, leading=leading)


def best_per_study(table: pd.DataFrame) -> pd.DataFrame:
  """The evaluation with the best objective value of each study."""
  objective = (str(table['objective'].iloc[0])
               if len(table) and 'objective' in table else 'appv')
  groups = table.groupby('study', sort=False)['objective_value']
  best = table.loc[groups.idxmax() if objective in MAXIMISED
                   else groups.idxmin()]
  return best.reset_index(drop=True)

