"""Recording controllers' episodes: the library behind `snake-suite replay`.

`record(controller, v_t, seed, steps)` runs one episode of any
`agents.controllers.Controller` and captures it; `save_video` and
`save_montage` render captured episodes; `most_efficient_gait` picks the
least-power gait of a results table near a velocity.
"""

from __future__ import annotations

import os
import sys
from typing import Any, Mapping

import numpy as np

from snake_suite import suite
from snake_suite.agents import gait
from snake_suite.agents.controllers import Controller
from snake_suite.protocol import evaluation, tables
from snake_suite.visualisation import ppo_figures, recording, video

DEFAULT_TARGET_VELOCITY = 0.15  # m/s, the speed of the paper's comparison.
VIDEO_GAP_PX = 8  # black columns between side-by-side clips (even width).
GAIT_FIELDS = gait.PARAMETERS  # omega, y, amplitude_deg, lambda_deg


def most_efficient_gait(table: str | os.PathLike, target_velocity: float,
                        tolerance: float | None = None
                        ) -> tuple[dict[str, float], dict[str, Any]]:
  """The least-power gait of a results table that runs at about v_t.

  Args:
    table: A results table with gait parameter columns: a file such as
      `snake-suite grid-search`'s grid_results.csv, or 'shipped' for the
      package's grid-search table.
    target_velocity: v_t, m/s.
    tolerance: Largest |velocity_mps - v_t| of a candidate, m/s
      (`ppo_figures.SPEED_TOLERANCE` if None, as for the paper's Figure 5).

  Returns:
    (parameters by `GAIT_FIELDS` name, how the row was chosen).

  Raises:
    FileNotFoundError: No such table.
    ValueError: Missing columns, or no gait within the tolerance.
  """
  columns = gait.PARAMETER_COLUMNS
  tolerance = ppo_figures.SPEED_TOLERANCE if tolerance is None else tolerance
  rows = tables.table_or_shipped(None if str(table) == 'shipped' else table,
                                 'grid')
  missing = [columns[k] for k in GAIT_FIELDS if columns[k] not in rows]
  if missing:
    raise ValueError(f'The table {table} lacks the columns {missing}.')
  row = ppo_figures.most_efficient_at(rows, target_velocity, tolerance)
  if row is None:
    raise ValueError(f'No gait in the table {table} runs within {tolerance} '
                     f'm/s of v_t = {target_velocity} m/s.')
  params = {k: float(row[columns[k]]) for k in GAIT_FIELDS}
  chosen = dict(table=str(table), tolerance_mps=tolerance,
                velocity_mps=float(row['velocity_mps']),
                power_w=float(row['power_w']))
  return params, chosen


def record(controller: Controller, target_velocity: float, seed: int,
           steps: int | None, task: suite.TaskSpec | None = None,
           trajectory: evaluation.Trajectory | None = None):
  """Runs one episode of `controller`; returns (env, episode).

  Args:
    controller: What acts (`agents.controllers.resolve`).
    target_velocity: v_t, m/s (for tasks that take one).
    seed: The environment's seed.
    steps: Control steps to record (None: the whole episode).
    task: The task (default: the paper's `snake/track_velocity`).
    trajectory: This very episode, already simulated (the same controller,
      v_t, seed and task, by `evaluation.evaluate(..., trajectory=True)`):
      its first `steps` are recorded instead of simulating them again, and
      `env` is returned unstepped. The caller vouches that it is the same
      episode; one longer than `steps` must be of a task whose steps do not
      depend on the episode's length (`Trajectory.prefix`). One shorter
      (it diverged) is simulated again, which raises as it did.
  """
  task = task or suite.TaskSpec()
  task_kwargs = dict(task.task_kwargs, target_velocity=target_velocity)
  env = suite.load(task.domain, task.task,
                   task_kwargs=dict(task_kwargs, random=seed))
  metadata = dict(controller.metadata, seed=seed,
                  task=f'{task.domain}/{task.task}', task_kwargs=task_kwargs,
                  steps=steps)
  whole = env.task.episode_steps
  length = whole if steps is None else min(steps, whole)
  if trajectory is not None and 1 <= length <= trajectory.steps:
    return env, recording.episode_from_trajectory(
        recording.SnakeGeometry.from_snake(env.task.snake),
        trajectory.prefix(length), metadata)
  episode = recording.record_episode(env, controller.make(), steps, metadata)
  return env, episode


def display_problem() -> str | None:
  """None where `--spawn` can open a viewer window, else why not."""
  if sys.platform.startswith('linux') and not (
      os.environ.get('DISPLAY') or os.environ.get('WAYLAND_DISPLAY')):
    return 'there is no display (neither DISPLAY nor WAYLAND_DISPLAY is set)'
  if recording.viewer_executable() is None:
    return ("the Rerun viewer executable 'rerun' is not on PATH (it comes "
            "with 'pip install rerun-sdk')")
  return None


def describe(episode: recording.Episode) -> str:
  """One line of protocol figures (after the protocol's skip if long enough)."""
  skip = evaluation.SKIP_STEPS if episode.steps > evaluation.SKIP_STEPS else 0
  s = episode.summary(skip)
  return (f'{s["steps"]} steps (figures after step {skip}): v = '
          f'{s["velocity_mps"]:.3f} m/s (v_t {s["target_velocity_mps"]:.3f}), '
          f'P = {s["power_w"]:.3f} W, P / P_floor = {s["p_over_floor"]:.2f}, '
          f'return = {s["episode_return"]:.2f}')


def save_video(path: str, runs: Mapping[str, tuple[Any, recording.Episode]],
               width: int, height: int) -> None:
  """One video of recorded runs {name: (env, episode)}, side by side."""
  clips = [video.iter_frames(env, episode, width=width, height=height)
           for env, episode in runs.values()]
  fps = 1.0 / next(iter(runs.values()))[1].control_timestep
  gap = np.zeros((height, VIDEO_GAP_PX, 3), dtype=np.uint8)

  def side_by_side(frames):
    parts = [frames[0]]
    for frame in frames[1:]:
      parts += [gap, frame]
    return np.concatenate(parts, axis=1)
  path, count = video.write_video(
      path, (side_by_side(frames) for frames in zip(*clips)), fps=fps)
  print(f'Saved {path} ({count} frames at {fps:g} fps, left to right: '
        f'{", ".join(runs)})')


def save_montage(path: str, controller: Controller,
                 velocities: tuple[float, ...], start: int, seed: int,
                 steps: int | None, width: int, height: int,
                 task: suite.TaskSpec | None = None) -> None:
  """The paper's Figure 2: frames of `controller` at each velocity."""
  rows = []
  for v in velocities:
    env, episode = record(controller, v, seed, steps, task)
    shown = video.montage_steps(episode.control_timestep, start)
    if shown[-1] > episode.steps:
      raise ValueError(f'--montage-start {start} leaves too few steps in a '
                       f'{episode.steps}-step episode.')
    frames = video.render_frames(env, episode, shown, width=width,
                                 height=height)
    print(f'montage v_t = {v:g}: {describe(episode)}')
    rows.append((f'v_t = {v:g} m/s', frames,
                 [k * episode.control_timestep for k in shown]))
  path = video.save_montage(
      path, rows, title=f'{controller.metadata["controller"]}: '
      f'frames every {video.MONTAGE_INTERVAL_S * 1000:g} ms')
  print(f'Saved {path}')


