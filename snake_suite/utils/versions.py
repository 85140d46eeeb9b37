"""The software and hardware a result was computed with.

Single episodes of this robot are chaotic, so one rounding difference
anywhere grows into a different episode. A figure is reproduced bit for bit
only by the same releases of the simulator and its numerical stack
(`requirements/lock.txt`) with the same numpy kernels. numpy picks its
kernels at run time by the SIMD level it finds: on an AVX-512 CPU its
X86_V4 kernels, on an AVX2 CPU its X86_V3 ones, whose last bits can differ (which kernel on the gait's
path parts them was not isolated). Measured (2026-12-24, docs/protocol.md):
under the lock, the gait (2.0, 0.4, 120 deg, 120 deg) runs at 0.0966 m/s
with numpy's AVX-512 kernels and at 0.2584 m/s with them disabled
(`NPY_DISABLE_CPU_FEATURES="X86_V4,AVX512_ICL,AVX512_SPR"`), which is what
an AVX2 machine measured; the PPO policy's episodes came out bit-identical
on both. So `environment()` records numpy's active SIMD level (`simd`:
'avx512f' for X86_V4, 'avx2' for X86_V3), and `compare` calls two
environments the same only if both agree; an AVX-512 machine with those
kernels disabled is then the same as an AVX2 one, and reproduces its
artefacts bit for bit.
"""

from __future__ import annotations

import functools
import importlib.metadata
import platform

try:  # numpy's dispatch tables (private; absent in other numpy builds).
  from numpy._core import _multiarray_umath as _umath
except ImportError:
  _umath = None

__all__ = ['PACKAGES', 'AVX2_KERNELS', 'environment', 'simd_level',
    'compare', 'UNKNOWN', 'SAME', 'DIFFERENT']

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


# numpy's x86 dispatch levels, widest first, by the names earlier artefacts
# recorded (the CPU's widest extension, which numpy followed).
_NUMPY_LEVELS = (('X86_V4', 'avx512f'), ('X86_V3', 'avx2'),
                 ('X86_V2', 'sse4.2'))
# What makes an AVX-512 machine run numpy's AVX2 kernels (set before numpy
# is imported; harmless on a CPU without them).
AVX2_KERNELS = {'NPY_DISABLE_CPU_FEATURES': 'X86_V4,AVX512_ICL,AVX512_SPR'}


@functools.cache
def simd_level() -> str:
  """numpy's widest active SIMD level on x86 ('avx512f', 'avx2',
  'sse4.2'), which the numbers follow (module docstring); elsewhere, or on
  a numpy without the dispatch tables, the CPU's widest extension from
  /proc/cpuinfo ('avx512f', 'avx2', 'avx', 'none') or the machine name."""
  features = getattr(_umath, '__cpu_features__', {})
  dispatch = (*getattr(_umath, '__cpu_baseline__', ()),
              *getattr(_umath, '__cpu_dispatch__', ()))
  active = {name for name in dispatch if features.get(name, True)}
  for name, level in _NUMPY_LEVELS:
    if name in active:
      return level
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
