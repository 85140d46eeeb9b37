"""The core's physics call against one `mujoco.rollout` call per copy-step.

    snake-suite bench substeps [--num-envs 16] [--steps 200] [--rounds 3]

"One step, array-first" names a lever for the vector env's speed: run a
step's substeps in one C call (`mujoco.rollout`, with the joint torque
sensors for the power), so that a copy's physics takes the GIL once
instead of once per substep. This measures that lever on the copies the
vector benchmark steps (`vector_speed`: track_velocity, the reference
gait's actions, copy i from offset 37 i):

  * 'substeps': `snake.step_substeps` per copy, as `Core.step` runs it
    (mj_step2, mj_step x (n - 1), mj_step1, the power after each
    integration);
  * 'rollout': per copy one `Rollout.rollout` of n steps from the copy's
    own MjData (its state, warm start and ctrl passed in; the power from
    the torque sensors and the returned joint velocities; the stale head
    reading and a closing mj_step1 as the core takes them).

Both at 1 and 2 threads (the copies in two contiguous halves, a thread
each, as the vector env splits them), and the substep loop also with the
copies split interleaved (even / odd) and as one pool task per copy, to see
whether the halves' uneven costs hold the second thread back; alternating
rounds, the best of each. Each loop
steps its own MjData copies from the same start, and the run checks that
both end bit for bit alike (positions, velocities, warm start, sensors,
every substep's power), so the comparison is of one computation done two
ways.

The rollout must be given the copy's own MjData: its output state
(mjSTATE_FULLPHYSICS) has no warm start, so one C call over all copies
with a data per thread would lose each copy's `qacc_warmstart` and change
the trajectories (and rollout stops a copy at its first MuJoCo warning and
clears the warning counters the core's divergence check reads).
"""

from __future__ import annotations

import concurrent.futures
import copy
import dataclasses
import os
import time

import mujoco
import numpy as np
from mujoco import rollout

from snake_suite import suite
from snake_suite.benchmarks import vector_speed
from snake_suite.tasks import snake

__all__ = ['SubstepBenchResult', 'bench_substeps']

_FULL = mujoco.mjtState.mjSTATE_FULLPHYSICS
_CTRL = mujoco.mjtState.mjSTATE_CTRL.value
# What is timed: (way, how the copies are split over the threads).
_TIMED = (('substeps', 'one thread'), ('substeps', 'halves'),
          ('substeps', 'interleaved'), ('substeps', 'per copy'),
          ('rollout', 'one thread'), ('rollout', 'halves'))


@dataclasses.dataclass(frozen=True)
class SubstepBenchResult:
  num_envs: int
  steps: int
  # (way, split) -> copy steps/s; way 'substeps' or 'rollout', split
  # 'one thread', 'halves', 'interleaved' or 'per copy' (2 threads).
  steps_per_s: dict
  identical: bool  # both ways left every copy bit for bit alike.
  load_before: tuple
  load_after: tuple

  def format(self) -> str:
    rates = self.steps_per_s
    lines = [f'{self.num_envs} copies x {self.steps} steps of the reference '
             f'gait, physics only; load average before '
             f'{vector_speed.format_load(self.load_before)}, after '
             f'{vector_speed.format_load(self.load_after)}, on '
             f'{os.cpu_count()} CPUs']
    for (way, split), rate in rates.items():
      lines.append(f'  {way:9s} {split:12s}: {rate:8.0f} steps/s '
                   f'({1e6 / rate:6.1f} us per copy-step)')
    for split in ('one thread', 'halves'):
      ratio = rates[('rollout', split)] / rates[('substeps', split)]
      lines.append(f'  rollout over substeps, {split}: x{ratio:.2f}')
    for way, split in _TIMED:
      if split != 'one thread':
        lines.append(f'  {way} {split} over one thread: '
                     f'x{rates[(way, split)] / rates[(way, "one thread")]:.2f}')
    lines.append('  the two ways end bit for bit alike: '
                 f'{"yes" if self.identical else "NO"}')
    return '\n'.join(lines)


class _Copies:
  """Own MjData copies of the envs' physics, stepped one of the two ways."""

  def __init__(self, envs, ctrl: np.ndarray, way: str):
    self.models = [env.physics.model.ptr for env in envs]
    self.datas = [copy.copy(env.physics.data.ptr) for env in envs]
    self.ctrl = ctrl  # (steps, N, nu)
    self.way = way
    task = envs[0].task
    model = self.models[0]
    self.n_sub = int(task.physics_steps_per_control_step)
    self.centre = int(envs[0].physics.bind(
        task.snake.head_centre_site).element_id)
    self.power = np.zeros((ctrl.shape[0], len(envs), self.n_sub, model.nv))
    self.stale = np.zeros((len(envs), 2))
    n_state = mujoco.mj_stateSize(model, _FULL)
    self._initial = [np.empty((1, n_state)) for _ in envs]
    self._warmstart = [np.empty((1, model.nv)) for _ in envs]
    self._control = [np.empty((1, self.n_sub, model.nu)) for _ in envs]
    self._state = [np.empty((1, self.n_sub, n_state)) for _ in envs]
    self._sensors = [np.empty((1, self.n_sub, model.nsensordata))
                     for _ in envs]
    self._runners = [rollout.Rollout(nthread=0) for _ in envs]
    joints = envs[0].physics.bind(task.snake.joints)
    self._dof = np.asarray(joints.dofadr)
    torques = [envs[0].physics.bind(s) for s in
               task.snake.mjcf_model.sensor.jointactuatorfrc]
    self._torque = np.array([int(s.adr) for s in torques])
    self._qvel = 1 + model.nq + self._dof  # in the state: time, qpos, qvel.

  def step(self, t: int, chunk) -> None:
    for i in chunk:
      model, data = self.models[i], self.datas[i]
      data.ctrl[:] = self.ctrl[t, i]
      if self.way == 'substeps':
        snake.step_substeps(model, data, self.power[t, i], self.centre,
                            self.stale[i])
        continue
      mujoco.mj_getState(model, data, self._initial[i][0], _FULL)
      self._warmstart[i][0] = data.qacc_warmstart
      self._control[i][0] = self.ctrl[t, i]
      self._runners[i].rollout(
          [model], [data], self._initial[i], self._control[i],
          control_spec=_CTRL, skip_checks=True, nstep=self.n_sub,
          initial_warmstart=self._warmstart[i], state=self._state[i],
          sensordata=self._sensors[i], chunk_size=1)
      self.power[t, i][:, self._dof] = (
          self._sensors[i][0][:, self._torque]
          * self._state[i][0][:, self._qvel])
      self.stale[i] = data.site_xpos[self.centre, :2]
      mujoco.mj_step1(model, data)

  def close(self) -> None:
    for runner in self._runners:
      runner.close()


def _alike(a: _Copies, b: _Copies) -> bool:
  fields = ('qpos', 'qvel', 'qacc_warmstart', 'sensordata', 'site_xpos')
  dof = a._dof  # pylint: disable=protected-access
  return (all(np.array_equal(getattr(x, f), getattr(y, f))
              for x, y in zip(a.datas, b.datas) for f in fields)
          and np.array_equal(a.power[..., dof], b.power[..., dof])
          and np.array_equal(a.stale, b.stale))


def bench_substeps(num_envs: int = 16, steps: int = 200,
                   rounds: int = 3) -> SubstepBenchResult:
  """Best-of-`rounds` copy steps/s of both ways at 1 and 2 threads."""
  load_before = os.getloadavg()
  actions = vector_speed.copy_actions(num_envs, steps)
  envs = [suite.load('snake', 'track_velocity', task_kwargs={
      **vector_speed.TASK_KWARGS, 'episode_steps': steps + 1, 'random': i})
          for i in range(num_envs)]
  for env in envs:
    env.reset()
  ctrl = envs[0].task.snake.config.action_to_ctrl(actions)
  try:
    copies_range = np.arange(num_envs)
    splits = {'one thread': None,
              'halves': [c.tolist() for c in np.array_split(copies_range, 2)
                         if len(c)],
              'interleaved': [copies_range[k::2].tolist() for k in range(2)
                              if num_envs > k],
              'per copy': [[i] for i in range(num_envs)]}
    best = {key: 0.0 for key in _TIMED}
    identical = True
    with concurrent.futures.ThreadPoolExecutor(2) as pool:
      for _ in range(rounds):
        finished = {}
        for way, split in _TIMED:
          copies = _Copies(envs, ctrl, way)
          chunks = splits[split]
          start = time.perf_counter()
          for t in range(steps):
            if chunks is None:
              copies.step(t, range(num_envs))
            else:
              for future in [pool.submit(copies.step, t, c) for c in chunks]:
                future.result()
          rate = steps * num_envs / (time.perf_counter() - start)
          best[(way, split)] = max(best[(way, split)], rate)
          copies.close()
          finished[(way, split)] = copies
        reference = finished[('substeps', 'one thread')]
        identical &= all(_alike(reference, other)
                         for other in finished.values())
  finally:
    for env in envs:
      env.close()
  return SubstepBenchResult(num_envs, steps, best, identical,
                            tuple(load_before), tuple(os.getloadavg()))
