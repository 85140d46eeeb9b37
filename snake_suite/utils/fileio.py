"""One atomic writer for every file this project writes.

A file appears complete or not at all: it is written under a temporary
name in the destination folder (same file system), flushed to disk, then
renamed over the destination with `os.replace`. A process killed midway
leaves only a hidden `.NAME.*.tmp` file, which `remove_torn_writes` clears.
"""

from __future__ import annotations

import contextlib
import json
import os
import pathlib
import tempfile
from typing import Any, Iterator

__all__ = ['FILE_MODE', 'TMP_SUFFIX', 'atomic_path', 'write_bytes',
    'write_text', 'write_json', 'read_json', 'remove_torn_writes']

FILE_MODE = 0o644  # mkstemp makes 0600 files, which would hide shipped files.
TMP_SUFFIX = '.tmp'


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[pathlib.Path]:
  """Yields a temporary path; renames it to `path` if the block succeeds.

  For writers that take a file name (pandas, matplotlib, torch, Rerun).
  The folder is created if needed. On any exception the temporary file is
  removed and `path` is left as it was.
  """
  path = pathlib.Path(path)
  path.parent.mkdir(parents=True, exist_ok=True)
  try:
    fd, tmp = tempfile.mkstemp(prefix=f'.{path.name}.', suffix=TMP_SUFFIX,
                               dir=path.parent)
  except OSError as e:  # name the destination, not the temporary file.
    raise type(e)(e.errno, e.strerror, str(path)) from e
  os.close(fd)
  tmp = pathlib.Path(tmp)
  try:
    yield tmp
    with open(tmp, 'rb') as f:
      os.fsync(f.fileno())
    os.chmod(tmp, FILE_MODE)
    os.replace(tmp, path)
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
