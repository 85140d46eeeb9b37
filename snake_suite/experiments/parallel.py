"""Independent episodes run in worker processes, results in input order.

Evaluations of several targets or robot variants share nothing, so the
report modules hand them to `run_jobs`, which runs them in `workers` forked
processes (one process: in this one) behind a progress bar.
"""

from __future__ import annotations

import concurrent.futures
import multiprocessing
from typing import Any, Callable, Sequence

import tqdm

__all__ = ['run_jobs']


def run_jobs(function: Callable[..., Any], jobs: Sequence[tuple],
             workers: int, desc: str, unit: str,
             progress: bool = True) -> list[Any]:
  """`[function(*job) for job in jobs]`, in `workers` processes.

  `function` must be a module-level function (the workers are forked, so
  the arguments need not pickle, but the results must).
  """
  bar = tqdm.tqdm(total=len(jobs), desc=desc, unit=unit,
                  disable=not progress)
  try:
    if workers == 1 or len(jobs) < 2:
      results = []
      for job in jobs:
        results.append(function(*job))
        bar.update()
      return results
    context = multiprocessing.get_context('fork')
    with concurrent.futures.ProcessPoolExecutor(
        min(workers, len(jobs)), mp_context=context) as pool:
      futures = [pool.submit(function, *job) for job in jobs]
      for _ in concurrent.futures.as_completed(futures):
        bar.update()
      return [f.result() for f in futures]
  finally:
    bar.close()
