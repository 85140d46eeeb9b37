"""The software and hardware a result was computed with.

Single episodes of this robot are chaotic, so a figure is reproduced bit
for bit only by the same releases of the simulator and its numerical stack
(`requirements/lock.txt`); under others it can only agree within its
confidence interval. Every shipped artefact records `environment()` in its
metadata and `reproduce` compares it with the running one (`compare`).
"""

from __future__ import annotations

import functools
import importlib.metadata
import platform

__all__ = ['PACKAGES', 'environment', 'compare', 'UNKNOWN', 'SAME',
    'DIFFERENT']

# The packages whose releases change simulated or learned numbers.
PACKAGES = ('mujoco', 'dm-control', 'numpy', 'torch', 'scipy')
UNKNOWN, SAME, DIFFERENT = 'versions unknown', 'same', 'different'


@functools.cache
def _cpu() -> str:
  """The CPU model (Linux: /proc/cpuinfo), else what `platform` knows."""
  try:
    with open('/proc/cpuinfo', encoding='utf-8') as f:
      for line in f:
        if line.startswith('model name'):
          return line.split(':', 1)[1].strip()
  except OSError:
    pass
  return platform.processor() or platform.machine()


def environment() -> dict[str, str]:
  """Python, the `PACKAGES`' installed releases and the CPU, as strings."""
  found = {'python': platform.python_version()}
  for name in PACKAGES:
    try:
      found[name] = importlib.metadata.version(name)
    except importlib.metadata.PackageNotFoundError:
      found[name] = 'not installed'
  found['cpu'] = _cpu()
  found['machine'] = platform.machine()
  return found


def compare(recorded: dict | None, running: dict | None = None
            ) -> tuple[str, list[str]]:
  """Whether an artefact's versions are the running ones.

  Returns:
    (SAME, []) when every package and Python agree (the CPU may differ:
    MuJoCo's results do not depend on it within one build), (DIFFERENT,
    ['mujoco 4.0.1 -> 4.1.0', ...]) otherwise, and (UNKNOWN, []) for an
    artefact without version metadata.
  """
  if not recorded:
    return UNKNOWN, []
  running = running or environment()
  changed = [f'{name} {recorded.get(name)} -> {running.get(name)}'
             for name in ('python', *PACKAGES)
             if recorded.get(name) != running.get(name)]
  return (DIFFERENT, changed) if changed else (SAME, [])
