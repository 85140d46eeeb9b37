"""`snake-suite bench`: environment throughput against raw MuJoCo, side by side.

Physics dominates the cost of everything in this project, so the figure that
matters is how close `env.step` comes to the raw physics it wraps: the ratio
env steps/s / (raw physics steps/s / substeps), measured in one run on the
same compiled model while the snake slithers under a gait. Rounds alternate
between the loops so that machine noise hits them alike; each figure is
the best round. Beside them, the same task in composer's own loop (a
subclass that does not declare `STEPS_ON_CORE`), where a task the core does
not step runs.
"""

from __future__ import annotations

import dataclasses
import os
import time

import mujoco
import numpy as np

from snake_suite import suite
from snake_suite.agents import gait
from snake_suite.protocol import evaluation
from snake_suite.tasks import snake

# Issue 21's goal for env.step over raw mj_step.
GOAL_RATIO = 0.9


class _OffCoreTask(snake.TrackVelocity):
  """The velocity task off the core: composer's own loop."""


@dataclasses.dataclass(frozen=True)
class BenchResult:
  raw_physics_steps_per_s: float
  env_steps_per_s: float
  substeps: int
  composer_steps_per_s: float | None = None

  @property
  def ratio(self) -> float:
    """env steps/s over the raw rate of whole control steps."""
    return self.env_steps_per_s / (self.raw_physics_steps_per_s /
                                   self.substeps)


def bench_env(steps: int = 1000, rounds: int = 3) -> BenchResult:
  """Times `rounds` episodes of each loop and keeps the best of each.

  Both loops replay the same controls: the reference gait's actions,
  recorded once in closed loop.
  """
  actions = evaluation.record_actions(gait.GaitEquation(*gait.REFERENCE_GAIT),
                                      steps)
  task_kwargs = {'target_velocity': 0.15, 'episode_steps': steps + 1}
  env = suite.load('snake', 'track_velocity',
                   task_kwargs={**task_kwargs, 'random': 0})
  env.reset()
  off_core = snake.make_environment(_OffCoreTask, random=0,
                                task_kwargs=task_kwargs)
  physics = env.physics
  model = physics.model.ptr
  substeps = int(round(env.control_timestep() / model.opt.timestep))
  ctrl = env.task.snake.config.action_to_ctrl(actions)
  spec = mujoco.mjtState.mjSTATE_INTEGRATION
  initial = np.empty(mujoco.mj_stateSize(model, spec))
  mujoco.mj_getState(model, physics.data.ptr, initial, spec)
  data = mujoco.MjData(model)
  raw_times, env_times, composer_times = [], [], []
  for _ in range(rounds):
    mujoco.mj_setState(model, data, initial, spec)
    mujoco.mj_forward(model, data)
    start = time.perf_counter()
    for u in ctrl:
      data.ctrl[:] = u
      mujoco.mj_step(model, data, substeps)
    raw_times.append(time.perf_counter() - start)

    env.reset()
    start = time.perf_counter()
    for action in actions:
      env.step(action)
    env_times.append(time.perf_counter() - start)

    off_core.reset()
    start = time.perf_counter()
    for action in actions:
      off_core.step(action)
    composer_times.append(time.perf_counter() - start)
  return BenchResult(raw_physics_steps_per_s=steps * substeps / min(raw_times),
                     env_steps_per_s=steps / min(env_times), substeps=substeps,
                     composer_steps_per_s=steps / min(composer_times))


def format_result(result: BenchResult) -> str:
  raw_control = result.raw_physics_steps_per_s / result.substeps
  return '\n'.join([
      f'load average (1 min): {os.getloadavg()[0]:.2f}',
      f'raw physics (mj_step, {result.substeps} substeps/step): '
      f'{result.raw_physics_steps_per_s:,.0f} physics steps/s '
      f'= {raw_control:,.0f} control steps/s',
      f'env.step:                                 '
      f'{result.env_steps_per_s:,.0f} env steps/s',
      f'ratio env / raw: {result.ratio:.2f} (goal >= {GOAL_RATIO})',
  ] + ([] if result.composer_steps_per_s is None else [
      f'composer\'s own loop (a task off the core): '
      f'{result.composer_steps_per_s:,.0f} env steps/s; env.step on the '
      f'core / composer\'s loop: '
      f'{result.env_steps_per_s / result.composer_steps_per_s:.2f}']))

