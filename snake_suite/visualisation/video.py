"""Videos and the paper's montage (Figure 2) of recorded episodes.

Frames are rendered after the episode from its recorded joint positions
(`Episode.qpos`) with `mujoco.Renderer` and a free `mujoco.MjvCamera` that
tracks the snake's centre of mass: the model gets no camera, and the
episode's own simulation is not touched. Rendering needs an OpenGL backend
(`MUJOCO_GL`, which snake_suite sets to 'egl' unless set); videos need
imageio with its ffmpeg plugin. Where either is missing, the functions here
raise `rendering.RenderingUnavailableError` saying what to install.
"""

from __future__ import annotations

import importlib.util
import pathlib
from typing import Iterable, Iterator, Sequence

import mujoco
import numpy as np

from snake_suite.visualisation import recording, rendering

MONTAGE_INTERVAL_S = 0.15  # s between montage frames, the paper's 3 steps.
MONTAGE_FRAMES = 8  # frames per montage row.
MONTAGE_VELOCITIES = (0.05, 0.25)  # m/s, the paper's two rows.


def video_writer_problem() -> str | None:
  """None where mp4 files can be written, else what to install."""
  missing = [name for name in ('imageio', 'imageio_ffmpeg')
             if importlib.util.find_spec(name) is None]
  if missing:
    return (f"Writing mp4 needs imageio and imageio-ffmpeg ({', '.join(missing)} "
            "missing): "
            "'pip install imageio imageio-ffmpeg'.")
  return None


def _require(problem: str | None) -> None:
  if problem:
    raise rendering.RenderingUnavailableError(problem)


def iter_frames(env, episode: recording.Episode,
                steps: Sequence[int] | None = None,
                width: int = rendering.WIDTH,
                height: int = rendering.HEIGHT) -> Iterator[np.ndarray]:
  """Renders an episode's states from the tracking camera, one at a time.

  Args:
    env: The environment the episode ran in (its model is rendered; its
      state is left as it is).
    episode: An episode with `qpos` (recorded by `EpisodeCapture`).
    steps: Which states (0 = after reset); all of them if None.
    width, height: Frame size in px.

  Yields:
    uint8 frames of shape (height, width, 3).

  Raises:
    RenderingUnavailableError: No OpenGL backend works.
    ValueError: The episode has no qpos, or a step is out of range.
  """
  if episode.qpos is None:
    raise ValueError('The episode has no qpos to render: record it with '
                     'EpisodeCapture (or pass qpos to Episode).')
  steps = range(episode.steps + 1) if steps is None else list(steps)
  if any(not 0 <= k <= episode.steps for k in steps):
    raise ValueError(f'steps must lie in [0, {episode.steps}].')
  _require(rendering.rendering_problem())
  return _frames(env, episode.qpos, steps, width, height)


def _frames(env, qpos, steps, width, height) -> Iterator[np.ndarray]:
  model = env.physics.model.ptr
  if (width > model.vis.global_.offwidth or
      height > model.vis.global_.offheight):
    model = model.__copy__()
    model.vis.global_.offwidth = max(width, model.vis.global_.offwidth)
    model.vis.global_.offheight = max(height, model.vis.global_.offheight)
  data = mujoco.MjData(model)
  camera = rendering.tracking_camera(env.physics, env.task.snake)
  with mujoco.Renderer(model, height, width) as renderer:
    for k in steps:
      data.qpos[:] = qpos[k]
      mujoco.mj_forward(model, data)
      renderer.update_scene(data, camera=camera)
      yield renderer.render()


def render_frames(env, episode: recording.Episode,
                  steps: Sequence[int] | None = None,
                  width: int = rendering.WIDTH,
                  height: int = rendering.HEIGHT) -> np.ndarray:
  """`iter_frames` as one array, shape (len(steps), height, width, 3)."""
  return np.stack(list(iter_frames(env, episode, steps, width, height)))


def write_video(path: str | pathlib.Path, frames: Iterable[np.ndarray],
                fps: float) -> tuple[pathlib.Path, int]:
  """Writes uint8 frames (each (H, W, 3)) to an mp4 file (H.264).

  Frames are streamed to the encoder: an iterator keeps memory flat.

  Returns:
    (path, number of frames).

  Raises:
    RenderingUnavailableError: imageio or imageio-ffmpeg is missing.
  """
  _require(video_writer_problem())
  # Local: imageio is optional (the `video` extra), checked just above.
  import imageio.v2 as imageio
  path = pathlib.Path(path)
  path.parent.mkdir(parents=True, exist_ok=True)
  count = 0
  with imageio.get_writer(path, fps=fps, codec='libx264',
                          macro_block_size=8) as writer:
    for frame in frames:
      writer.append_data(frame)
      count += 1
  return path, count


def montage_steps(control_timestep: float, start: int,
                  n_frames: int = MONTAGE_FRAMES,
                  interval_s: float = MONTAGE_INTERVAL_S) -> list[int]:
  """The states shown: every `interval_s` from step `start`.

  Raises:
    ValueError: The interval is not a whole number of control steps.
  """
  stride = interval_s / control_timestep
  if abs(stride - round(stride)) > 1e-6 or round(stride) < 1:
    raise ValueError(f'interval_s {interval_s} is not a whole number of '
                     f'{control_timestep} s control steps.')
  return [start + i * round(stride) for i in range(n_frames)]


def save_montage(path: str | pathlib.Path,
                 rows: Sequence[tuple[str, np.ndarray, Sequence[float]]],
                 title: str | None = None) -> pathlib.Path:
  """Draws frame rows like the paper's Figure 2 and saves the figure.

  Args:
    path: Image file (png, pdf...).
    rows: (label, frames (n, H, W, 3), frame times in s) per row.
    title: Figure title.
  """
  # Local: pyplot only for this figure, imported after choosing the
  # headless Agg backend (videos need none).
  import matplotlib
  matplotlib.use('Agg')
  import matplotlib.pyplot as plt
  n_cols = max(len(frames) for _, frames, _ in rows)
  height, width = rows[0][1].shape[1:3]
  fig, axes = plt.subplots(
      len(rows), n_cols, squeeze=False,
      figsize=(1.6 * n_cols, (1.6 * height / width + 0.3) * len(rows) + 0.4))
  for r, (label, frames, times) in enumerate(rows):
    for c, ax in enumerate(axes[r]):
      ax.set_xticks([])
      ax.set_yticks([])
      if c < len(frames):
        ax.imshow(frames[c])
        ax.set_title(f'{times[c]:.2f} s', fontsize=7)
      else:
        ax.axis('off')
    axes[r][0].set_ylabel(label, fontsize=8)
  if title:
    fig.suptitle(title, fontsize=9)
  fig.tight_layout()
  path = pathlib.Path(path)
  path.parent.mkdir(parents=True, exist_ok=True)
  fig.savefig(path, dpi=150)
  plt.close(fig)
  return path
