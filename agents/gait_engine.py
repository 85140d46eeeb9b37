"""Batched evaluation of gait-equation parameter sets, closed loop, in C threads.

The authors' gait steers with the head's heading error, so it cannot be fed
to `mujoco.rollout` as an open-loop control sequence. The engine runs the
suite's one batched step, `snake_suite.core.Core`, with the gait as the
policy: one copy per parameter set (`Core.replicas`: the environment's own
compiled `MjModel`, every set starting from the environment's state after
`reset()`), stepped one control step at a time, the physics substeps in
`mj_step` calls on a pool of threads (MuJoCo releases the GIL), and between
steps numpy computes every set's action at once (`gait.actions`) from the
core's heading-error observation. The velocities and power are the core's
`State.metrics`, so they are the task's: the dm_env engine agrees to
rounding (tested: 1e-9 relative; the reset state is copied, not rebuilt).
A set whose simulation trips a MuJoCo instability warning stops there and
is flagged `diverged` with NaN figures; the rest of the batch goes on.
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import hashlib
import json
import os
import pathlib
from typing import Mapping

import mujoco
import numpy as np
import pandas as pd
import tqdm
from mujoco import rollout as mj_rollout

from snake_suite import core
from snake_suite.agents import gait
from snake_suite.protocol import evaluation, replicates, tables
from snake_suite.utils import fileio, locks, timing

__all__ = ['DEFAULT_THREADS', 'DEFAULT_CHUNK', 'CONTROLLER', 'BatchedEngine',
    'parameter_arrays', 'bench_params', 'benchmark', 'evaluate_replicates']

DEFAULT_THREADS = 2  # the cores of the reference machine.
DEFAULT_CHUNK = 32  # parameter sets simulated side by side.
CONTROLLER = 'gait_equation'  # `controller` column of the rows.
# Grid sets the benchmark draws from, reproducibly.
_BENCH_SEED = 0


# Options that only set the initial state: every set starts from the draw
# of the engine's seed, exactly as `evaluation.evaluate(seed=...)` does for
# one set (its one episode is the environment's first). The replicates of
# the protocol (`protocol.replicates`) are one engine per seed.
_INITIAL_STATE = ('initial_joint_noise', 'initial_heading')


def _check_engine_options(task) -> None:
  """Refuses task options the engine would silently get wrong.

  Fixed friction, mass or damping values and damage from step 0 are part
  of the first episode's model, which every set shares, and the initial
  perturbations are the seed's first draw, shared likewise; a range of a
  model constant or damage at a later step is not.

  Raises:
    ValueError: Naming the option, and what runs it instead.
  """
  options = getattr(task, 'robustness_options', None) or {}
  bad = [name for name, value in options.items() if value is not None and (
      name not in _INITIAL_STATE and isinstance(value, tuple) and name != (
          'damaged_joints'))]
  if any(d.from_step > 0 for d in options.get('damaged_joints') or ()):
    bad.append('damaged_joints (from_step > 0)')
  if bad:
    raise ValueError(
        f'the batched gait engine cannot run {sorted(bad)}: it steps every '
        "set from the first episode's model; use fixed values, or evaluate "
        'sets one by one with evaluation.evaluate.')


class BatchedEngine:
  """Evaluates many gait parameter sets with the protocol, in parallel."""

  def __init__(self, nthread: int = DEFAULT_THREADS,
               steps: int = evaluation.EPISODE_STEPS,
               skip: int = evaluation.SKIP_STEPS, seed: int = 0,
               task_kwargs: Mapping | None = None,
               chunk_size: int = DEFAULT_CHUNK,
               target_velocity: float | None = None,
               convention: str = gait.DEFAULT_CONVENTION):
    """Loads the protocol's environment and takes its model and state.

    Args:
      nthread: Threads stepping the physics (1 runs on the calling thread).
      steps: Control steps per episode.
      skip: Leading steps left out of the figures.
      seed: Environment seed, as in `evaluation.evaluate`.
      task_kwargs: Task or snake constants, as in `evaluation.evaluate`.
      chunk_size: Parameter sets simulated side by side.
      target_velocity: Recorded in the rows as in `evaluation.evaluate`
        (gaits ignore it).
      convention: The gait equation's convention (`gait.CONVENTIONS`).

    Raises:
      ValueError: Invalid steps/skip/nthread/chunk_size, convention or task
        arguments.
    """
    evaluation.check_protocol(steps, skip)
    gait.check_convention(convention)
    for name, value in (('nthread', nthread), ('chunk_size', chunk_size)):
      if not isinstance(value, (int, np.integer)) or value < 1:
        raise ValueError(f'{name} must be an integer >= 1, got {value!r}.')
    self._env = evaluation.make_environment(target_velocity, steps, seed,
                                            task_kwargs)
    self._env.reset()
    _check_engine_options(self._env.task)
    self._model = self._env.physics.model.ptr  # the env's compiled model.
    # One core per batch size, made on first use (`_core`).
    self._cores: dict[int, core.Core] = {}
    self._reference = core.Core.replicas(self._env, 1)
    self._config = self._env.task.snake.config
    self._constants = evaluation.protocol_constants(self._env)
    self._n_substeps = self._env.task.physics_steps_per_control_step
    self._dt = self._constants.control_timestep_s
    self._nthread = int(nthread)
    self._pool = (concurrent.futures.ThreadPoolExecutor(self._nthread)
                  if self._nthread > 1 else None)
    self._steps, self._skip, self._seed = steps, skip, seed
    self._chunk_size = int(chunk_size)
    self._convention = convention
    self._target = self._env.task.target_velocity
    self._closed = False

  # --- Properties ------------------------------------------------------------

  @property
  def model(self) -> mujoco.MjModel:
    return self._model

  @property
  def initial_state(self) -> np.ndarray:
    """Every set's start: the environment's mjSTATE_FULLPHYSICS."""
    return self._reference.initial_state

  @property
  def initial_warmstart(self) -> np.ndarray:
    return self._reference.initial_warmstart

  @property
  def n_substeps(self) -> int:
    return self._n_substeps

  @property
  def nthread(self) -> int:
    return self._nthread

  @property
  def steps(self) -> int:
    return self._steps

  @property
  def skip(self) -> int:
    return self._skip

  @property
  def chunk_size(self) -> int:
    return self._chunk_size

  @property
  def convention(self) -> str:
    return self._convention

  @property
  def constants(self) -> evaluation.ProtocolConstants:
    return self._constants

  @property
  def config(self):
    """The simulated snake's `SnakeConfig`."""
    return self._config

  def close(self) -> None:
    """Stops the thread pool and frees the simulation data."""
    if self._pool is not None:
      self._pool.shutdown()
      self._pool = None
    self._cores = {}
    self._closed = True

  def __enter__(self):
    return self

  def __exit__(self, *exc_info):
    self.close()

  # --- Simulation ------------------------------------------------------------

  def _core(self, batch: int) -> core.Core:
    """The core of `batch` sets (kept for the next chunk of that size)."""
    if batch not in self._cores:
      self._cores[batch] = core.Core.replicas(self._env, batch)
    return self._cores[batch]

  def simulate(self, params: Mapping[str, np.ndarray]):
    """Runs one batch of parameter sets; the per-step data of the protocol.

    Args:
      params: The four `gait.PARAMETERS`, validated arrays of shape (batch,).

    Returns:
      (velocity (batch, steps) m/s, head_progress (batch, steps) m/s,
      joint_power (batch, steps, n_joints) W, diverged (batch,) bool,
      authors_velocity (batch, steps) m/s: the authors' reading, see
      `snake_suite.tasks.snake`).
    """
    if self._closed:
      raise RuntimeError('BatchedEngine.simulate called after close().')
    batch = int(np.size(params['omega']))
    stepper = self._core(batch)
    n_joints, steps = self._config.n_joints, self._steps
    velocity = np.full((batch, steps), np.nan)
    head_progress = np.full((batch, steps), np.nan)
    authors_velocity = np.full((batch, steps), np.nan)
    joint_power = np.full((batch, steps, n_joints), np.nan)
    alive = np.ones(batch, dtype=bool)
    slices = [range(lo, hi) for lo, hi in _split(batch, self._nthread)]

    def run(function) -> None:
      if self._pool is None:
        function(range(batch))
      else:
        list(self._pool.map(function, slices))

    state = stepper.reset()
    for k in range(steps):
      # The gait steers with the heading error observed after the last
      # step (at reset, with the target placed then).
      actions = gait.actions(
          params, k, state.observation['heading_error'][:, 0],
          convention=self._convention, n_joints=n_joints,
          ctrl_range=self._config.ctrl_range)
      state = stepper.step(state, actions, run=run, active=alive)
      metrics = state.metrics
      alive &= ~metrics['instability']
      velocity[alive, k] = metrics['velocity'][alive]
      head_progress[alive, k] = metrics['head_progress'][alive]
      authors_velocity[alive, k] = metrics['authors_velocity'][alive]
      joint_power[alive, k] = metrics['joint_power'][alive]
      if not alive.any():
        break
    return velocity, head_progress, joint_power, ~alive, authors_velocity

  def evaluate(self, params: pd.DataFrame | Mapping, *,
               allow_out_of_range: bool = False) -> pd.DataFrame:
    """Protocol figures for gait parameter sets, one row each.

    Args:
      params: Parameter sets: a DataFrame or mapping with the
        `gait.PARAMETER_COLUMNS` columns (omega, y, amplitude_deg,
        lambda_deg), equal lengths.
      allow_out_of_range: Accept values outside the convention's ranges.

    Returns:
      The parameter columns and `convention`, then the result columns, in
      input order.

    Raises:
      ValueError: Missing or invalid parameters.
    """
    columns = parameter_arrays(params)
    check = gait.check_parameters(**columns, convention=self._convention,
                                  allow_out_of_range=allow_out_of_range)
    flat = {k: np.ravel(v) for k, v in check.items()}
    n_sets = len(flat['omega'])
    frames = []
    for start in range(0, n_sets, self._chunk_size):
      chunk = {k: v[start:start + self._chunk_size] for k, v in flat.items()}
      velocity, progress, joint_power, diverged, authors = self.simulate(
          chunk)
      figures = evaluation.summarise(velocity, joint_power, self._skip,
                                     self._constants, progress, authors)
      frames.append(pd.DataFrame(
          {k: np.where(diverged, np.nan, v) for k, v in figures.items()}
      ).assign(diverged=diverged))
    table = pd.DataFrame({gait.PARAMETER_COLUMNS[k]: v
                          for k, v in flat.items()})
    table['convention'] = self._convention
    if not frames:
      return pd.concat([table, pd.DataFrame(
          columns=evaluation.result_columns(self._constants.n_joints))],
          axis=1)
    results = pd.concat(frames, ignore_index=True)
    results.insert(0, 'controller', CONTROLLER)
    results['target_velocity_mps'] = self._target
    results['steps'], results['skip'], results['seed'] = (
        self._steps, self._skip, self._seed)
    return pd.concat([table, results], axis=1)


REPLICATE_TABLE = 'replicate_seed{seed}.csv.gz'  # one per seed, atomic.
REPLICATE_SETTINGS = 'replicates.json'


def evaluate_replicates(params: pd.DataFrame | Mapping,
                        replicate_set: replicates.Replicates = (
                            replicates.REPORT), *,
                        steps: int = evaluation.EPISODE_STEPS,
                        skip: int = evaluation.SKIP_STEPS,
                        nthread: int = DEFAULT_THREADS,
                        task_kwargs: Mapping | None = None,
                        chunk_size: int = DEFAULT_CHUNK,
                        out_dir: str | os.PathLike | None = None,
                        allow_out_of_range: bool = False,
                        progress: bool = False) -> pd.DataFrame:
  """Every parameter set on every replicate of the protocol.

  One engine per replicate seed: its sets all start from that seed's
  perturbed state, so row (set, seed) equals `evaluation.evaluate` of that
  set with that seed and the replicates' task options.

  Args:
    params: Gait parameter sets, as `BatchedEngine.evaluate` takes them.
    replicate_set: The seeds and perturbation (`protocol.replicates`).
    steps, skip, nthread, task_kwargs, chunk_size: As `BatchedEngine`.
    out_dir: If given, each seed's rows are written there atomically
      (`replicate_seed<S>.csv.gz`) and a rerun with the same sets and
      settings reuses them: a killed run loses at most the seed in flight.
      One process per folder (`locks.folder_lock`).
    allow_out_of_range: As `BatchedEngine.evaluate`.
    progress: Show a progress bar over the seeds.

  Returns:
    The rows of all seeds, seed by seed, each with `replicate` (0..k-1)
    beside its `seed`.

  Raises:
    ValueError: Invalid arguments, or `out_dir` holds a run with other
      sets or settings (named).
  """
  columns = parameter_arrays(params)
  table = pd.DataFrame({gait.PARAMETER_COLUMNS[k]: v
                        for k, v in columns.items()})
  kwargs = replicate_set.task_kwargs(task_kwargs)
  if not len(table):  # nothing to simulate (an empty envelope, say).
    return pd.DataFrame(columns=['replicate', *table.columns, 'convention',
                                 *evaluation.RESULT_COLUMNS])
  settings = {'replicates': replicate_set.as_dict(), 'steps': steps,
              'skip': skip, 'task_kwargs': kwargs,
              'sets_sha256': hashlib.sha256(pd.util.hash_pandas_object(
                  table, index=False).to_numpy().tobytes()).hexdigest()}
  folder = None if out_dir is None else pathlib.Path(out_dir)
  lock = (contextlib.nullcontext() if folder is None
          else locks.folder_lock(folder))
  frames = []
  with lock:
    if folder is not None:
      _check_replicate_settings(folder, settings)
    for r, seed in enumerate(tqdm.tqdm(replicate_set.seeds,
                                       desc='replicates',
                                       unit='seed', disable=not progress)):
      path = (None if folder is None
              else folder / REPLICATE_TABLE.format(seed=seed))
      if path is not None and path.exists():
        rows = tables.read_table(path, tables.RESULTS_REQUIRED,
                                 kind='replicate table')
      else:
        with BatchedEngine(nthread=nthread, steps=steps, skip=skip,
                           seed=seed, task_kwargs=kwargs,
                           chunk_size=chunk_size) as engine:
          rows = engine.evaluate(table,
                                 allow_out_of_range=allow_out_of_range)
        rows.insert(0, 'replicate', r)
        if path is not None:
          tables.write_table(rows, path)
      frames.append(rows)
  return pd.concat(frames, ignore_index=True)


def _check_replicate_settings(folder: pathlib.Path, settings: dict) -> None:
  """Writes the run's settings, or refuses a folder holding another run's."""
  path = folder / REPLICATE_SETTINGS
  text = json.dumps(settings, indent=2, sort_keys=True) + '\n'
  if not path.exists():
    fileio.write_text(path, text)
    return
  try:
    stored = json.loads(path.read_text())
  except (OSError, ValueError) as e:
    raise ValueError(f'{path} is not readable ({e}); restore it or use a '
                     'new folder.') from None
  if stored != json.loads(text):
    changed = sorted(k for k in set(stored) | set(settings)
                     if stored.get(k) != json.loads(text).get(k))
    raise ValueError(f'{folder} holds a replicate run with other '
                     f'{", ".join(changed)}; use a new folder or the same '
                     'sets and settings.')


def _split(n: int, parts: int) -> list[tuple[int, int]]:
  """`parts` contiguous, nearly equal [lo, hi) ranges covering range(n)."""
  edges = np.linspace(0, n, min(parts, max(n, 1)) + 1).round().astype(int)
  return [(int(lo), int(hi)) for lo, hi in zip(edges[:-1], edges[1:])]


def parameter_arrays(params: pd.DataFrame | Mapping) -> dict[str, np.ndarray]:
  """The four gait parameters from table columns or keyword names."""
  result = {}
  for name, column in gait.PARAMETER_COLUMNS.items():
    if column in params:
      result[name] = np.asarray(params[column], dtype=np.float64)
    elif name in params:
      result[name] = np.asarray(params[name], dtype=np.float64)
    else:
      raise ValueError(f'parameter sets lack {column!r} (or {name!r}).')
  return result


# --- Benchmark ---------------------------------------------------------------

def bench_params(n_sets: int,
                 convention: str = gait.DEFAULT_CONVENTION) -> pd.DataFrame:
  """A reproducible random sample of the convention's grid."""
  rng = np.random.default_rng(_BENCH_SEED)
  return pd.DataFrame({gait.PARAMETER_COLUMNS[k]: rng.choice(v, n_sets)
                       for k, v in gait.GRID_VALUES[convention].items()})


def benchmark(n_sets: int = 32, steps: int = evaluation.EPISODE_STEPS,
              repeats: int = 2, chunk_size: int = DEFAULT_CHUNK,
              task_kwargs: Mapping | None = None) -> dict:
  """Times the engine at 1 and 2 threads and a bare rollout, side by side.

  The bare `mujoco.rollout` gets the same model, initial state, number of
  sets and substeps, with open-loop controls built beforehand (the
  closed-loop gait's, steering bias left out) and no figures computed: the
  simulation alone, so engine / bare measures everything the engine adds.
  Each figure is the best of `repeats`, interleaved, to be fair under load.

  Returns:
    A dict of sets/s and ratios, plus the extrapolated full-grid minutes.
  """
  params = bench_params(n_sets)
  engines = {n: BatchedEngine(nthread=n, steps=steps, skip=0,
                              chunk_size=chunk_size, task_kwargs=task_kwargs)
             for n in (1, 2)}
  reference = engines[2]
  config = reference.config
  arrays = gait.check_parameters(**parameter_arrays(params))
  ctrl = np.stack([config.action_to_ctrl(gait.actions(
      arrays, k, 0.0, n_joints=config.n_joints, ctrl_range=config.ctrl_range))
                   for k in range(steps)], axis=1)
  control = np.ascontiguousarray(
      np.repeat(ctrl, reference.n_substeps, axis=1))
  model = reference.model
  state0 = np.tile(reference.initial_state, (n_sets, 1))
  warmstart0 = np.tile(reference.initial_warmstart, (n_sets, 1))
  bare_pool = mj_rollout.Rollout(nthread=2)
  bare_data = [mujoco.MjData(model) for _ in range(2)]
  state = np.empty((n_sets, control.shape[1], len(reference.initial_state)))
  sensordata = np.empty((n_sets, control.shape[1], model.nsensordata))

  def bare():
    bare_pool.rollout(model, bare_data, state0, control,
                      initial_warmstart=warmstart0, state=state,
                      sensordata=sensordata)

  runs = {'engine_1': lambda: engines[1].evaluate(params),
          'engine_2': lambda: engines[2].evaluate(params), 'bare_2': bare}
  wall = dict.fromkeys(runs, np.inf)
  cpu = dict.fromkeys(runs, np.inf)
  for _ in range(repeats):  # interleaved, so that load hits all alike.
    for name, run in runs.items():
      w, c = timing.timed(run)
      wall[name], cpu[name] = min(wall[name], w), min(cpu[name], c)
  bare_pool.close()
  for engine in engines.values():
    engine.close()
  rate = {k: n_sets / v for k, v in wall.items()}
  grid_sets = int(np.prod([len(v) for v in gait.TABLE1_VALUES.values()]))
  substeps = steps * reference.n_substeps
  return {
      'n_sets': n_sets, 'steps': steps, 'repeats': repeats,
      'sets_per_s_engine_1_thread': rate['engine_1'],
      'sets_per_s_engine_2_threads': rate['engine_2'],
      'sets_per_s_bare_rollout_2_threads': rate['bare_2'],
      'physics_steps_per_s_engine_2_threads': rate['engine_2'] * substeps,
      'speedup_2_vs_1_thread': rate['engine_2'] / rate['engine_1'],
      'engine_vs_bare_rollout': rate['engine_2'] / rate['bare_2'],
      'cpu_s_per_set_engine_2_threads': cpu['engine_2'] / n_sets,
      'full_grid_minutes_2_threads':
          grid_sets * steps / evaluation.EPISODE_STEPS / rate['engine_2'] / 60,
      # Other processes on the machine distort every ratio: report them.
      'load_average_1min_at_end': os.getloadavg()[0],
  }

