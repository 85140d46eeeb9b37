"""The task's kinematic figures as pure, vectorised numpy functions.

The dm_env task (one snake) and the batched engine (many snakes at once)
both compute their velocities and the gait's steering input here, so that
the two engines agree to rounding. Every function broadcasts over leading
batch axes; positions are world coordinates in metres.
"""

from __future__ import annotations

import numpy as np

__all__ = ['TARGET_DISTANCE', 'heading', 'progress_velocity', 'target_point',
    'head_progress', 'yaw', 'heading_error']

# The authors place a target point this far ahead of the head, on the world
# x axis, at the start of every step: their velocity is the head's progress
# towards it and their gait steers at it.
TARGET_DISTANCE = 2.0  # m
_MIN_CHORD = 1e-9  # m: a shorter tail-to-head chord falls back to +x.


def heading(head_xy: np.ndarray, tail_xy: np.ndarray) -> np.ndarray:
  """Horizontal unit vectors from tail tip to head tip, shape (..., 2).

  Where the chord is shorter than 1 nm (never, for a snake) it is +x.
  """
  chord = np.asarray(head_xy)[..., :2] - np.asarray(tail_xy)[..., :2]
  norm = np.hypot(chord[..., 0], chord[..., 1])[..., None]
  if np.all(norm > _MIN_CHORD):  # always, for a snake: the cheap path.
    return chord / norm
  safe = np.where(norm > _MIN_CHORD, norm, 1.0)
  return np.where(norm > _MIN_CHORD, chord / safe, np.array([1.0, 0.0]))


def progress_velocity(com_start: np.ndarray, com_end: np.ndarray,
                      unit_heading: np.ndarray, dt: float) -> np.ndarray:
  """Centre-of-mass displacement along the heading, per second (m/s)."""
  d = np.asarray(com_end)[..., :2] - np.asarray(com_start)[..., :2]
  h = np.asarray(unit_heading)
  return (d[..., 0] * h[..., 0] + d[..., 1] * h[..., 1]) / dt


def target_point(root_xy: np.ndarray,
                 distance: float = TARGET_DISTANCE) -> np.ndarray:
  """The authors' target: `distance` ahead of the head root on the x axis."""
  root = np.asarray(root_xy, dtype=np.float64)
  out = np.zeros(root.shape[:-1] + (2,))
  out[..., 0] = root[..., 0] + distance
  return out


def head_progress(head_start: np.ndarray, head_end: np.ndarray,
                  target_xy: np.ndarray, dt: float) -> np.ndarray:
  """The authors' velocity: the head's approach to the target, per second.

  (distance before - distance after) / dt, with the head at its box centre.
  """
  t = np.asarray(target_xy)
  before = np.asarray(head_start)[..., :2] - t
  after = np.asarray(head_end)[..., :2] - t
  return (np.hypot(before[..., 0], before[..., 1]) -
          np.hypot(after[..., 0], after[..., 1])) / dt


def yaw(xmat: np.ndarray) -> np.ndarray:
  """Yaw (rad) of bodies from their flattened rotation matrices (..., 9)."""
  m = np.asarray(xmat)
  return np.arctan2(m[..., 3], m[..., 0])


def heading_error(head_yaw: np.ndarray, camera_xy: np.ndarray,
                  target_xy: np.ndarray) -> np.ndarray:
  """Head yaw minus the bearing of the target from the head camera, rad.

  The authors' steering input: positive when the head points left of the
  target. (They take atan of the slope; atan2 is the same while the target
  is ahead in x, which it always is, 2 m in front of the head.)
  """
  d = np.asarray(target_xy) - np.asarray(camera_xy)[..., :2]
  return np.asarray(head_yaw) - np.arctan2(d[..., 1], d[..., 0])
