"""One timer for the benchmarks: wall and process CPU seconds together.

CPU time is the load-independent half of a measurement: on a shared
machine the wall time of a run grows with other processes, its CPU time
much less. Benchmarks print both, with the load average.
"""

from __future__ import annotations

import dataclasses
import os
import time
from typing import Callable

__all__ = ['Stopwatch', 'timed', 'load_average']


@dataclasses.dataclass
class Stopwatch:
  """Accumulates wall and CPU seconds over `with` blocks."""

  wall_s: float = 0.0
  cpu_s: float = 0.0

  def __enter__(self) -> 'Stopwatch':
    self._start = (time.perf_counter(), time.process_time())
    return self

  def __exit__(self, *exc_info) -> None:
    wall, cpu = self._start
    self.wall_s += time.perf_counter() - wall
    self.cpu_s += time.process_time() - cpu


def timed(function: Callable[[], object]) -> tuple[float, float]:
  """(wall seconds, CPU seconds of this process) of one call."""
  with Stopwatch() as watch:
    function()
  return watch.wall_s, watch.cpu_s


def load_average() -> float:
  """The 1-minute load average: print it beside every absolute time."""
  return os.getloadavg()[0]
