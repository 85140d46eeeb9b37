"""Faults beside the bad-input battery: planted files, full disks, folders
deleted mid-run, torn writes (issue 22, "Nothing silent, second pass").

Like `bad_input_test.py`, each case says how it must fail: exit code 2, one
line naming the culprit, no traceback, and nothing of the user's changed.
Disk-full cases run in a child process under a file-size limit
(`RLIMIT_FSIZE`, what `ulimit -f` sets): Python ignores SIGXFSZ, so a write
past the limit fails with EFBIG as on a full disk, without touching the
test process's own files.
"""

import csv
import dataclasses
import os
import resource
import shutil
import subprocess
import sys

import pandas as pd
import pytest

from snake_suite import cli
from snake_suite.agents import search
from snake_suite.utils import locks

from .bad_input_test import GAIT, TINY_BO, TINY_GRID, _main

PRECIOUS = 'precious\n'


# --- Planted lock files (item 1) ---------------------------------------------

def _symlink(lock, victim):
  os.symlink(victim, lock)


def _hardlink(lock, victim):
  os.link(victim, lock)


def _fifo(lock, victim):
  os.mkfifo(lock)


def _folder(lock, victim):
  os.mkdir(lock)


@dataclasses.dataclass(frozen=True)
class Planted:
  plant: object  # plant(lock_path, victim_path)
  culprit: str


PLANTED = [
    pytest.param(Planted(_symlink, 'symbolic link'), id='i1-symlink'),
    pytest.param(Planted(_hardlink, 'hard link'), id='i1-hard-link'),
    pytest.param(Planted(_fifo, 'not a regular file'), id='i1-fifo'),
    pytest.param(Planted(_folder, 'a folder'), id='i1-folder'),
]


@pytest.mark.parametrize('case', PLANTED)
def test_planted_lock_file_is_refused_and_its_target_kept(case, tmp_path,
                                                          capsys):
  out, victim = tmp_path / 'd', tmp_path / 'v'
  out.mkdir()
  victim.write_text(PRECIOUS)
  lock = out / locks.LOCK_FILE
  case.plant(lock, victim)
  with pytest.raises(locks.UnsafeLockFileError, match=case.culprit):
    with locks.folder_lock(out):
      pass
  code = _main(['grid-search', '--out', str(out), *TINY_GRID])
  err = capsys.readouterr().err
  assert code == 2 and str(lock) in err and case.culprit in err, err
  assert cli.REPORT_LINE not in err and 'Traceback' not in err, err
  assert victim.read_text() == PRECIOUS
  assert os.path.lexists(lock)  # left for the user to inspect.
  assert sorted(os.listdir(out)) == [locks.LOCK_FILE]  # no work done.


# --- Disk full (items 8, 9, 13) ---------------------------------------------

def _limited(argv, limit_bytes, cwd):
  """`argv` in a child whose files may not grow past `limit_bytes`."""
  def limit():
    resource.setrlimit(resource.RLIMIT_FSIZE, (limit_bytes, limit_bytes))
  env = dict(os.environ, PYTHONWARNINGS='ignore')
  return subprocess.run(argv, cwd=cwd, preexec_fn=limit, env=env,
                        capture_output=True, text=True, timeout=300)


CLI = [sys.executable, '-m', 'snake_suite.cli']
WRITE = ('import sys\n'
         'from snake_suite.utils import fileio\n'
         'fileio.write_bytes(sys.argv[1], bytes(200_000))\n')


@dataclasses.dataclass(frozen=True)
class DiskFull:
  argv: tuple[str, ...]  # {out}: the run folder; {kept}: a file written.
  limit_bytes: int
  culprits: tuple[str, ...]  # each must appear in stderr.
  absent: tuple[str, ...] = ()
  code: int = 2


DISK_FULL = [
    pytest.param(DiskFull(
        (*CLI, 'train', '--out', '{out}', '--total-timesteps', '256',
         '--num-workers', '0', '--envs-per-worker', '2', '--num-steps', '64',
         '--episode-steps', '50', '--checkpoint-every', '1',
         '--update-epochs', '1', '--warmup-episodes', '0', '--quiet'),
        300 * 1024, ('{out}/', 'checkpoint', 'File too large',
                     'previous version'), ('unexpected pos', 'Traceback')),
        id='i8-train-checkpoint'),
    pytest.param(DiskFull(
        (*CLI, 'bayesopt', '--out', '{out}', *TINY_BO), 40 * 1024,
        ('{out}/bayesopt.db', 'could not be written', 'do not delete it'),
        ('corrupt', 'delete it to restart', 'Traceback')),
        id='i9-bo-database'),
    pytest.param(DiskFull(
        (sys.executable, '-c', WRITE, '{kept}'), 64 * 1024,
        ('{kept}', 'file-size limit', 'previous version'),
        code=1), id='i13-writer-names-the-file'),
]


@pytest.mark.parametrize('case', DISK_FULL)
def test_disk_full_names_the_file_and_keeps_it(case, tmp_path):
  out, kept = tmp_path / 'run', tmp_path / 'file.bin'
  kept.write_text(PRECIOUS)
  values = {'out': out, 'kept': kept}
  argv = [a.format(**values) for a in case.argv]
  result = _limited(argv, case.limit_bytes, os.getcwd())
  err = result.stderr
  assert result.returncode == case.code, err
  if case.code == 2:  # the one line, whatever progress came before it.
    assert err.splitlines()[-1].startswith('snake-suite: error: '), err
  for culprit in case.culprits:
    assert culprit.format(**values) in err, err
  for text in case.absent:
    assert text not in err, err
  assert kept.read_text() == PRECIOUS  # nothing replaced by a torn file.
  for folder in (tmp_path, out):
    if folder.is_dir():
      assert not [p for p in os.listdir(folder) if p.endswith('.tmp')]


# --- Folders deleted mid-run (items 9, 10) ----------------------------------

@pytest.mark.parametrize('command', [
    pytest.param(('grid-search', '--omega', '1.2,1.5', *TINY_GRID[2:],
                  '--chunk-size', '1'), id='i10-grid'),
])
def test_folder_deleted_mid_run_is_not_reported_saved(command, tmp_path,
                                                      monkeypatch, capsys):
  out = tmp_path / 'run'
  real_map = search.LocalExecutor.map

  def map_then_delete(self, chunks):
    for k, table in real_map(self, chunks):
      if k == 1:
        shutil.rmtree(out)  # another user or a clean-up script.
      yield k, table

  monkeypatch.setattr(search.LocalExecutor, 'map', map_then_delete)
  code = _main([command[0], '--out', str(out), *command[1:]])
  captured = capsys.readouterr()
  assert code == 2, captured.err
  assert f'{out} was deleted' in captured.err, captured.err
  assert 'partial run saved' not in captured.out, captured.out
  assert not out.exists()  # not recreated holding a stray chunk.


# --- Torn writes of a killed run (item 12) ----------------------------------

def test_robustness_rerun_clears_a_killed_runs_temporary_files(tmp_path):
  out = tmp_path / 'rob'
  out.mkdir()
  torn = out / '.robustness.svg.k1ll3d_9.tmp'
  torn.write_text('<svg')
  argv = ['robustness', '--out', str(out), '--controller', GAIT, '--targets',
          '0.1', '--frictions', '1.25', '--mass-scales', '1',
          '--locked-joints', '4', '--steps', '60', '--skip', '5',
          '--workers', '1', '--quiet']
  assert cli.main(argv) == 0
  assert not torn.exists()
  assert not [p for p in os.listdir(out) if p.endswith('.tmp')]


# --- Figures that cannot be computed (item 3) -------------------------------

def test_evaluate_writes_n_a_with_the_reason_never_nan(tmp_path, capsys):
  """Every joint locked: the snake stands still, below the gait envelope."""
  locked = [{'joint': j, 'mode': 'locked'} for j in range(1, 9)]
  out = tmp_path / 'ev'
  argv = ['evaluate', GAIT, '--targets', '0.1', '--out', str(out),
          '--task-kwargs', f'{{"damaged_joints": {locked!r}}}'.replace(
              "'", '"')]
  assert cli.main(argv) == 0
  err = capsys.readouterr().err
  assert 'envelope_power_w is n/a in 1 of 1 rows' in err, err
  # The file's fields as text, as a reader without pandas sees them.
  with open(out / 'ppo_results.csv', newline='') as f:
    header, row = csv.reader(f)
  fields = dict(zip(header, row))
  assert fields['envelope_power_w'] == 'n/a'
  assert fields['power_over_envelope'] == 'n/a'
  assert 'outside the gait envelope' in fields['notes']
  assert '' not in fields.values()  # no empty (NaN) field anywhere.
  # pandas reads 'n/a' as NaN: the table's numbers are unchanged.
  assert pd.read_csv(out / 'ppo_results.csv')['envelope_power_w'].isna().all()


# --- Help (item 14) -----------------------------------------------------------

def test_train_help_shows_real_defaults(capsys):
  with pytest.raises(SystemExit):
    cli.main(['train', '--help'])
  text = ' '.join(capsys.readouterr().out.split())
  assert '_MISSING_TYPE' not in text and 'object at 0x' not in text, text
  assert '(JSON on the CLI). (default: {})' in text, text
