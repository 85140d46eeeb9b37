"""CMA-ES over the shaped wave (`wave_gait`): least power at a tracked speed.

The problem, per target velocity v_t:

    minimise   mean power P over K replicate episodes
    subject to |mean v - v_t| <= tolerance           (v: true velocity)

solved by CMA-ES (the `cma` package) on the exact L1 penalty

    f = P + rho * max(0, |v - v_t| - tolerance),

with rho = 1e4 W per m/s. Why this penalty: for rho above the magnitude of
the constraint's Lagrange multiplier (here dP/dv along the best gaits,
about 300-600 W per m/s on this robot), the unconstrained minimum of an
L1 penalty *is* the constrained minimum, not an approximation of it (the
exact-penalty theorem); 1e4 is over 15 times that, so a gait 1 mm/s out of
tolerance pays 10 W, more than it could save. A quadratic penalty would
need rho -> infinity for the same. Diverged episodes count as `DIVERGED`.

Each generation's candidates run on the same K perturbed starts (the
protocol's perturbation, on selection seeds: common random numbers rank
candidates by the gait, not by the draw) as N = population x K copies of
one vector env. The search starts from the shipped replicated envelope's
gait nearest v_t, so it begins at the gait-equation baseline. The best
feasible candidates (by their selection-seed figures; `confirm` of them)
run again on fresh confirmation episodes, and the best still feasible
there is reported on the protocol's fresh report replicates
(`protocol.replicates.REPORT`): the search's own figures carry its
winner's curse, the confirmation's much less (a few candidates, not
hundreds) and the report's none.

On a Ray cluster (`run(..., executor='ray')`, `--executor ray`) each
generation's candidates are split over the cluster's CPUs; a candidate's
copies are its own, so the figures are those of one local batch (tested)
and a run may resume on either executor.

Resumable: every finished generation is written atomically to
`generations.json`; a rerun replays them into a fresh CMA-ES (which, for
the same seed, asks for the same candidates: checked, not assumed) and
continues, so a run killed mid-generation resumes to the same result.
"""

from __future__ import annotations

import dataclasses
import math
import os
import time
from typing import Sequence

import cma
import numpy as np
import pandas as pd

from snake_suite.agents import controllers, search, wave_gait
from snake_suite.protocol import evaluation, replicates, tables
from snake_suite.utils import fileio, locks
from snake_suite.wrappers import vector

__all__ = ['DIVERGED', 'PENALTY_W_PER_MPS', 'WaveSearchConfig',
           'evaluate_candidates', 'penalised', 'run']

KIND = 'wave_search'
LOG = 'generations.json'
RESULT = 'result.json'
REPORT_ROWS = 'report_rows.csv'
PENALTY_W_PER_MPS = 1e4  # rho; see the module doc.
DIVERGED = 1e6  # f of a candidate whose episode diverged, W.
# First seed of the confirmation episodes: apart from the report's (0-7)
# and the search's (SELECTION_SEED on) for any K below 1000.
CONFIRMATION_SEED = 2 * replicates.SELECTION_SEED


@dataclasses.dataclass(frozen=True)
class WaveSearchConfig:
  """One search; every field is validated, and named when bad.

  Attributes:
    target_velocity: v_t, m/s of true velocity.
    harmonics: H of the wave shape (>= 1).
    population: CMA-ES candidates per generation (>= 2).
    generations: Generations to run (>= 1).
    replicates: K episodes per candidate (selection seeds).
    sigma0: CMA-ES's initial step, in the unit box of the bounds.
    tolerance_mps: The tracking constraint's tolerance.
    steps, skip: The protocol's episode length and discarded steps.
    seed: CMA-ES's seed (its own RNG; the episodes are seeded by the
      replicates).
    confirm: The best feasible candidates (fewest watts in the search)
      run again on `replicates` fresh confirmation episodes
      (`CONFIRMATION_SEED` on), and the report's gait is the best of them
      still feasible there. 0: the search's own best feasible candidate.
      Why: the least power among hundreds of noisy candidates at the
      constraint's edge is biased to the slowest, which then misses the
      tolerance on fresh episodes (a 2026-12-24 run without it reported
      0.136 m/s for v_t 0.15).
    nthread: Physics threads of the vector env.
  """
  target_velocity: float
  harmonics: int = 3
  population: int = 12
  generations: int = 60
  replicates: int = 4
  sigma0: float = 0.1
  tolerance_mps: float = 0.01
  steps: int = evaluation.EPISODE_STEPS
  skip: int = evaluation.SKIP_STEPS
  seed: int = 0
  confirm: int = 10
  nthread: int = 2

  def __post_init__(self):
    wave_gait.check_harmonics(self.harmonics)
    for name, low in (('population', 2), ('generations', 1),
                      ('replicates', 1), ('nthread', 1), ('seed', 0),
                      ('confirm', 0)):
      value = getattr(self, name)
      if (isinstance(value, bool) or not isinstance(value, (int, np.integer))
          or value < low):
        raise ValueError(f'{name} must be an integer >= {low}, got '
                         f'{value!r}.')
    for name in ('target_velocity', 'sigma0', 'tolerance_mps'):
      value = getattr(self, name)
      if not (isinstance(value, (int, float, np.floating))
              and math.isfinite(value) and value > 0):
        raise ValueError(f'{name} must be a finite number > 0, got '
                         f'{value!r}.')
    evaluation.check_protocol(self.steps, self.skip)

  def settings(self) -> dict:
    """What the results depend on (not nthread): a rerun must match."""
    out = dataclasses.asdict(self)
    out.pop('nthread')
    out['penalty_w_per_mps'] = PENALTY_W_PER_MPS
    out['selection'] = self.selection().as_dict()
    return out

  def selection(self) -> replicates.Replicates:
    return replicates.Replicates(k=self.replicates,
                                 first_seed=replicates.SELECTION_SEED)

  def confirmation(self) -> replicates.Replicates:
    return replicates.Replicates(k=self.replicates,
                                 first_seed=CONFIRMATION_SEED)


def penalised(velocity, power, target: float, tolerance: float,
              diverged=False) -> np.ndarray:
  """f of each candidate (see the module doc)."""
  velocity, power = np.asarray(velocity, float), np.asarray(power, float)
  excess = np.maximum(0.0, np.abs(velocity - target) - tolerance)
  f = power + PENALTY_W_PER_MPS * excess
  bad = np.asarray(diverged, bool) | ~np.isfinite(f)
  return np.where(bad, DIVERGED, f)


def evaluate_candidates(vectors: np.ndarray, config: WaveSearchConfig,
                        episodes: replicates.Replicates | None = None
                        ) -> dict[str, np.ndarray]:
  """Each candidate's mean true velocity and power over its K episodes.

  All candidates x replicates step together as one vector env; the
  figures are the protocol's (means over the steps after `skip`).

  Args:
    vectors: The candidates, (candidates, parameters).
    config: The search.
    episodes: The replicate episodes (default: the search's selection).

  Returns:
    {'velocity', 'power', 'diverged'}, each (candidates,).
  """
  vectors = np.asarray(vectors, dtype=np.float64)
  selection = config.selection() if episodes is None else episodes
  n, k = len(vectors), selection.k
  seeds = [s for _ in range(n) for s in selection.seeds]
  task_kwargs = selection.task_kwargs(
      {'target_velocity': config.target_velocity,
       'episode_steps': config.steps})
  copies = np.repeat(vectors, k, axis=0)
  velocity = np.zeros(n * k)
  power = np.zeros(n * k)
  diverged = np.zeros(n * k, bool)
  venv = vector.make('snake', 'track_velocity', n * k, task_kwargs,
                     seed=seeds, nthread=config.nthread,
                     on_divergence='reset')
  try:
    batch = venv.reset()
    for step in range(config.steps):
      heading = np.asarray(batch.observation['heading_error'])[:, 0]
      batch = venv.step(wave_gait.actions(copies, step, heading,
                                          harmonics=config.harmonics))
      diverged |= batch.diverged
      if step >= config.skip:
        velocity += np.nan_to_num(batch.info['velocity'])
        power += np.nan_to_num(batch.info['power'])
  finally:
    venv.close()
  window = config.steps - config.skip
  shape = (n, k)
  return {'velocity': (velocity / window).reshape(shape).mean(1),
          'power': (power / window).reshape(shape).mean(1),
          'diverged': diverged.reshape(shape).any(1)}


def evaluate_chunk(vectors: np.ndarray, config: dict
                   ) -> dict[str, np.ndarray]:
  """`evaluate_candidates` of a chunk, for a Ray task (the config as the
  dict `dataclasses.asdict` gives, which `search.RayExecutor` sets to one
  thread)."""
  return evaluate_candidates(vectors, WaveSearchConfig(**config))


class _Candidates:
  """Evaluates a generation here, or split over a Ray cluster's CPUs.

  Each candidate's episodes are its own copies of the vector env, so a
  chunk's figures are those of the whole generation evaluated at once
  (tested); the chunks come back in order.
  """

  def __init__(self, config: WaveSearchConfig, executor: str,
               address: str | None):
    self._config = config
    self._executor, self._address = executor, address
    self._ray = None  # connected at the first generation, if any is left.

  def __call__(self, vectors: np.ndarray) -> dict[str, np.ndarray]:
    if self._executor != 'ray':
      return evaluate_candidates(vectors, self._config)
    if self._ray is None:
      self._ray = search.RayExecutor(
          dataclasses.asdict(self._config), self._address,
          num_cpus=self._config.nthread, function=evaluate_chunk)
    n = min(len(vectors), self._ray.parallelism)
    bounds = np.linspace(0, len(vectors), n + 1).astype(int)
    done = dict(self._ray.map([vectors[a:b] for a, b in
                               zip(bounds[:-1], bounds[1:])]))
    return {key: np.concatenate([done[i][key] for i in range(n)])
            for key in done[0]}

  def close(self) -> None:
    if self._ray is not None:
      self._ray.close()


def start_vector(config: WaveSearchConfig) -> np.ndarray:
  """The shipped replicated envelope's gait nearest v_t, as a wave."""
  gaits = pd.read_csv(tables.shipped('replicated_envelope_true.csv'))
  gaits = gaits[np.isfinite(gaits['velocity_mps'])]
  row = gaits.loc[(gaits['velocity_mps'] - config.target_velocity
                   ).abs().idxmin()]
  return wave_gait.from_gait_equation(
      row['omega'], row['y'], row['amplitude_deg'], row['lambda_deg'],
      harmonics=config.harmonics)


class _Box:
  """The search's unit box [0, 1]^P over `wave_gait.bounds`."""

  def __init__(self, harmonics: int):
    self.low, self.high = wave_gait.bounds(harmonics)

  def to_unit(self, x):
    return np.clip((np.asarray(x) - self.low) / (self.high - self.low), 0, 1)

  def from_unit(self, u):
    return self.low + np.asarray(u) * (self.high - self.low)


def _strategy(config: WaveSearchConfig, x0_unit: np.ndarray):
  return cma.CMAEvolutionStrategy(
      list(x0_unit), config.sigma0,
      {'popsize': config.population, 'bounds': [0.0, 1.0],
       'seed': config.seed + 1,  # cma treats seed 0 as "random".
       'verbose': -9, 'maxiter': config.generations})


def _replay(es, log: Sequence[dict]) -> None:
  """Feeds the logged generations to a fresh strategy; the same seed must
  ask for the same candidates, else the log is not this run's."""
  for g, entry in enumerate(log):
    asked = np.asarray(es.ask())
    logged = np.asarray(entry['unit_candidates'])
    if asked.shape != logged.shape or not np.array_equal(asked, logged):
      raise ValueError(f'{LOG} generation {g} does not replay: CMA-ES asks '
                       'for other candidates than the log holds (another '
                       'cma release, or an edited log); rerun into a new '
                       'folder.')
    es.tell(list(asked), list(entry['f']))


def run(out_dir: str, config: WaveSearchConfig, progress: bool = True,
        max_generations: int | None = None, executor: str = 'local',
        address: str | None = None) -> dict | None:
  """Runs or resumes the search into `out_dir`.

  Args:
    out_dir: The run's folder.
    config: The search.
    progress: Print one line per generation.
    max_generations: Stop after this many new generations (tests).
    executor: 'local' (one vector env, `config.nthread` threads) or 'ray'
      (each generation's candidates split over the cluster's CPUs; the
      same figures). Not part of the run's settings: a run may resume on
      the other.
    address: The Ray cluster (HOST:PORT); None starts a local instance.

  Returns:
    The result (also `result.json`) once every generation ran and the best
    candidate was reported on the report replicates, else None.
  """
  search.check_executor(executor, address)  # before any work.
  settings = config.settings()
  box = _Box(config.harmonics)
  with locks.folder_lock(out_dir):
    search.claim_folder(out_dir, KIND, settings)
    log_path = os.path.join(out_dir, LOG)
    log = fileio.read_json(log_path) if os.path.exists(log_path) else []
    es = _strategy(config, box.to_unit(start_vector(config)))
    _replay(es, log)
    started_at, started, new = search.utc_now(), time.perf_counter(), 0
    evaluate = _Candidates(config, executor, address)
    try:
      while len(log) < config.generations and (
          max_generations is None or new < max_generations):
        _generation(es, box, config, evaluate, log, log_path, progress)
        new += 1
    finally:
      evaluate.close()
    search.check_claimed(out_dir)
    search.log_run(out_dir, {'started': started_at,
                             'wall_s': time.perf_counter() - started,
                             'generations': new, 'executor': executor,
                             'load_average_at_end': list(os.getloadavg())})
    if len(log) < config.generations:
      return None
    done = os.path.join(out_dir, RESULT)
    if os.path.exists(done):  # reported before: nothing is simulated again.
      return fileio.read_json(done)
    return _report(out_dir, config, box, log)


def _generation(es, box: _Box, config: WaveSearchConfig, evaluate,
                log: list, log_path: str, progress: bool) -> None:
  """One generation: ask, evaluate, tell, and the log written atomically."""
  unit = np.asarray(es.ask())
  figures = evaluate(box.from_unit(unit))
  f = penalised(figures['velocity'], figures['power'],
                config.target_velocity, config.tolerance_mps,
                figures['diverged'])
  es.tell(list(unit), list(f))
  log.append({'unit_candidates': unit.tolist(), 'f': f.tolist(),
              'velocity': figures['velocity'].tolist(),
              'power': figures['power'].tolist(),
              'diverged': figures['diverged'].tolist()})
  fileio.write_json(log_path, log)
  if progress:
    print(f'generation {len(log)}/{config.generations}: best f '
          f'{f.min():.3f} W, v {figures["velocity"][f.argmin()]:.4f} '
          f'm/s', flush=True)


def _confirm(config: WaveSearchConfig, box: _Box, unit: np.ndarray,
             power: np.ndarray, feasible: np.ndarray) -> tuple[int, dict]:
  """The `config.confirm` best feasible candidates on the confirmation
  episodes; returns (the pick's index into the log's candidates, what was
  confirmed). The pick is the least power among those still feasible
  there, else the least penalised."""
  ranked = np.flatnonzero(feasible)[np.argsort(power[feasible],
                                               kind='stable')]
  top = ranked[:config.confirm]
  figures = evaluate_candidates(box.from_unit(unit[top]), config,
                                config.confirmation())
  f = penalised(figures['velocity'], figures['power'],
                config.target_velocity, config.tolerance_mps,
                figures['diverged'])
  ok = np.abs(figures['velocity'] - config.target_velocity) <= (
      config.tolerance_mps)
  best = (np.flatnonzero(ok)[np.argmin(figures['power'][ok])] if ok.any()
          else int(np.argmin(f)))
  return int(top[best]), {
      'candidates': top.tolist(), 'replicates':
      config.confirmation().as_dict(),
      'velocity_mps': figures['velocity'].tolist(),
      'power_w': figures['power'].tolist(),
      'feasible': ok.tolist(), 'picked': int(best)}


def _report(out_dir: str, config: WaveSearchConfig, box: _Box,
            log: Sequence[dict]) -> dict:
  """The best feasible candidate, reported on fresh replicates."""
  unit = np.concatenate([np.asarray(g['unit_candidates']) for g in log])
  velocity = np.concatenate([g['velocity'] for g in log])
  power = np.concatenate([g['power'] for g in log])
  f = np.concatenate([g['f'] for g in log])
  feasible = np.abs(velocity - config.target_velocity) <= config.tolerance_mps
  pick = (np.flatnonzero(feasible)[np.argmin(power[feasible])]
          if feasible.any() else int(np.argmin(f)))
  confirmation = None
  if config.confirm and feasible.any():
    pick, confirmation = _confirm(config, box, unit, power, feasible)
  vector = box.from_unit(unit[pick])
  controller = controllers.wave_controller(config.harmonics, vector)
  results = replicates.evaluate(controller.make(), config.target_velocity,
                                replicates.REPORT, config.steps, config.skip)
  rows = tables.results_table(
      [{'replicate': r, **res.as_row(controller=controller.spec)}
       for r, res in enumerate(results)], leading=('replicate',))
  tables.write_table(rows, os.path.join(out_dir, REPORT_ROWS))
  summary = {
      'spec': controller.spec, 'feasible_in_search': bool(feasible[pick]),
      'search': {'velocity_mps': float(velocity[pick]),
                 'power_w': float(power[pick]), 'f': float(f[pick]),
                 'evaluations': int(len(f))},
      'report': {name: replicates.figure_intervals(
          rows[name].to_numpy(float)) for name in (
              'velocity_mps', 'authors_velocity_mps', 'power_w',
              'p_over_floor')},
      'confirmation': confirmation,
      'report_replicates': replicates.REPORT.as_dict(),
      'config': config.settings()}
  fileio.write_json(os.path.join(out_dir, RESULT), summary)
  return summary
