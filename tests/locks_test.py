"""One run per folder: a second process is refused, a dead one never blocks."""

import os
import signal
import subprocess
import sys
import time

import pytest

from snake_suite import cli
from snake_suite.agents import bayesopt, search
from snake_suite.utils import locks

# Takes the lock, says so, and holds it until killed.
HOLDER = ('import sys, time\n'
          'from snake_suite.utils import locks\n'
          'with locks.folder_lock(sys.argv[1]):\n'
          '  print("locked", flush=True)\n'
          '  time.sleep(600)\n')
TINY = {'omega': (1.5,), 'y': (0.3,), 'amplitude_deg': (70.0,),
        'lambda_deg': (60.0,)}


@pytest.fixture
def holder(tmp_path):
  """A folder whose lock another live process holds: (folder, process)."""
  folder = tmp_path / 'run'
  process = subprocess.Popen([sys.executable, '-c', HOLDER, str(folder)],
                             stdout=subprocess.PIPE, text=True)
  try:
    assert process.stdout.readline() == 'locked\n'
    yield folder, process
  finally:
    process.kill()
    process.wait()
    process.stdout.close()


def test_second_taker_is_refused_with_the_holders_pid(holder):
  folder, process = holder
  start = time.monotonic()
  with pytest.raises(locks.FolderLockedError) as error:
    with locks.folder_lock(folder):
      pass
  assert time.monotonic() - start < 1  # never waits.
  assert str(folder) in str(error.value)
  assert f'process {process.pid}' in str(error.value)
  assert isinstance(error.value, ValueError)  # the CLI's one-line errors.


def test_lock_of_a_killed_holder_does_not_block(holder):
  folder, process = holder
  process.send_signal(signal.SIGKILL)
  process.wait()
  lock_file = folder / locks.LOCK_FILE
  assert lock_file.read_text() == f'{process.pid}\n'  # left behind.
  with locks.folder_lock(folder) as path:
    assert path == lock_file
    assert path.read_text() == f'{os.getpid()}\n'
  assert not lock_file.exists()  # a run that ends cleans up.


def test_lock_is_exclusive_within_a_process_and_released(tmp_path):
  with locks.folder_lock(tmp_path / 'new') as path:  # creates the folder.
    with pytest.raises(locks.FolderLockedError, match=f'process '
                                                      f'{os.getpid()}'):
      with locks.folder_lock(tmp_path / 'new'):
        pass
  assert not path.exists()
  with locks.folder_lock(tmp_path / 'new'):  # free again.
    pass


def test_searches_refuse_a_locked_folder_at_once(holder, capsys):
  folder, process = holder
  with pytest.raises(locks.FolderLockedError, match=str(process.pid)):
    search.grid_search(str(folder), values=TINY, steps=12, skip=2,
                       progress=False)
  with pytest.raises(locks.FolderLockedError, match=str(process.pid)):
    bayesopt.bayesopt(str(folder), bands=(4,), n_startup=1, n_guided=0,
                      steps=12, skip=2, progress=False)
  assert os.listdir(folder) == [locks.LOCK_FILE]  # nothing claimed or run.
  code = cli.main(['grid-search', '--out', str(folder), '--omega', '1.5',
                   '--y', '0.3', '--amplitude', '70', '--lambda', '60',
                   '--steps', '12', '--skip', '2', '--no-progress'])
  assert code == 2
  assert f'in use by another run (process {process.pid})' in (
      capsys.readouterr().err)


def test_a_fresh_folder_with_only_a_stale_lock_is_claimed(tmp_path):
  """A run killed before writing its manifest leaves just the lock file."""
  folder = tmp_path / 'run'
  folder.mkdir()
  (folder / locks.LOCK_FILE).write_text('12345\n')
  table = search.grid_search(str(folder), values=TINY, steps=12, skip=2,
                             progress=False)
  assert len(table) == 1
  assert not (folder / locks.LOCK_FILE).exists()
