"""Throughput of `wrappers.vector` against N single envs stepped in turn.

    python -m snake_suite.benchmarks.vector_speed [num_envs] [steps]

Every loop steps N copies of track_velocity with the same random actions
for `steps` control steps (episodes longer than that, so no reset is
timed); rounds alternate between the loops so that machine noise hits them
alike, and each figure is the best round. Steps/s counts copy steps (N per
batched step). The load average is printed beside the figures: on a loaded
machine a second thread buys less.
"""

from __future__ import annotations

import dataclasses
import os
import sys
import time

import numpy as np

from snake_suite import suite
from snake_suite.wrappers import vector

TASK_KWARGS = {'target_velocity': 0.15}


@dataclasses.dataclass(frozen=True)
class VectorBenchResult:
  num_envs: int
  steps: int
  sequential_steps_per_s: float
  # (mode, nthread) -> copy steps/s.
  vector_steps_per_s: dict
  load_before: tuple
  load_after: tuple

  def ratio(self, mode: str, nthread: int) -> float:
    """Vector steps/s over the sequential single envs'."""
    return (self.vector_steps_per_s[(mode, nthread)] /
            self.sequential_steps_per_s)

  def format(self) -> str:
    lines = [f'{self.num_envs} copies x {self.steps} steps; load average '
             f'(1, 5, 15 min) before {_load(self.load_before)}, after '
             f'{_load(self.load_after)}, on {os.cpu_count()} CPUs',
             f'  sequential single envs: '
             f'{self.sequential_steps_per_s:9.0f} steps/s']
    for (mode, nthread), rate in self.vector_steps_per_s.items():
      lines.append(f'  vector mode={mode:5s} nthread={nthread}: {rate:9.0f} '
                   f'steps/s  x{self.ratio(mode, nthread):.2f}')
    return '\n'.join(lines)


def _load(load) -> str:
  return ', '.join(f'{x:.2f}' for x in load)


def bench_vector(num_envs: int = 16, steps: int = 200, rounds: int = 3,
                 threads=(1, 2), modes=vector.MODES) -> VectorBenchResult:
  """Best-of-`rounds` copy steps/s of each loop."""
  kwargs = {**TASK_KWARGS, 'episode_steps': steps + 1}
  actions = np.random.default_rng(0).uniform(-1.5, 1.5,
                                             (steps, num_envs, 8))
  load_before = os.getloadavg()
  singles = [suite.load('snake', 'track_velocity',
                        task_kwargs={**kwargs, 'random': i})
             for i in range(num_envs)]
  venvs = {(m, t): vector.make('snake', 'track_velocity', num_envs,
                               task_kwargs=kwargs, seed=0, nthread=t, mode=m)
           for m in modes for t in threads}
  best = {key: 0.0 for key in ['sequential', *venvs]}
  try:
    for _ in range(rounds):
      for env in singles:
        env.reset()
      start = time.perf_counter()
      for t in range(steps):
        for i, env in enumerate(singles):
          env.step(actions[t, i])
      elapsed = time.perf_counter() - start
      best['sequential'] = max(best['sequential'],
                               steps * num_envs / elapsed)
      for key, venv in venvs.items():
        venv.reset()
        start = time.perf_counter()
        for t in range(steps):
          venv.step(actions[t])
        elapsed = time.perf_counter() - start
        best[key] = max(best[key], steps * num_envs / elapsed)
  finally:
    for env in singles:
      env.close()
    for venv in venvs.values():
      venv.close()
  return VectorBenchResult(
      num_envs, steps, best.pop('sequential'), best, tuple(load_before),
      tuple(os.getloadavg()))


def main(argv=None) -> None:
  argv = sys.argv[1:] if argv is None else argv
  num_envs = int(argv[0]) if argv else 16
  steps = int(argv[1]) if len(argv) > 1 else 200
  print(bench_vector(num_envs, steps).format())


if __name__ == '__main__':
  main()
