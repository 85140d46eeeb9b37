"""Grid search over the paper's Table 1, resumable, local or on Ray.

    snake-suite grid-search --out runs/grid

evaluates the 12 x 4 x 15 x 9 = 6480 gait-equation parameter sets with the
shared protocol (1000 steps, 200 skipped) through the batched engine.

Resuming: the output folder holds `manifest.json` (the settings) and one
CSV per finished chunk of parameter sets under `chunks/`, each written to a
temporary name and renamed, so a file exists only once complete. Killed at
any moment and run again with the same arguments, the search skips the
finished chunks; with different settings in the same folder it refuses.
A finished chunk is checked before it is trusted (it reads, holds its
chunk's sets with the expected columns, and its non-diverged rows have
finite figures); one that fails, say truncated or overwritten by a disk or
copy error, is recomputed with a warning naming the file and the reason.
When every chunk is there it writes `grid_results.csv`, the chunks in
order: the same bytes as an uninterrupted run, since each set's simulation
depends on its parameters only (not on its chunk, thread or executor).
One run per folder at a time: the run holds the folder's lock
(`snake_suite.utils.locks`), and a second process is refused at once.

Executors (`--executor`): `local` runs the chunks one after another on the
engine's rollout threads; `ray` fans them out as Ray tasks (one engine per
worker process, one thread each) on a running cluster (`--address`) or a
local instance. Ray does the scheduling. This module's executors also serve
`bayesopt`.
"""

from __future__ import annotations

import datetime
import itertools
import json
import os
import socket
import time
import warnings
from typing import Any, Callable, Iterator, Mapping, Sequence

import mujoco
import numpy as np
import pandas as pd
import tqdm

import snake_suite
from snake_suite.agents import gait, gait_engine
from snake_suite.protocol import evaluation, tables
from snake_suite.utils import fileio, locks

MANIFEST = 'manifest.json'
RUN_LOG = 'runs.json'  # one entry per invocation: wall time, work done.
CHUNK_FOLDER = 'chunks'
GRID_TABLE = 'grid_results.csv'
GRID_KIND = 'grid_search'
EXECUTORS = ('local', 'ray')
_CHUNK_NAME = 'chunk_{:05d}.csv'
_ENGINE_CACHE: dict[str, gait_engine.BatchedEngine] = {}  # per Ray worker.


# --- Files -------------------------------------------------------------------

def _normalised(settings: Mapping) -> dict:
  """Settings as they read back from JSON (tuples become lists)."""
  return json.loads(json.dumps(settings, sort_keys=True))


def claim_folder(out_dir: str, kind: str, settings: Mapping) -> bool:
  """Creates or checks the folder's manifest.

  Returns:
    True if the folder already held a run with these settings.

  Raises:
    ValueError: The folder holds a run of another kind or other settings,
      or its manifest or run log is corrupt.
  """
  os.makedirs(out_dir, exist_ok=True)
  path = os.path.join(out_dir, MANIFEST)
  wanted = {'kind': kind, 'settings': _normalised(settings)}
  if os.path.exists(os.path.join(out_dir, RUN_LOG)):
    read_run_log(out_dir)  # corrupt: say so now, not after the run.
  if not os.path.exists(path):
    # The run log may predate the manifest, and the lock is ours.
    if any(name not in (RUN_LOG, locks.LOCK_FILE)
           for name in os.listdir(out_dir)):
      raise ValueError(f'{out_dir} is not empty and has no {MANIFEST}; '
                       'choose an empty or new folder.')
    fileio.write_json(path, {**wanted, 'snake_suite_version':
                      snake_suite.__version__})
    return False
  found = fileio.read_json(path)
  if not isinstance(found, dict):
    raise ValueError(f'{path} is not a run manifest (a JSON object); it is '
                     'corrupt: delete it or restore it.')
  if found.get('kind') != kind:
    raise ValueError(f'{out_dir} holds a {found.get("kind")!r} run, not '
                     f'{kind!r}; choose another --out.')
  old, new = found.get('settings', {}), wanted['settings']
  changed = sorted(k for k in set(old) | set(new) if old.get(k) != new.get(k))
  if changed:
    details = '; '.join(f'{k}: {old.get(k)!r} there, {new.get(k)!r} now'
                        for k in changed)
    raise ValueError(f'{out_dir} holds a run with other settings ({details}). '
                     'Rerun with the same arguments to resume, or use another '
                     '--out.')
  return True


def log_run(out_dir: str, entry: Mapping) -> None:
  """Appends one invocation's record to the folder's run log."""
  path = os.path.join(out_dir, RUN_LOG)
  entries = read_run_log(out_dir) if os.path.exists(path) else []
  fileio.write_json(path, entries + [dict(entry)])


def read_run_log(out_dir: str) -> list[dict]:
  """The folder's run log.

  Raises:
    ValueError: The log is corrupt (named): appending to it would lose it.
  """
  path = os.path.join(out_dir, RUN_LOG)
  entries = fileio.read_json(path)
  if not isinstance(entries, list):
    raise ValueError(f'{path} is not a run log (a JSON list); it is '
                     'corrupt: delete it or restore it.')
  return entries


# --- Executors ---------------------------------------------------------------

def evaluate_chunk(params: pd.DataFrame, engine_kwargs: Mapping
                   ) -> pd.DataFrame:
  """Evaluates one chunk with an engine cached per process (Ray workers)."""
  key = json.dumps(_normalised(engine_kwargs), sort_keys=True)
  if key not in _ENGINE_CACHE:
    _ENGINE_CACHE[key] = gait_engine.BatchedEngine(**engine_kwargs)
  return _ENGINE_CACHE[key].evaluate(params)


class LocalExecutor:
  """Chunks one after another on one engine's rollout threads."""

  # The engine's threads share out a chunk's sets: one chunk at a time.
  parallelism = 1

  def __init__(self, engine_kwargs: Mapping, nthread: int):
    self._engine = gait_engine.BatchedEngine(nthread=nthread, **engine_kwargs)

  def map(self, chunks: Sequence[pd.DataFrame]
          ) -> Iterator[tuple[int, pd.DataFrame]]:
    """Yields (index, result table) per chunk, in order."""
    for i, params in enumerate(chunks):
      yield i, self._engine.evaluate(params)

  def close(self) -> None:
    self._engine.close()


class RayExecutor:
  """Chunks as Ray tasks; yields them as they finish."""

  # Seconds to wait for a cluster's port to answer. `ray.init` itself
  # retries an unreachable cluster for minutes without a word.
  CONNECT_TIMEOUT_S = 5.0

  def __init__(self, engine_kwargs: Mapping, address: str | None = None,
               num_cpus: int | None = None,
               function: Callable[[Any, Mapping], Any] | None = None):
    """Connects to `address`, or starts a local Ray instance.

    Each chunk runs as `function(chunk, engine_kwargs)` with nthread 1
    (default `evaluate_chunk`: gait-equation sets on a cached engine); a
    module-level function, so that Ray can ship it by reference.

    Raises:
      ValueError: Ray is not installed, or nothing answers at `address`
        within `CONNECT_TIMEOUT_S` (the message names it).
    """
    try:  # local: Ray is optional (the `ray` extra).
      import ray
    except ImportError as e:
      raise ValueError("--executor ray needs Ray: pip install "
                       "'snake-suite[ray]'.") from e
    self._ray = ray
    self._started = not ray.is_initialized()
    if self._started:
      if address:
        self.check_address(address, self.CONNECT_TIMEOUT_S)
      ray.init(address=address, num_cpus=None if address else num_cpus,
               include_dashboard=False, log_to_driver=False)
    # One rollout thread per task: Ray spreads tasks over the CPUs.
    self._engine_kwargs = {**engine_kwargs, 'nthread': 1}
    self._remote = ray.remote(num_cpus=1)(function or evaluate_chunk)

  @staticmethod
  def check_address(address: str, timeout: float = CONNECT_TIMEOUT_S
                    ) -> None:
    """Raises ValueError unless a server answers at a HOST:PORT address.

    `address` is a cluster's GCS address (`HOST:PORT`, what `ray start
    --head` prints) or a Ray Client one (`ray://HOST:PORT`); 'auto' and
    'local' are left to Ray, which fails fast on them.
    """
    hostport = address.strip()
    scheme, sep, rest = hostport.partition('://')
    if sep:
      hostport = rest
    if hostport in ('auto', 'local'):
      return
    host, sep, port_text = hostport.rstrip('/').rpartition(':')
    host = host.strip('[]')  # [::1]:6379
    try:
      port = int(port_text)
    except ValueError:
      port = -1
    if not sep or not host or not 0 < port < 65536:
      raise ValueError(f'--address {address!r} is not a Ray address: give '
                       "HOST:PORT (or ray://HOST:PORT, 'auto').")
    try:
      with socket.create_connection((host, port), timeout=timeout):
        pass
    except OSError as e:
      reason = ('timed out' if isinstance(e, TimeoutError) else
                e.strerror or str(e) or type(e).__name__)
      raise ValueError(f'cannot reach a Ray cluster at --address {address} '
                       f'({reason}, waited up to {timeout:g} s): is its head '
                       'running (`ray start --head`) and the address right? '
                       'Leave --address out to start a local Ray '
                       'instance.') from None

  @property
  def parallelism(self) -> int:
    """Tasks that run at once: the cluster's CPUs."""
    return max(1, int(self._ray.cluster_resources().get('CPU', 1)))

  def map(self, chunks: Sequence[Any]) -> Iterator[tuple[int, Any]]:
    """Yields (index, result) per chunk, as they finish."""
    kwargs = self._ray.put(self._engine_kwargs)
    pending = {self._remote.remote(params, kwargs): i
               for i, params in enumerate(chunks)}
    while pending:
      done, _ = self._ray.wait(list(pending), num_returns=1)
      for ref in done:
        yield pending.pop(ref), self._ray.get(ref)

  def close(self) -> None:
    if self._started:
      self._ray.shutdown()


def run_batch(runner, params: pd.DataFrame) -> pd.DataFrame:
  """Evaluates a batch of sets, split over the executor, in input order."""
  n_chunks = min(len(params), runner.parallelism)
  bounds = np.linspace(0, len(params), n_chunks + 1).astype(int)
  chunks = [params.iloc[a:b].reset_index(drop=True)
            for a, b in zip(bounds[:-1], bounds[1:])]
  tables = dict(runner.map(chunks))
  return pd.concat([tables[i] for i in range(len(chunks))],
                   ignore_index=True)


def check_executor(name: str, address: str | None = None) -> None:
  """Raises ValueError for an unknown executor or an address it would ignore.

  Called before any work: the local executor connects nowhere, so an
  `--address` given with it would be silently dropped (the user meant a
  cluster and would get a local run).
  """
  if name not in EXECUTORS:
    raise ValueError(f'executor must be one of {EXECUTORS}, got {name!r}.')
  if address is not None and name != 'ray':
    raise ValueError(f'--address {address} is for --executor ray; the '
                     f'{name} executor connects to no cluster: add '
                     '--executor ray, or drop --address.')


def check_claimed(out_dir: str) -> None:
  """Raises ValueError if `out_dir` lost its manifest during the run.

  The folder was deleted or emptied under the run (the writers would
  recreate it, holding only the files written since): nothing before is
  saved, and saying "partial run saved" would be false.
  """
  if not os.path.isfile(os.path.join(out_dir, MANIFEST)):
    raise ValueError(f'{out_dir} was deleted or emptied while the run was '
                     f'going (its {MANIFEST} is gone): the work done so far '
                     'is lost, not saved; rerun into an empty or new folder.')


def make_executor(name: str, engine_kwargs: Mapping, nthread: int,
                  address: str | None = None):
  """A LocalExecutor or RayExecutor (Ray gets `nthread` CPUs if local)."""
  check_executor(name, address)
  if name == 'local':
    return LocalExecutor(engine_kwargs, nthread)
  if name == 'ray':
    return RayExecutor(engine_kwargs, address=address, num_cpus=nthread)
  raise ValueError(f'executor must be one of {EXECUTORS}, got {name!r}.')


# --- Grid search -------------------------------------------------------------

def parameter_grid(values: Mapping[str, Sequence[float]] = gait.TABLE1_VALUES
                   ) -> pd.DataFrame:
  """The Cartesian product of the parameter values, omega slowest.

  Returns:
    Columns `grid_index` and the `gait.PARAMETER_COLUMNS`.
  """
  missing = set(gait.PARAMETERS) - set(values)
  if missing:
    raise ValueError(f'grid values lack {sorted(missing)}.')
  rows = itertools.product(*(values[name] for name in gait.PARAMETERS))
  table = pd.DataFrame(list(rows), columns=[
      gait.PARAMETER_COLUMNS[name] for name in gait.PARAMETERS], dtype=float)
  table.insert(0, 'grid_index', np.arange(len(table)))
  return table


def grid_settings(values: Mapping[str, Sequence[float]], steps: int,
                  skip: int, seed: int, chunk_size: int,
                  task_kwargs: Mapping | None,
                  convention: str = gait.DEFAULT_CONVENTION) -> dict:
  """Everything the results depend on: a rerun must match it to resume."""
  return {'values': {k: [float(x) for x in values[k]] for k in gait.PARAMETERS},
          'convention': convention,
          'steps': steps, 'skip': skip, 'seed': seed,
          'chunk_size': chunk_size, 'task_kwargs': dict(task_kwargs or {}),
          'mujoco_version': mujoco.__version__,
          'model_sha256': model_sha256(steps, seed, task_kwargs)}


def model_sha256(steps: int, seed: int, task_kwargs: Mapping | None) -> str:
  """Fingerprint of the robot the protocol's environment builds."""
  env = evaluation.make_environment(None, steps, seed, task_kwargs)
  return evaluation.model_fingerprint(env)


def chunk_path(out_dir: str, index: int) -> str:
  return os.path.join(out_dir, CHUNK_FOLDER, _CHUNK_NAME.format(index))


def utc_now() -> str:
  return datetime.datetime.now(datetime.timezone.utc).isoformat(
      timespec='seconds')


def grid_search(out_dir: str, *,
                values: Mapping[str, Sequence[float]] | None = None,
                convention: str = gait.DEFAULT_CONVENTION,
                steps: int = evaluation.EPISODE_STEPS,
                skip: int = evaluation.SKIP_STEPS, seed: int = 0,
                chunk_size: int = gait_engine.DEFAULT_CHUNK,
                nthread: int = gait_engine.DEFAULT_THREADS,
                executor: str = 'local', address: str | None = None,
                task_kwargs: Mapping | None = None, progress: bool = True,
                max_chunks: int | None = None) -> pd.DataFrame | None:
  """Runs (or resumes) a grid search into `out_dir`.

  Args:
    out_dir: The run's folder (see the module docstring for its layout).
    values: Parameter values per name in `gait.PARAMETERS`; None: the
      convention's grid (`gait.GRID_VALUES`, the authors' Table 1 by
      default).
    convention: The gait equation's convention (`gait.CONVENTIONS`).
    steps, skip, seed: The protocol.
    chunk_size: Parameter sets per chunk file (and per rollout call).
    nthread: Rollout threads (local) or CPUs of a local Ray instance.
    executor: 'local' or 'ray'.
    address: A running Ray cluster's address (ray only).
    task_kwargs: Task or snake constants.
    progress: Show a tqdm bar (sets done, sets/s, ETA).
    max_chunks: Stop after computing this many chunks (None: all); for
      tests and for splitting a run over sessions.

  Returns:
    The full results table once every chunk is done, else None.

  Raises:
    ValueError: Bad arguments, or `out_dir` holds a different run.
    locks.FolderLockedError: Another process is running in `out_dir` (a
      ValueError).
  """
  evaluation.check_protocol(steps, skip)
  check_executor(executor, address)
  if chunk_size < 1:
    raise ValueError(f'chunk_size must be >= 1, got {chunk_size}.')
  gait.check_convention(convention)
  if values is None:
    values = gait.GRID_VALUES[convention]
  grid = parameter_grid(values)
  gait.check_parameters(**gait_engine.parameter_arrays(grid),
                        convention=convention)
  settings = grid_settings(values, steps, skip, seed, chunk_size, task_kwargs,
                           convention)
  n_joints = evaluation.protocol_constants(evaluation.make_environment(
      None, steps, seed, task_kwargs)).n_joints
  with locks.folder_lock(out_dir):
    claim_folder(out_dir, GRID_KIND, settings)
    return _run_grid(out_dir, grid, chunk_columns(n_joints), {
        'steps': steps, 'skip': skip, 'seed': seed, 'chunk_size': chunk_size,
        'convention': convention, 'task_kwargs': dict(task_kwargs or {})},
        nthread=nthread, executor=executor, address=address,
        progress=progress, max_chunks=max_chunks)


def _run_grid(out_dir: str, grid: pd.DataFrame, columns: Sequence[str],
              engine_kwargs: Mapping, *, nthread: int, executor: str,
              address: str | None, progress: bool, max_chunks: int | None
              ) -> pd.DataFrame | None:
  """`grid_search` in a claimed folder whose lock this process holds."""
  chunk_size = engine_kwargs['chunk_size']
  os.makedirs(os.path.join(out_dir, CHUNK_FOLDER), exist_ok=True)
  fileio.remove_torn_writes(os.path.join(out_dir, CHUNK_FOLDER))
  chunks = [grid.iloc[i:i + chunk_size].reset_index(drop=True)
            for i in range(0, len(grid), chunk_size)]
  todo = []
  for i, chunk in enumerate(chunks):
    path = chunk_path(out_dir, i)
    if not os.path.exists(path):
      todo.append(i)
      continue
    problem = chunk_problem(path, chunk, columns)
    if problem is not None:
      # Deleted now, so that a run stopped before recomputing it (say by
      # max_chunks) does not report the grid as complete.
      warnings.warn(f'{path}: {problem}; recomputing it.', stacklevel=3)
      os.remove(path)
      todo.append(i)
  done_sets = len(grid) - sum(len(chunks[i]) for i in todo)
  if max_chunks is not None:
    todo = todo[:max_chunks]
  started, start_time = utc_now(), time.perf_counter()
  if todo:
    runner = make_executor(executor, engine_kwargs, nthread, address)
    bar = tqdm.tqdm(total=len(grid), initial=done_sets, unit='set',
                    desc='grid search', disable=not progress, smoothing=0.1)
    try:
      for k, table in runner.map([chunks[i] for i in todo]):
        table.insert(0, 'grid_index', chunks[todo[k]]['grid_index'].to_numpy())
        check_claimed(out_dir)  # else the write would recreate the folder.
        tables.write_table(table, chunk_path(out_dir, todo[k]))
        bar.update(len(table))
    finally:
      bar.close()
      runner.close()
  check_claimed(out_dir)
  log_run(out_dir, {'started': started, 'wall_s':
                    time.perf_counter() - start_time,
                    'chunks_computed': len(todo), 'executor': executor,
                    'nthread': nthread,
                    # Other work on the machine slows the run: keep a trace.
                    'load_average_at_end': list(os.getloadavg())})
  if not all(os.path.exists(chunk_path(out_dir, i))
             for i in range(len(chunks))):
    return None
  table = pd.concat([tables.read_table(chunk_path(out_dir, i))
                     for i in range(len(chunks))], ignore_index=True)
  tables.write_table(table, os.path.join(out_dir, GRID_TABLE))
  return table


def chunk_columns(n_joints: int) -> tuple[str, ...]:
  """A chunk file's columns, in order, for a snake with `n_joints` joints."""
  return (('grid_index',) + tuple(gait.PARAMETER_COLUMNS.values()) +
          ('convention',) + evaluation.result_columns(n_joints))


# Figures every simulated (not diverged) set has finite: NaN or inf there
# means a damaged file, not a result. (APPV, COT and P/floor may be inf: a
# gait that does not move forward.)
_FINITE_COLUMNS = ('velocity_mps', 'head_progress_mps', 'power_w')
_FILLED_COLUMNS = ('convention', 'controller', 'diverged',
                   'target_velocity_mps', 'steps', 'skip', 'seed')


def chunk_problem(path: str, chunk: pd.DataFrame, columns: Sequence[str]
                  ) -> str | None:
  """Why a finished chunk file cannot be trusted, or None if it can.

  Chunk files are written atomically, so a bad one is not a killed write:
  it was damaged afterwards (a full disk, a partial copy or sync, a stray
  edit). Accepting it would put short or NaN rows into the grid's table
  without a word, so each file is checked against what its chunk must hold.

  Args:
    path: The chunk file.
    chunk: The chunk's parameter sets (`grid_index` and the parameters).
    columns: The chunk file's columns (`chunk_columns`).
  """
  try:
    table = tables.read_table(path)
  except (OSError, ValueError) as e:  # pandas' parser errors are ValueErrors.
    return f'unreadable ({type(e).__name__}: {" ".join(str(e).split())})'
  if list(table.columns) != list(columns):
    missing = [c for c in columns if c not in table.columns]
    extra = [c for c in table.columns if c not in columns]
    if not missing and not extra:
      return 'not a chunk table (columns out of order)'
    return (f'not a chunk table (columns missing: {missing}, unexpected: '
            f'{extra})')
  if len(table) != len(chunk):
    return f'{len(table)} rows, expected {len(chunk)}'
  if not np.array_equal(table['grid_index'].to_numpy(),
                        chunk['grid_index'].to_numpy()):
    return "another chunk's grid_index values"
  for column in gait.PARAMETER_COLUMNS.values():
    if not np.array_equal(table[column].to_numpy(),
                          chunk[column].to_numpy()):
      return f'{column} values other than its grid points'
  # Never empty in a written row: a row cut short (a truncated file) is.
  short = table[list(_FILLED_COLUMNS)].isna().any(axis=1).to_numpy()
  if short.any():
    return (f'the row of grid_index {table["grid_index"][short].iloc[0]} is '
            'cut short')
  if table['diverged'].dtype != bool:
    return 'diverged is not True or False in every row'
  finite = [*_FINITE_COLUMNS, *evaluation.profile_columns(
      evaluation.table_joints(columns))]
  raw = table.loc[~table['diverged'], finite]
  # Text in a number column (a damaged file) counts as not finite.
  values = raw.apply(pd.to_numeric, errors='coerce').to_numpy(np.float64)
  bad = np.argwhere(~np.isfinite(values))
  if len(bad):
    row, column = bad[0]
    return (f'{finite[column]} is {raw.iat[row, column]} in the '
            'non-diverged row of grid_index '
            f'{table.loc[raw.index[row], "grid_index"]}')
  return None

