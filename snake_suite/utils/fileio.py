"""One atomic writer for every file this project writes.

A file appears complete or not at all: it is written under a temporary
name in the destination folder (same file system), flushed to disk, then
renamed over the destination with `os.replace`. A process killed midway
leaves only a hidden `.NAME.*.tmp` file, which `remove_torn_writes` clears.

A write that fails (a full disk, a file-size limit, a permission) raises
an OSError of the same type that names the destination: the bare
"[Errno 28] No space left on device" of `write()` says neither which file
nor that the previous version is intact.
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import pathlib
import tempfile
from typing import Any, Iterator

__all__ = ['FILE_MODE', 'TMP_SUFFIX', 'named_error', 'atomic_path', 'write_bytes',
    'write_text', 'write_json', 'read_json', 'remove_torn_writes']

# Errors that mean "no room to write", whatever the file: the advice is the
# same (free space or raise the limit, then rerun).
_NO_ROOM = {errno.ENOSPC: 'the disk is full',
            errno.EFBIG: 'the file-size limit (ulimit -f) is reached',
            errno.EDQUOT: 'the disk quota is exceeded'}

FILE_MODE = 0o644  # mkstemp makes 0600 files, which would hide shipped files.
TMP_SUFFIX = '.tmp'


def named_error(error: OSError, path: str | os.PathLike) -> OSError:
  """`error` again, naming `path` and what to do where there is no room.

  The same OSError subclass and errno, so that callers catching, say,
  PermissionError still do; `strerror` says the previous file is kept.
  """
  reason = error.strerror or str(error)
  if error.errno in _NO_ROOM:
    reason = (f'{reason} ({_NO_ROOM[error.errno]}); nothing was written '
              'and the previous version, if any, is intact: free space and '
              'rerun')
  return type(error)(error.errno, reason, os.fspath(path))


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[pathlib.Path]:
  """Yields a temporary path; renames it to `path` if the block succeeds.

  For writers that take a file name (pandas, matplotlib, torch, Rerun).
  The folder is created if needed. On any exception the temporary file is
  removed and `path` is left as it was; an OSError of the write is raised
  again naming `path` (`named_error`).
  """
  path = pathlib.Path(path)
  path.parent.mkdir(parents=True, exist_ok=True)
  try:
    fd, tmp = tempfile.mkstemp(prefix=f'.{path.name}.', suffix=TMP_SUFFIX,
                               dir=path.parent)
  except OSError as e:  # name the destination, not the temporary file.
    raise named_error(e, path) from e
  os.close(fd)
  tmp = pathlib.Path(tmp)
  try:
    yield tmp
    with open(tmp, 'rb') as f:
      os.fsync(f.fileno())
    os.chmod(tmp, FILE_MODE)
    os.replace(tmp, path)
  except OSError as e:
    tmp.unlink(missing_ok=True)
    if e.filename not in (None, str(tmp)):
      raise  # about another file (an input the writer read): as it is.
    raise named_error(e, path) from e
  except BaseException:
    tmp.unlink(missing_ok=True)
    raise


def write_bytes(path: str | os.PathLike, data: bytes) -> None:
  with atomic_path(path) as tmp:
    tmp.write_bytes(data)


def write_text(path: str | os.PathLike, text: str) -> None:
  with atomic_path(path) as tmp:
    tmp.write_text(text, encoding='utf-8')


def write_json(path: str | os.PathLike, content: Any) -> None:
  """Indented, key-sorted JSON with a final newline."""
  write_text(path, json.dumps(content, indent=2, sort_keys=True) + '\n')


def read_json(path: str | os.PathLike) -> Any:
  """JSON from a file; a corrupt file raises ValueError naming it."""
  try:
    with open(path, encoding='utf-8') as f:
      return json.load(f)
  except (json.JSONDecodeError, UnicodeDecodeError) as e:
    raise ValueError(f'{path} is not valid JSON ({e}); it is corrupt: '
                     'delete it or restore it.') from e


def remove_torn_writes(folder: str | os.PathLike) -> list[pathlib.Path]:
  """Deletes the temporary files killed writers left in `folder`."""
  folder = pathlib.Path(folder)
  removed = []
  if folder.is_dir():
    for path in folder.iterdir():
      if path.name.startswith('.') and path.name.endswith(TMP_SUFFIX):
        path.unlink(missing_ok=True)
        removed.append(path)
  return removed
