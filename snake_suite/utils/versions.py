"""The software and hardware a result was computed with.

Single episodes of this robot are chaotic, so one rounding difference
anywhere grows into a different episode. A figure is reproduced bit for bit
only by the same releases of the simulator and its numerical stack
(`requirements/lock.txt`) on the same kind of CPU. Measured on 2026-12-17,
under the lock on an AVX2-only AMD EPYC, the shipped grid's envelope sets
and PPO evaluations (made on an earlier machine of unrecorded CPU) moved by
up to 59 % and 1.7 %. The issue that asked for the lock reported the same
releases reproducing the PPO figure on its machine. The likeliest cause,
not verified here for lack of a second CPU: numpy and torch choose their
kernels (numpy's float64 cos, torch's tanh and matrix products) by the
CPU's widest SIMD extension at run time. So `environment()` records the
SIMD level beside the releases, and `compare` calls two environments the
same only if both agree. Every shipped artefact of the replicated run
records it, and `reproduce` compares it with the running one.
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
  found['simd'] = simd_level()
  return found


@functools.cache
def simd_level() -> str:
  """The widest x86 SIMD extension the CPU has ('avx512f', 'avx2', 'avx',
  'none'), which numpy's and torch's kernel dispatch follow; the machine
  name elsewhere (ARM's NEON/SVE dispatch likewise)."""
  try:
    with open('/proc/cpuinfo', encoding='utf-8') as f:
      flags = next((line.split(':', 1)[1].split() for line in f
                    if line.startswith('flags')), [])
  except OSError:
    flags = []
  if not flags:
    return platform.machine()
  for level in ('avx512f', 'avx2', 'avx'):
    if level in flags:
      return level
  return 'none'


def compare(recorded: dict | None, running: dict | None = None
            ) -> tuple[str, list[str]]:
  """Whether an artefact's versions are the running ones.

  Returns:
    (SAME, []) when every package, Python and the SIMD level agree (the
    CPU model may differ), (DIFFERENT, ['mujoco 4.0.1 -> 4.1.0', ...])
    otherwise, and (UNKNOWN, []) for an artefact without version metadata.
  """
  if not recorded:
    return UNKNOWN, []
  running = running or environment()
  changed = [f'{name} {recorded.get(name)} -> {running.get(name)}'
             for name in ('python', *PACKAGES, 'simd')
             if recorded.get(name) != running.get(name)]
  return (DIFFERENT, changed) if changed else (SAME, [])
