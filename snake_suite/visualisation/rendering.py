"""Offscreen frames of a running snake environment from a tracking camera.

The camera is a free `mujoco.MjvCamera` of type `mjCAMERA_TRACKING` that
follows the snake's root body: it lives outside the model on purpose. A
camera element added to the MJCF (the snake's or the arena's: the arena
is the root entity, so both are in its XML) would change
`evaluation.model_fingerprint`, the sha256 of that XML which every shipped
artefact stores and `reproduce` checks, and so refuse every shipped table
and policy although no simulated number would move. The same camera
renders the Gym adapters' `render()` frames and the videos and montages
of `visualisation.video`.

`rendering_problem` is the one probe of whether MuJoCo can render
offscreen here: the videos, `snake-suite replay`, the Gym adapters and the
tracking tasks' head camera all ask it. The module imports nothing of
snake_suite, so that the tasks, below the rest of `visualisation`, may.

Rendering needs an OpenGL backend (`MUJOCO_GL`: snake_suite sets 'egl'
unless set; 'osmesa' also works headless); where none works the functions
here raise `RenderingUnavailableError` saying what to install.
"""

from __future__ import annotations

import functools
import os
import subprocess
import sys

import mujoco
import numpy as np

__all__ = ['WIDTH', 'HEIGHT', 'CAMERA_DISTANCE', 'CAMERA_ELEVATION',
           'CAMERA_AZIMUTH', 'RenderingUnavailableError', 'rendering_problem',
           'require_rendering', 'tracking_camera', 'TrackingRenderer']

WIDTH, HEIGHT = 320, 240  # px: Mesa's software EGL renders ~20 frames/s.
CAMERA_DISTANCE = 3.5  # m from the centre of mass: the 3.15 m snake fits.
CAMERA_ELEVATION = -70.0  # deg, looking down at the floor.
CAMERA_AZIMUTH = 90.0  # deg: the snake's +x heading runs left to right.

INSTALL_HINT = (
    'Offscreen rendering needs an OpenGL backend: MUJOCO_GL=egl needs '
    "libEGL and Mesa (Debian: 'apt-get install libegl1 libgl1-mesa-dri'); "
    "MUJOCO_GL=osmesa needs 'apt-get install libosmesa6' and "
    "'pip install PyOpenGL'; MUJOCO_GL=glfw needs a display.")
_PROBE = """
import mujoco
model = mujoco.MjModel.from_xml_string(
    '<mujoco><worldbody><geom size="1"/></worldbody></mujoco>')
with mujoco.Renderer(model, 8, 8) as renderer:
  renderer.update_scene(mujoco.MjData(model))
  assert renderer.render().shape == (8, 8, 3)
"""


class RenderingUnavailableError(RuntimeError):
  """No OpenGL backend or no video writer: the message says what to install."""


@functools.lru_cache(maxsize=None)
def rendering_problem() -> str | None:
  """None where offscreen rendering works, else why not and what to install.

  Probes in a subprocess: a broken GL driver may abort a process rather than
  raise.
  """
  env = dict(os.environ)
  env.setdefault('MUJOCO_GL', 'egl')
  try:
    result = subprocess.run([sys.executable, '-c', _PROBE], env=env,
                            capture_output=True, text=True, timeout=120)
  except (OSError, subprocess.TimeoutExpired) as e:
    return f'The rendering probe failed to run ({e}). {INSTALL_HINT}'
  if result.returncode:
    last = (result.stderr.strip().splitlines() or ['no output'])[-1]
    return (f"MuJoCo cannot render offscreen with MUJOCO_GL="
            f"{env['MUJOCO_GL']!r} ({last}). {INSTALL_HINT}")
  return None


def require_rendering() -> None:
  """Raises `RenderingUnavailableError` unless offscreen rendering works."""
  problem = rendering_problem()
  if problem:
    raise RenderingUnavailableError(problem)


def tracking_camera(physics, snake):
  """A free camera that follows the snake's centre of mass from above."""
  camera = mujoco.MjvCamera()
  camera.type = mujoco.mjtCamera.mjCAMERA_TRACKING
  camera.trackbodyid = int(physics.bind(snake.root_body).element_id)
  camera.distance = CAMERA_DISTANCE
  camera.elevation = CAMERA_ELEVATION
  camera.azimuth = CAMERA_AZIMUTH
  return camera


class TrackingRenderer:
  """Renders a composer environment's current state from `tracking_camera`.

  Reads the physics as it is (the simulation is not touched). The
  `mujoco.Renderer` is built on first use and rebuilt when composer
  recompiles the model (a reset under the robustness options may), since a
  renderer is bound to one `MjModel`.

  Args:
    env: A snake task's environment (`env.physics`, `env.task.snake`).
    width, height: Frame size in px.
  """

  def __init__(self, env, width: int = WIDTH, height: int = HEIGHT):
    self._env = env
    self._width, self._height = int(width), int(height)
    self._renderer = None
    self._model = None
    self._camera = None

  def render(self) -> np.ndarray:
    """A uint8 frame of shape (height, width, 3).

    Raises:
      RenderingUnavailableError: No OpenGL backend works.
    """
    physics = self._env.physics
    model = physics.model.ptr
    if self._renderer is None or model is not self._model:
      require_rendering()
      self.close()
      if (self._width > model.vis.global_.offwidth or
          self._height > model.vis.global_.offheight):
        raise ValueError(
            f'frame {self._width}x{self._height} exceeds the model\'s '
            f'offscreen buffer {model.vis.global_.offwidth}x'
            f'{model.vis.global_.offheight}.')
      self._renderer = mujoco.Renderer(model, self._height, self._width)
      self._model = model
      self._camera = tracking_camera(physics, self._env.task.snake)
    self._renderer.update_scene(physics.data.ptr, camera=self._camera)
    return self._renderer.render()

  def close(self) -> None:
    """Frees the GL context; idempotent (the next `render` makes a new one)."""
    if self._renderer is not None:
      self._renderer.close()
    self._renderer = self._model = self._camera = None
