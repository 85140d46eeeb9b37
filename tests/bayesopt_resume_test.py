"""BO killed at any stage of a trial resumes to an uninterrupted run's tables.

Each scenario kills a real process with `os._exit` (no cleanup, no
`finally`, like SIGKILL) on the Nth call of one function, at one stage of a
trial: (a) inside Optuna's `ask` (the GP proposing; half the parameters
stored, of a GP trial or of a startup point taken off the queue), (b) before
and (c) during the evaluation, (d) between the tells of two studies. The
same command then runs again, and its `bayesopt_results.csv` and
`bayesopt_best.csv` must equal, byte for byte, those of a run never killed.
The fault is an exact call count, not a timer, so every run is the same.

The runs are forked from one driver process (`drive`) that imported the
heavy modules once but never ran torch (forking a process whose torch
threads ran can hang the child), so each run starts in milliseconds. What
the kill left in the database is kept and checked, so that each scenario is
known to test what its name says.
"""

from __future__ import annotations

import dataclasses
import importlib
import json
import os
import pathlib
import shutil
import subprocess
import sys
import traceback

import pytest

from snake_suite.agents import bayesopt

ROOT = pathlib.Path(__file__).resolve().parent.parent
KILLED = 17  # the exit status of a faulted run.
PROTOCOL = dict(steps=60, skip=10, progress=False)
# Trials 0 and 1 are startup points, trial 2 is the GP's.
SMALL = dict(bands=(4,), n_startup=2, n_guided=1, **PROTOCOL)
# Two studies in lockstep.
PAIR = dict(bands=(4, 8), n_startup=2, n_guided=1, **PROTOCOL)
CONFIGS = {'small': SMALL, 'pair': PAIR}
ALL = tuple(bayesopt.OPTIMISED)
# Optuna's storage cache stores each parameter through RDBStorage's
# _set_trial_param (private: should it go, the faults on it never fire).
RDB = 'optuna.storages:RDBStorage.'


@dataclasses.dataclass(frozen=True)
class Fault:
  """Kill the run on the `call`th call of `target`, before or after it.

  Attributes:
    name: The scenario.
    config: A key of CONFIGS.
    target: 'module:attribute' or 'module:Class.method'.
    call: Which call (1-based) kills.
    after: Kill once the call returned (else before it runs).
    left: What the kill must leave: each band's trials, in order, as
      W(aiting), R(unning) or C(omplete).
    stored: The parameters the RUNNING trials have stored.
  """
  name: str
  config: str
  target: str
  call: int
  after: bool
  left: dict[int, str]
  stored: tuple[str, ...] = ALL


FAULTS = (
    # (a) Inside the GP's proposal of trial 2: nothing stored.
    Fault('ask_gp_proposing', 'small',
          'optuna.samplers:GPSampler.sample_relative', 1, False, {4: 'CCR'},
          ()),
    # (a) The GP's proposal recorded, omega stored, y not: the issue's
    # KeyError: 'y'.
    Fault('ask_gp_half_stored', 'small', RDB + '_set_trial_param', 10, False,
          {4: 'CCR'}, ('omega',)),
    # (a) Trial 1's startup point taken off the queue, omega stored.
    Fault('ask_startup_half_stored', 'small', RDB + '_set_trial_param', 6,
          False, {4: 'CR'}, ('omega',)),
    # (b) Trial 2's parameters stored, not evaluated.
    Fault('before_evaluation', 'small', 'snake_suite.agents.search:run_batch',
          3, False, {4: 'CCR'}),
    # (c) Trial 1 evaluated, nothing recorded.
    Fault('during_evaluation', 'small', 'snake_suite.agents.search:run_batch',
          2, True, {4: 'CR'}),
    # (d) Band 4's trial 1 told, band 8's not: the next round asks band 4's
    # GP trial and evaluates band 8's trial 1 again.
    Fault('between_tells', 'pair', 'snake_suite.agents.bayesopt:_Study.tell',
          4, False, {4: 'CC', 8: 'CR'}),
)


# --- The driver (a separate process) -----------------------------------------

def _install(fault: Fault) -> None:
  """Wraps `fault.target` so that its `fault.call`th call exits."""
  module, _, path = fault.target.partition(':')
  owner = importlib.import_module(module)
  *parents, name = path.split('.')
  for parent in parents:
    owner = getattr(owner, parent)
  original = getattr(owner, name)
  calls = [0]

  def hooked(*args, **kwargs):
    calls[0] += 1
    if calls[0] == fault.call and not fault.after:
      os._exit(KILLED)
    result = original(*args, **kwargs)
    if calls[0] == fault.call:
      os._exit(KILLED)
    return result

  setattr(owner, name, hooked)


def _forked(function, *args) -> int:
  """Runs function(*args) in a forked child; returns its exit status."""
  pid = os.fork()
  if pid == 0:  # the child: never returns.
    code = 1
    try:
      function(*args)
      code = 0
    except BaseException:  # reported, then the exit status says it.
      traceback.print_exc()
    finally:
      sys.stdout.flush()
      sys.stderr.flush()
      os._exit(code)  # not into the driver's code, nor its atexit.
  return os.waitstatus_to_exitcode(os.waitpid(pid, 0)[1])


def _run(out: str, config: str, fault: Fault | None = None) -> None:
  if fault is not None:
    _install(fault)
  bayesopt.bayesopt(out, **CONFIGS[config])


def _preload() -> None:
  """Imports what a run imports lazily, without running torch."""
  import optuna
  import torch  # noqa: F401
  for name in ('optuna._gp.gp', 'optuna._gp.acqf', 'optuna._gp.optim_mixed',
               'optuna._gp.search_space', 'scipy.optimize', 'scipy.stats'):
    try:
      importlib.import_module(name)
    except ImportError:  # only slower.
      pass
  optuna.storages.RDBStorage('sqlite:///:memory:')  # alembic, the models.


def drive(root: str) -> None:
  """Runs every scenario under `root`, writing `root/status.json`."""
  _preload()
  status = {}
  for config in CONFIGS:
    status[config] = _forked(_run, os.path.join(root, config), config)
  for fault in FAULTS:
    out = os.path.join(root, fault.name)
    killed = _forked(_run, out, fault.config, fault)
    if os.path.exists(os.path.join(out, bayesopt.DATABASE)):
      shutil.copy(os.path.join(out, bayesopt.DATABASE), f'{out}.killed.db')
    status[fault.name] = [killed, _forked(_run, out, fault.config)]
  with open(os.path.join(root, 'status.json'), 'w', encoding='utf-8') as f:
    json.dump(status, f)


# --- The tests ---------------------------------------------------------------

@pytest.fixture(scope='module')
def runs(tmp_path_factory):
  """The scenarios' folders and exit statuses (one driver for all)."""
  root = tmp_path_factory.mktemp('bo_faults')
  driver = subprocess.run(
      [sys.executable, '-c', 'from tests import bayesopt_resume_test as t; '
       f't.drive({str(root)!r})'], cwd=ROOT, capture_output=True, text=True,
      timeout=600, check=False)
  assert driver.returncode == 0, driver.stderr[-4000:]
  status = json.loads((root / 'status.json').read_text())
  assert status['small'] == status['pair'] == 0, driver.stderr[-4000:]
  return root, status, driver.stderr


def _left(database: pathlib.Path, bands) -> tuple[dict, set]:
  """Each band's trial states as letters, and the RUNNING trials' params."""
  import optuna
  storage = optuna.storages.RDBStorage(f'sqlite:///{database}')
  states, stored = {}, set()
  for band in bands:
    study = optuna.load_study(study_name=bayesopt.study_name(band),
                              storage=storage)
    trials = study.get_trials(deepcopy=False)
    states[band] = ''.join(t.state.name[0] for t in trials)
    stored |= {tuple(sorted(t.params)) for t in trials
               if t.state == optuna.trial.TrialState.RUNNING}
  storage.remove_session()
  return states, stored


@pytest.mark.parametrize('fault', FAULTS, ids=[f.name for f in FAULTS])
def test_killed_run_resumes_to_the_uninterrupted_tables(runs, fault):
  root, status, log = runs
  killed, resumed = status[fault.name]
  assert killed == KILLED, f'the fault did not fire: {log[-4000:]}'
  states, stored = _left(root / f'{fault.name}.killed.db',
                         CONFIGS[fault.config]['bands'])
  assert states == fault.left
  if 'R' in ''.join(states.values()):
    assert stored == {tuple(sorted(fault.stored))}
  assert resumed == 0, log[-4000:]
  for table in (bayesopt.RESULTS_TABLE, bayesopt.BEST_TABLE):
    assert (root / fault.name / table).read_bytes() == (
        root / fault.config / table).read_bytes(), table
