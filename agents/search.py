"""Grid search over the paper's Table 1, resumable, local or on Ray.

    snake-suite grid-search --out runs/grid

evaluates the 12 x 4 x 15 x 9 = 6480 gait-equation parameter sets with the
shared protocol (1000 steps, 200 skipped) through the batched engine.

Resuming: the output folder holds `manifest.json` (the settings) and one
CSV per finished chunk of parameter sets under `chunks/`, each written to a
temporary name and renamed, so a file exists only once complete. Killed at
any moment and run again with the same arguments, the search skips the
finished chunks; with different settings in the same folder it refuses.
When every chunk is there it writes `grid_results.csv`, the chunks in
order: the same bytes as an uninterrupted run, since each set's simulation
depends on its parameters only (not on its chunk, thread or executor).
One run per folder at a time.

Executors (`--executor`): `local` runs the chunks one after another on the
engine's rollout threads; `ray` fans them out as Ray tasks (one engine per
worker process, one thread each) on a running cluster (`--address`) or a
local instance. Ray does the scheduling. This module's executors also serve
`bayesopt`.
"""

from __future__ import annotations

import argparse
import datetime
import itertools
import json
import os
import time
from typing import Iterator, Mapping, Sequence

import mujoco
import numpy as np
import pandas as pd
import tqdm

import snake_suite
from snake_suite.agents import gait_engine
from snake_suite.protocol import evaluation
from snake_suite.agents import gait

MANIFEST = 'manifest.json'
RUN_LOG = 'runs.json'  # one entry per invocation: wall time, work done.
CHUNK_FOLDER = 'chunks'
GRID_TABLE = 'grid_results.csv'
GRID_KIND = 'grid_search'
EXECUTORS = ('local', 'ray')
_CHUNK_NAME = 'chunk_{:05d}.csv'
_ENGINE_CACHE: dict[str, gait_engine.BatchedEngine] = {}  # per Ray worker.


# --- Files -------------------------------------------------------------------

def write_json(path: str, content) -> None:
  """Writes JSON atomically (temporary file, then rename)."""
  tmp = f'{path}.{os.getpid()}.tmp'
  with open(tmp, 'w', encoding='utf-8') as f:
    json.dump(content, f, indent=2, sort_keys=True)
    f.write('\n')
  os.replace(tmp, path)


def _normalised(settings: Mapping) -> dict:
  """Settings as they read back from JSON (tuples become lists)."""
  return json.loads(json.dumps(settings, sort_keys=True))


def claim_folder(out_dir: str, kind: str, settings: Mapping) -> bool:
  """Creates or checks the folder's manifest.

  Returns:
    True if the folder already held a run with these settings.

  Raises:
    ValueError: The folder holds a run of another kind or other settings.
  """
  os.makedirs(out_dir, exist_ok=True)
  path = os.path.join(out_dir, MANIFEST)
  wanted = {'kind': kind, 'settings': _normalised(settings)}
  if not os.path.exists(path):
    if any(name != RUN_LOG for name in os.listdir(out_dir)):
      raise ValueError(f'{out_dir} is not empty and has no {MANIFEST}; '
                       'choose an empty or new folder.')
    write_json(path, {**wanted, 'snake_suite_version':
                      snake_suite.__version__})
    return False
  with open(path, encoding='utf-8') as f:
    found = json.load(f)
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
  entries = []
  if os.path.exists(path):
    with open(path, encoding='utf-8') as f:
      entries = json.load(f)
  write_json(path, entries + [dict(entry)])


def read_run_log(out_dir: str) -> list[dict]:
  with open(os.path.join(out_dir, RUN_LOG), encoding='utf-8') as f:
    return json.load(f)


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

  def __init__(self, engine_kwargs: Mapping, address: str | None = None,
               num_cpus: int | None = None):
    """Connects to `address`, or starts a local Ray instance.

    Raises:
      ValueError: Ray is not installed.
    """
    try:
      import ray  # pylint: disable=g-import-not-at-top
    except ImportError as e:
      raise ValueError("--executor ray needs Ray: pip install "
                       "'snake-suite[ray]'.") from e
    self._ray = ray
    self._started = not ray.is_initialized()
    if self._started:
      ray.init(address=address, num_cpus=None if address else num_cpus,
               include_dashboard=False, log_to_driver=False)
    # One rollout thread per task: Ray spreads tasks over the CPUs.
    self._engine_kwargs = {**engine_kwargs, 'nthread': 1}
    self._remote = ray.remote(num_cpus=1)(evaluate_chunk)

  @property
  def parallelism(self) -> int:
    """Tasks that run at once: the cluster's CPUs."""
    return max(1, int(self._ray.cluster_resources().get('CPU', 1)))

  def map(self, chunks: Sequence[pd.DataFrame]
          ) -> Iterator[tuple[int, pd.DataFrame]]:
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


def make_executor(name: str, engine_kwargs: Mapping, nthread: int,
                  address: str | None = None):
  """A LocalExecutor or RayExecutor (Ray gets `nthread` CPUs if local)."""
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


def remove_torn_writes(folder: str) -> None:
  """Deletes temporary files a killed run left (`write_table` names)."""
  os.makedirs(folder, exist_ok=True)
  for name in os.listdir(folder):
    if name.startswith('.') and name.endswith('.tmp'):
      os.remove(os.path.join(folder, name))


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
  """
  evaluation.check_protocol(steps, skip)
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
  claim_folder(out_dir, GRID_KIND, settings)
  remove_torn_writes(os.path.join(out_dir, CHUNK_FOLDER))
  chunks = [grid.iloc[i:i + chunk_size].reset_index(drop=True)
            for i in range(0, len(grid), chunk_size)]
  todo = [i for i in range(len(chunks))
          if not os.path.exists(chunk_path(out_dir, i))]
  done_sets = len(grid) - sum(len(chunks[i]) for i in todo)
  if max_chunks is not None:
    todo = todo[:max_chunks]
  started, start_time = utc_now(), time.perf_counter()
  if todo:
    engine_kwargs = {'steps': steps, 'skip': skip, 'seed': seed,
                     'chunk_size': chunk_size, 'convention': convention,
                     'task_kwargs': dict(task_kwargs or {})}
    runner = make_executor(executor, engine_kwargs, nthread, address)
    bar = tqdm.tqdm(total=len(grid), initial=done_sets, unit='set',
                    desc='grid search', disable=not progress, smoothing=0.1)
    try:
      for k, table in runner.map([chunks[i] for i in todo]):
        table.insert(0, 'grid_index', chunks[todo[k]]['grid_index'].to_numpy())
        evaluation.write_table(table, chunk_path(out_dir, todo[k]))
        bar.update(len(table))
    finally:
      bar.close()
      runner.close()
  log_run(out_dir, {'started': started, 'wall_s':
                    time.perf_counter() - start_time,
                    'chunks_computed': len(todo), 'executor': executor,
                    'nthread': nthread,
                    # Other work on the machine slows the run: keep a trace.
                    'load_average_at_end': list(os.getloadavg())})
  if not all(os.path.exists(chunk_path(out_dir, i))
             for i in range(len(chunks))):
    return None
  table = pd.concat([evaluation.read_table(chunk_path(out_dir, i))
                     for i in range(len(chunks))], ignore_index=True)
  evaluation.write_table(table, os.path.join(out_dir, GRID_TABLE))
  return table


# --- Command line ------------------------------------------------------------

def _number_list(text: str, kind: type, what: str) -> list:
  try:
    return [kind(x) for x in text.split(',') if x.strip()]
  except ValueError as e:
    raise argparse.ArgumentTypeError(
        f'expected comma-separated {what}, got {text!r}') from e


def float_list(text: str) -> list[float]:
  return _number_list(text, float, 'numbers')


def int_list(text: str) -> list[int]:
  return _number_list(text, int, 'integers')


def add_protocol_arguments(parser: argparse.ArgumentParser) -> None:
  """Arguments every search command shares: protocol and executor."""
  parser.add_argument('--out', required=True, help='output folder')
  parser.add_argument('--steps', type=int, default=evaluation.EPISODE_STEPS,
                      help='control steps per evaluation')
  parser.add_argument('--skip', type=int, default=evaluation.SKIP_STEPS,
                      help='leading steps left out')
  parser.add_argument('--seed', type=int, default=0)
  parser.add_argument('--threads', type=int, default=gait_engine.DEFAULT_THREADS,
                      help='rollout threads (local) or local Ray CPUs')
  parser.add_argument('--executor', choices=EXECUTORS, default='local')
  parser.add_argument('--address', default=None,
                      help='address of a running Ray cluster (ray only)')
  parser.add_argument('--no-progress', action='store_true',
                      help='hide the progress bar')
  parser.add_argument('--convention', choices=gait.CONVENTIONS,
                      default=gait.DEFAULT_CONVENTION,
                      help="gait equation: the authors' code (default) or "
                           'the printed equation')


def add_subparser(subparsers) -> None:
  parser = subparsers.add_parser(
      'grid-search', help="evaluate the paper's Table 1 grid of gait-equation "
                          'parameters (resumable)')
  add_protocol_arguments(parser)
  parser.add_argument('--chunk-size', type=int, default=gait_engine.DEFAULT_CHUNK,
                      help='parameter sets per chunk file')
  for name, flag in (('omega', '--omega'), ('y', '--y'),
                     ('amplitude_deg', '--amplitude'),
                     ('lambda_deg', '--lambda')):
    parser.add_argument(flag, dest=name, type=float_list, default=None,
                        help=f'comma-separated {name} values (default: '
                             "the convention's Table 1)")
  parser.add_argument('--max-chunks', type=int, default=None,
                      help='stop after this many chunks (resume later)')
  parser.set_defaults(func=_grid_main)


def _grid_main(args: argparse.Namespace) -> int:
  grid = gait.GRID_VALUES[args.convention]
  values = {name: (getattr(args, name) or grid[name])
            for name in gait.PARAMETERS}
  table = grid_search(args.out, values=values, convention=args.convention,
                      steps=args.steps,
                      skip=args.skip, seed=args.seed,
                      chunk_size=args.chunk_size, nthread=args.threads,
                      executor=args.executor, address=args.address,
                      progress=not args.no_progress,
                      max_chunks=args.max_chunks)
  if table is None:
    print(f'partial run saved in {args.out}; rerun the same command to '
          'resume.')
    return 0
  print(f'{len(table)} sets ({int(table.diverged.sum())} diverged) -> '
        f'{os.path.join(args.out, GRID_TABLE)}')
  return 0
