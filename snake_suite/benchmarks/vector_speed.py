"""Throughput of `wrappers.vector` against single envs and bare MuJoCo.

    snake-suite bench vector [--num-envs 16] [--steps 200]

Every loop steps N copies of track_velocity for `steps` control steps
(episodes longer than that, so no reset is timed) with the reference
gait's actions, recorded once in closed loop; copy i replays them from
offset 37 i, so the copies are in different states. The loops:
  * N single envs stepped in turn (`env.step`);
  * the vector env in each mode at each thread count;
  * bare `mujoco.rollout` of the same copies (their compiled models, the
    same ctrl held over each step's substeps) at each thread count: the
    physics alone, the ceiling.
Rounds alternate between the loops so that machine noise hits them alike;
each figure is the best round. Steps/s counts copy steps (N per batched
step). The printed ratios are the issue's: the batched vector env at 2
threads over 1 (goal >= 1.8) and over bare rollout at the same threads
(goal >= 0.9). The load average is printed beside them: on a loaded
2-core machine a second thread buys less.
"""

from __future__ import annotations

import dataclasses
import os
import time

import mujoco
import numpy as np
from mujoco import rollout

from snake_suite import suite
from snake_suite.agents import gait
from snake_suite.protocol import evaluation
from snake_suite.wrappers import vector

__all__ = ['TASK_KWARGS', 'THREAD_SCALING_GOAL', 'ROLLOUT_RATIO_GOAL',
    'VectorBenchResult', 'bench_vector', 'copy_actions', 'format_load']

TASK_KWARGS = {'target_velocity': 0.15}
THREAD_SCALING_GOAL = 1.8
# "One step, array-first" asks 0.9 (the vector env's first issue asked 0.85).
ROLLOUT_RATIO_GOAL = 0.9
_OFFSET = 37  # steps between the copies' starting points in the recording.


@dataclasses.dataclass(frozen=True)
class VectorBenchResult:
  num_envs: int
  steps: int
  sequential_steps_per_s: float
  # (mode, nthread) -> copy steps/s; mode 'rollout' is bare MuJoCo.
  vector_steps_per_s: dict
  load_before: tuple
  load_after: tuple

  def ratio(self, mode: str, nthread: int) -> float:
    """Vector steps/s over the sequential single envs'."""
    return (self.vector_steps_per_s[(mode, nthread)] /
            self.sequential_steps_per_s)

  def thread_scaling(self, mode: str = 'batched') -> float:
    rates = self.vector_steps_per_s
    return rates[(mode, 2)] / rates[(mode, 1)]

  def rollout_ratio(self, nthread: int, mode: str = 'batched') -> float:
    rates = self.vector_steps_per_s
    return rates[(mode, nthread)] / rates[('rollout', nthread)]

  def format(self) -> str:
    lines = [f'{self.num_envs} copies x {self.steps} steps of the reference '
             f'gait; load average (1, 5, 15 min) before '
             f'{format_load(self.load_before)}, after {format_load(self.load_after)}, on '
             f'{os.cpu_count()} CPUs',
             f'  sequential single envs:     '
             f'{self.sequential_steps_per_s:9.0f} steps/s']
    for (mode, nthread), rate in self.vector_steps_per_s.items():
      name = 'bare mujoco.rollout' if mode == 'rollout' else f'vector {mode}'
      lines.append(f'  {name:20s} nthread={nthread}: {rate:9.0f} steps/s  '
                   f'x{self.ratio(mode, nthread):.2f} of sequential')
    rates = self.vector_steps_per_s
    if ('batched', 1) in rates and ('batched', 2) in rates:
      lines.append(f'  batched, 2 threads over 1: '
                   f'x{self.thread_scaling():.2f} (goal >= '
                   f'{THREAD_SCALING_GOAL})')
    for nthread in (1, 2):
      if ('batched', nthread) in rates and ('rollout', nthread) in rates:
        lines.append(f'  batched over bare rollout, {nthread} thread(s): '
                     f'x{self.rollout_ratio(nthread):.2f} (goal >= '
                     f'{ROLLOUT_RATIO_GOAL})')
    return '\n'.join(lines)


def format_load(load) -> str:
  """A load average triple as the benchmarks print it."""
  return ', '.join(f'{x:.2f}' for x in load)


def copy_actions(num_envs: int, steps: int) -> np.ndarray:
  """(steps, N, 8): the reference gait's actions, copy i from offset 37 i."""
  recorded = evaluation.record_actions(
      gait.GaitEquation(*gait.REFERENCE_GAIT), steps + _OFFSET * num_envs)
  return np.stack([recorded[_OFFSET * i:_OFFSET * i + steps]
                   for i in range(num_envs)], axis=1)


class _BareRollout:
  """The copies' physics alone, through `mujoco.rollout` (threads in C)."""

  def __init__(self, envs, actions: np.ndarray, nthread: int):
    physics = [env.physics for env in envs]
    self._models = [p.model.ptr for p in physics]
    model = self._models[0]
    substeps = int(round(envs[0].control_timestep() / model.opt.timestep))
    ctrl = envs[0].task.snake.config.action_to_ctrl(actions)  # (T, N, nu)
    self._control = np.repeat(ctrl.transpose(1, 0, 2), substeps, axis=1)
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    self._initial = np.stack([
        _state(p.model.ptr, p.data.ptr, spec) for p in physics])
    self._data = [mujoco.MjData(model) for _ in range(max(nthread, 1))]
    self._state = np.empty(self._control.shape[:2] + (
        mujoco.mj_stateSize(model, spec),))
    self._sensordata = np.empty(self._control.shape[:2] + (
        model.nsensordata,))
    self._runner = rollout.Rollout(nthread=nthread if nthread > 1 else 0)

  def run(self) -> None:
    self._runner.rollout(self._models, self._data, self._initial,
                         self._control, state=self._state,
                         sensordata=self._sensordata)

  def close(self) -> None:
    self._runner.close()


def _state(model, data, spec) -> np.ndarray:
  state = np.empty(mujoco.mj_stateSize(model, spec))
  mujoco.mj_getState(model, data, state, spec)
  return state


def bench_vector(num_envs: int = 16, steps: int = 200, rounds: int = 3,
                 threads=(1, 2), modes=vector.MODES) -> VectorBenchResult:
  """Best-of-`rounds` copy steps/s of each loop."""
  kwargs = {**TASK_KWARGS, 'episode_steps': steps + 1}
  actions = copy_actions(num_envs, steps)
  load_before = os.getloadavg()
  singles = [suite.load('snake', 'track_velocity',
                        task_kwargs={**kwargs, 'random': i})
             for i in range(num_envs)]
  for env in singles:
    env.reset()
  venvs = {(m, t): vector.make('snake', 'track_velocity', num_envs,
                               task_kwargs=kwargs, seed=0, nthread=t, mode=m)
           for m in modes for t in threads}
  bare = {('rollout', t): _BareRollout(singles, actions, t) for t in threads}
  best = {key: 0.0 for key in ['sequential', *venvs, *bare]}

  def timed(key, function) -> None:
    start = time.perf_counter()
    function()
    best[key] = max(best[key], steps * num_envs / (
        time.perf_counter() - start))

  def sequential() -> None:
    for t in range(steps):
      for i, env in enumerate(singles):
        env.step(actions[t, i])

  try:
    for _ in range(rounds):
      for env in singles:
        env.reset()
      timed('sequential', sequential)
      for key, venv in venvs.items():
        venv.reset()
        timed(key, lambda: [venv.step(a) for a in actions])
      for key, runner in bare.items():
        timed(key, runner.run)
  finally:
    for env in singles:
      env.close()
    for venv in venvs.values():
      venv.close()
    for runner in bare.values():
      runner.close()
  return VectorBenchResult(
      num_envs, steps, best.pop('sequential'), best, tuple(load_before),
      tuple(os.getloadavg()))
