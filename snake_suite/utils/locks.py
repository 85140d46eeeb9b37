"""One run per folder: an exclusive lock the operating system releases.

Two processes resuming the same run folder would compute the same chunks or
trials twice and interleave their writes (two BO processes would each ask a
trial of every study and tell them out of order, so neither run would equal
an uninterrupted one), and one's start-up clean-up of torn writes would
delete the other's files in flight. `folder_lock` makes the second process
fail at once instead, naming the holder's PID.

The lock is `fcntl.flock` on `FOLDER/.lock`, not the file's existence: the
kernel drops it when the holder dies, however it dies (SIGKILL, OOM, power
cut), so a lock file left by a killed run never blocks the rerun. A run that
ends normally deletes the file again, while it still holds the lock, so
finished folders stay as they were. Children forked while the lock is held
(PPO's rollout workers) share it through the inherited descriptor: it is
released once the last of them has exited too (exec'd programs, such as
Ray's workers, do not inherit it). flock is advisory and local: it guards
against our own processes on one machine, not against other programs or
against two machines sharing a network file system.

The lock file is opened with `O_NOFOLLOW` and must be a regular file with
one link: the holder truncates it and writes its PID, so a `.lock` planted
as a symbolic or hard link to another file (or a FIFO or device) would
otherwise clobber that file. Such a `.lock` is refused, naming it.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import os
import pathlib
import stat
from typing import Iterator

LOCK_FILE = '.lock'
_FILE_MODE = 0o644  # anyone may read the holder's PID.


class FolderLockedError(ValueError):
  """Another live process holds the folder's lock.

  A ValueError, like the other "this folder cannot be used" errors of the
  searches, so that the command line prints it as one line.
  """


class UnsafeLockFileError(ValueError):
  """`FOLDER/.lock` is not a plain file of its own: it is left untouched."""


# O_NOFOLLOW: a symbolic link is refused (ELOOP), never followed. O_NONBLOCK:
# opening a FIFO planted as the lock never waits for a writer (it is then
# refused as not a regular file; for a regular file the flag does nothing).
_OPEN_FLAGS = (os.O_RDWR | os.O_CREAT | os.O_CLOEXEC | os.O_NOFOLLOW |
               os.O_NONBLOCK)


def _open_lock_file(path: pathlib.Path) -> int:
  """A descriptor of `path`, created if needed, only if it is safe to write.

  Raises:
    UnsafeLockFileError: `path` is a symbolic link, a hard link to another
      file, a folder or anything but a regular file; nothing is written.
  """
  refuse = (f'{path} is not a lock file of this project ({{}}); it was '
            'left untouched: remove it (check what it points to first) and '
            'rerun.')
  try:
    fd = os.open(path, _OPEN_FLAGS, _FILE_MODE)
  except OSError as e:
    if e.errno == errno.ELOOP:
      raise UnsafeLockFileError(refuse.format(
          f'a symbolic link to {os.readlink(path)}')) from None
    if e.errno == errno.EISDIR:
      raise UnsafeLockFileError(refuse.format('a folder')) from None
    raise
  info = os.fstat(fd)
  problem = None
  if not stat.S_ISREG(info.st_mode):
    problem = 'not a regular file'
  elif info.st_nlink != 1:
    problem = f'a hard link: {info.st_nlink} names share its contents'
  if problem:
    os.close(fd)
    raise UnsafeLockFileError(refuse.format(problem))
  return fd


def _holder(fd: int) -> str:
  """The PID the holder wrote into the lock file, as text."""
  try:
    text = os.pread(fd, 64, 0).decode('ascii', 'replace').strip()
  except OSError:
    text = ''
  # Empty while the holder is between taking the lock and writing its PID.
  return text if text.isdigit() else 'unknown'


@contextlib.contextmanager
def folder_lock(folder: str | os.PathLike) -> Iterator[pathlib.Path]:
  """Holds an exclusive lock on `folder` (created if needed) for the block.

  Yields:
    The lock file's path.

  Raises:
    FolderLockedError: Another process holds the lock; the message names
      the folder and that process's PID. Raised at once: never waits.
    UnsafeLockFileError: `FOLDER/.lock` is a link or not a regular file.
  """
  folder = pathlib.Path(folder)
  folder.mkdir(parents=True, exist_ok=True)
  path = folder / LOCK_FILE
  while True:
    fd = _open_lock_file(path)
    try:
      fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError as e:
      holder = _holder(fd)
      os.close(fd)
      if e.errno not in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
        raise
      raise FolderLockedError(
          f'{folder} is in use by another run (process {holder}); wait '
          'for it to finish or stop it, then rerun.') from None
    # A releasing holder deletes the file before it unlocks; if that
    # happened between our open and flock, we hold a lock on a file no one
    # else can find: start again on the path's current file.
    try:
      same = os.path.samestat(os.fstat(fd), os.stat(path))
    except FileNotFoundError:
      same = False
    if same:
      break
    os.close(fd)
  try:
    os.ftruncate(fd, 0)
    os.pwrite(fd, f'{os.getpid()}\n'.encode('ascii'), 0)
    yield path
  finally:
    # Delete while still holding the lock (see above), then release.
    with contextlib.suppress(FileNotFoundError):
      os.unlink(path)
    os.close(fd)
