"""Target tracking: follow a point that moves along a track, at a set distance.

The task of the authors' follow-up work (Bing et al., Frontiers in
Neurorobotics 2020): a target moves along a line, wave, zigzag, circle or
random track and stays ahead of the snake's head; the reward keeps the head
at a set distance from it. Every constant below names where in the authors'
repository (`zhenshan-bing/RL_Snake`, package `gym_mujoco_planar_snake`) it
comes from: `benchmark/tracks_generator.py` (commit e413ec3, their track
generator, "TG" below) and `envs/mujoco_15/mujoco_planar_snake_cars_cam.py`
(commit 0137a80, their tracking environments, "ENV" below).

How the target moves (TG, every `gen_*_step`), once per control step, before
the physics: with d the head-to-target distance, a target closer than
`min_distance` jumps ahead along the track until it is `min_distance` away;
one further than `max_distance` waits; otherwise it advances by
`target_velocity * dt` along the track. Here each track is a curve sampled
at a uniform arc length, so "along the track" is exact for every shape (the
authors advance x and correct the wave's and zigzag's speed approximately).

Reward (ours, in [0, 1]): r = max(0, 1 - |d - d*| / w), peaking at the set
distance d* = 4 m, with w = 2 m, half the distance band [2, 6] m. The
authors reward the change of the same closeness over the step,
(|d* - d_before| - |d* - d_after|) / w (ENV, `MujocoPlanarSnakeCarsCamEnv`),
which sums to the closeness gained over an episode; `reward_mode='authors'`
selects it.

The head is the head module's box centre (the authors' `head` geom) and the
target's bearing is taken from the head camera at the module's front end
(their `get_target_z_degree_angle`), as the velocity task's `heading_error`.
"""

from __future__ import annotations

import collections
import math
from typing import Callable, Sequence

import mujoco
import numpy as np
from dm_control.composer.observation import observable

from snake_suite.physics import kinematics
from snake_suite.tasks import snake
from snake_suite.tasks.config import (
  MAX_DISTANCE,
  MIN_DISTANCE,
  REWARD_MODES,
  SET_DISTANCE,
  TARGET_SPEED,
  TRACKS,
  TrackingConfig,
)
from snake_suite.visualisation import rendering

__all__ = ['TRACKS', 'SET_DISTANCE', 'MIN_DISTANCE', 'MAX_DISTANCE',
    'DISTANCE_RANGE', 'TARGET_SPEED', 'REWARD_MODES', 'TRACK_SPACING',
    'WAVE_START', 'WAVE_AMPLITUDE', 'WAVE_NUMBER', 'ZIGZAG_START',
    'ZIGZAG_HEIGHT', 'ZIGZAG_FREQUENCY', 'ZIGZAG_OFFSET', 'CIRCLE_RADIUS',
    'RANDOM_SEGMENTS', 'RANDOM_SEGMENT_LENGTH', 'RANDOM_MAX_TURN_DEG',
    'TARGET_RADIUS', 'TARGET_HEIGHT', 'CAMERA_WIDTH', 'CAMERA_HEIGHT',
    'CAMERA_ROW', 'LUMINANCE', 'TRACKING_KEYS', 'Track', 'make_track',
    'move_target', 'tracking_reward', 'authors_tracking_reward',
    'tracking_error', 'mean_tracking_error', 'wrap_angle',
    'HeadCameraUnavailableError', 'TrackTarget',
    'follow_line', 'follow_wave', 'follow_zigzag', 'follow_circle',
    'follow_random']

# --- The target's motion and the reward (TG's constructor; ENV): the
# tracks, distances, speed and reward modes are `TrackingConfig`'s defaults,
# in `snake_suite.tasks.config`.
# m: ENV `distance_range` = (max - min) / 2, the reward's width.
DISTANCE_RANGE = (MAX_DISTANCE - MIN_DISTANCE) / 2

# --- Track shapes. Every track starts at the origin heading +x. -------------
TRACK_SPACING = 0.02  # m between track samples (ours: 1/3 of a 6 cm step).
# Wave (TG `gen_wave_step`): straight to x = 5 m, then y = 5 sin(0.2 (x - 5)).
WAVE_START = 5.0  # m
WAVE_AMPLITUDE = 5.0  # m
WAVE_NUMBER = 0.2  # rad/m (TG calls it `period`): a 31.4 m wavelength.
# Zigzag (TG `gen_zigzag_step`, its active "60 deg" setting): straight to
# x = 5 m, then a triangle wave 10 m from crest to trough whose legs run
# 29 deg off the x axis (turns of 58 deg), phased by x + 4 m so that it
# starts within 4 cm of y = 0.
ZIGZAG_START = 5.0  # m
ZIGZAG_HEIGHT = 10.0  # m, crest to trough (TG `c`).
ZIGZAG_FREQUENCY = 0.056  # 1/m: legs per metre of x (TG `d`).
ZIGZAG_OFFSET = 4.0  # m, phase shift of x (TG `e`).
# Circle (ENV `MujocoPlanarSnakeCarsAngleCircleEnv`, TG `gen_circle_step`): a
# circle of radius 10 m about the start, reached straight along +x, then
# followed anticlockwise.
CIRCLE_RADIUS = 10.0  # m
# Random (TG `gen_random_step` / `gen_track_angles`): straight segments of
# 5 m; the first heads along +x, each next one turns by a whole number of
# degrees drawn uniformly from [-60, 60); the last one goes on for ever.
RANDOM_SEGMENTS = 15  # segments after the first (TG `segments`).
RANDOM_SEGMENT_LENGTH = 5.0  # m (TG `gen_track_angles`' `segment_length`).
RANDOM_MAX_TURN_DEG = 60  # deg (TG `max_degree_target_change`).

# --- The target ball and the head camera (the authors' model and ENV) ------
TARGET_RADIUS = 0.2  # m: their `target_ball_geom`.
TARGET_HEIGHT = 0.2  # m above the floor: their ball at z 0.1, floor at -0.1.
CAMERA_WIDTH, CAMERA_HEIGHT = 32, 20  # px: ENV's `get_head_cam_image(32, 20)`.
CAMERA_ROW = 9  # the image row ENV keeps (`img_gray[9]`, counted from the top).
# Grey = these weights of R, G, B in [0, 1]: the ITU-R BT.709 luma that
# `skimage.color.rgb2gray`, which the authors used, applies.
LUMINANCE = (0.2125, 0.7154, 0.0721)

# Observation keys this task adds after the velocity task's.
TRACKING_KEYS = ('target_bearing', 'target_distance')
_CAMERA_KEY = 'head_camera'
_CAMERA_NAME = 'egocentric'  # the authors' `head` camera on the robot.
_DENSE_STEP = 0.005  # m: curves are evaluated this finely, then resampled.
_SEARCH_WINDOW = 512  # samples examined per pass when the target jumps.
_TRACK_MARGIN = 10.0  # m of track beyond what an episode can reach.


def wrap_angle(angle):
  """Angles wrapped to [-pi, pi), so that a target behind reads +-pi."""
  return (np.asarray(angle) + np.pi) % (2 * np.pi) - np.pi


# --- Tracks ---------------------------------------------------------------

class Track:
  """A planar curve sampled at a uniform arc length, from the origin.

  Positions are asked for by arc length s (m); beyond the last sample the
  track goes on straight along its last direction, so any s has a point.
  """

  def __init__(self, name: str, points: np.ndarray,
               spacing: float = TRACK_SPACING):
    """Wraps samples `points` (M, 2), `spacing` m apart along the curve."""
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 2 or len(points) < 2:
      raise ValueError(f'a track needs (M >= 2, 2) points, got shape '
                       f'{points.shape}.')
    self._name = name
    self._points = points
    self._points.setflags(write=False)
    self._spacing = float(spacing)

  @property
  def name(self) -> str:
    return self._name

  @property
  def points(self) -> np.ndarray:
    """The samples (M, 2), read-only."""
    return self._points

  @property
  def spacing(self) -> float:
    return self._spacing

  @property
  def length(self) -> float:
    """Arc length of the sampled part, m."""
    return (len(self._points) - 1) * self._spacing

  def point(self, arc_length) -> np.ndarray:
    """The point(s) at arc length s: shape (..., 2) for s of shape (...)."""
    u = np.asarray(arc_length, dtype=np.float64) / self._spacing
    i = np.clip(np.floor(u).astype(np.int64), 0, len(self._points) - 2)
    frac = (u - i)[..., None]
    p = self._points
    return p[i] + frac * (p[i + 1] - p[i])

  def first_at_distance(self, arc_length: float, xy, distance: float) -> float:
    """The first arc length past s at which the track is `distance` from xy.

    The target's jump: it moves on to where it is exactly `distance` from
    the head (found on the first sample spacing that crosses it).
    """
    xy = np.asarray(xy, dtype=np.float64)[:2]
    start = math.floor(arc_length / self._spacing) + 1
    while True:
      s = (start + np.arange(_SEARCH_WINDOW)) * self._spacing
      d = self.point(s) - xy
      far = np.flatnonzero(np.hypot(d[:, 0], d[:, 1]) >= distance)
      if far.size:
        break
      start += _SEARCH_WINDOW
    end = float(s[far[0]])
    begin = max(end - self._spacing, float(arc_length))
    if begin >= end:
      return end
    # On the straight piece between them |a + t (b - a) - xy| = distance is
    # a quadratic in t; its larger root is the crossing.
    a, b = self.point(begin) - xy, self.point(end) - xy
    step = b - a
    qa, qb = step @ step, 2 * (a @ step)
    qc = a @ a - distance ** 2
    root = (-qb + math.sqrt(max(qb * qb - 4 * qa * qc, 0.0))) / (2 * qa)
    return begin + min(max(root, 0.0), 1.0) * (end - begin)

  def closest_arc_length(self, xy) -> float:
    """Arc length of the sample nearest to `xy` (a whole-track search)."""
    d = self._points - np.asarray(xy, dtype=np.float64)[:2]
    return float(np.argmin(np.hypot(d[:, 0], d[:, 1])) * self._spacing)

  def __repr__(self) -> str:
    return f'Track({self._name!r}, length={self.length:.1f} m)'


def _resampled(name: str, dense: np.ndarray, length: float) -> Track:
  """A Track of `dense` (a finely sampled curve) at uniform arc length."""
  steps = np.hypot(*np.diff(dense, axis=0).T)
  cumulative = np.concatenate([[0.0], np.cumsum(steps)])
  end = min(cumulative[-1], length)
  s = np.arange(0.0, end + 0.5 * TRACK_SPACING, TRACK_SPACING)
  points = np.stack([np.interp(s, cumulative, dense[:, 0]),
                     np.interp(s, cumulative, dense[:, 1])], axis=1)
  return Track(name, points)


def _graph(name: str, y_of_x: Callable[[np.ndarray], np.ndarray],
           length: float) -> Track:
  """The track y = y_of_x(x) for x from 0 (arc length >= x, so x <= length
  covers `length`)."""
  x = np.arange(0.0, length + _DENSE_STEP, _DENSE_STEP)
  return _resampled(name, np.stack([x, y_of_x(x)], axis=1), length)


def _wave(x: np.ndarray) -> np.ndarray:
  after = x >= WAVE_START
  return np.where(after, WAVE_AMPLITUDE * np.sin(WAVE_NUMBER * (x - WAVE_START)),
                  0.0)


def _zigzag(x: np.ndarray) -> np.ndarray:
  # A triangle wave of crest-to-trough height c: |2 frac(u / 2) - 1| runs
  # 1 -> 0 -> 1 while u = d (x + e) grows by 2 (two legs).
  u = ZIGZAG_FREQUENCY * (x + ZIGZAG_OFFSET)
  fraction = np.mod(u / 2, 1.0)
  y = ZIGZAG_HEIGHT * np.abs(2 * fraction - 1) - ZIGZAG_HEIGHT / 2
  return np.where(x >= ZIGZAG_START, y, 0.0)


def _circle(length: float) -> Track:
  radius = CIRCLE_RADIUS
  line = np.stack([np.arange(0.0, radius, _DENSE_STEP),
                   np.zeros(int(math.ceil(radius / _DENSE_STEP)))], axis=1)
  angle = np.arange(0.0, max(length - radius, 0.0) / radius + 1e-3,
                    _DENSE_STEP / radius)
  arc = radius * np.stack([np.cos(angle), np.sin(angle)], axis=1)
  return _resampled('circle', np.concatenate([line, arc]), length)


def _random_headings(random_state: np.random.RandomState) -> tuple[int, ...]:
  """The random track's segment headings, whole degrees, the first 0."""
  headings = [0]
  for _ in range(RANDOM_SEGMENTS):
    headings.append(int(random_state.randint(
        headings[-1] - RANDOM_MAX_TURN_DEG,
        headings[-1] + RANDOM_MAX_TURN_DEG)))
  return tuple(headings)


def _segments(headings: Sequence[int], length: float) -> Track:
  """Segments of `RANDOM_SEGMENT_LENGTH` at `headings` (deg) from the origin;
  the last one goes on (TG keeps the last heading), to `length` at least."""
  segment = np.full(len(headings), RANDOM_SEGMENT_LENGTH)
  segment[-1] = max(RANDOM_SEGMENT_LENGTH,
                    length - RANDOM_SEGMENT_LENGTH * (len(headings) - 1))
  radians = np.deg2rad(np.asarray(headings, dtype=np.float64))
  steps = segment[:, None] * np.stack([np.cos(radians), np.sin(radians)],
                                      axis=1)
  corners = np.concatenate([[[0.0, 0.0]], np.cumsum(steps, axis=0)])
  return _resampled('random', corners, length)


def make_track(name: str, length: float,
               random_state: np.random.RandomState | None = None) -> Track:
  """Builds track `name` (one of `TRACKS`), at least `length` m long.

  Args:
    name: 'line', 'wave', 'zigzag', 'circle' or 'random'.
    length: Arc length to sample, m (the track goes on straight beyond).
    random_state: Draws the 'random' track's turns (required for it).

  Raises:
    ValueError: An unknown track, a bad length, or 'random' without a
      random_state.
  """
  if name not in TRACKS:
    raise ValueError(f'Unknown track {name!r}; valid tracks: {list(TRACKS)}.')
  if not (isinstance(length, (int, float, np.number)) and np.isfinite(length)
          and length > 0):
    raise ValueError(f'length must be a finite length > 0 m, got {length!r}.')
  length = float(length)
  if name == 'line':
    x = np.arange(0.0, length + 0.5 * TRACK_SPACING, TRACK_SPACING)
    return Track('line', np.stack([x, np.zeros_like(x)], axis=1))
  if name == 'wave':
    return _graph('wave', _wave, length)
  if name == 'zigzag':
    return _graph('zigzag', _zigzag, length)
  if name == 'circle':
    return _circle(length)
  if random_state is None:
    raise ValueError("the 'random' track needs a random_state.")
  return _segments(_random_headings(random_state), length)


def move_target(track: Track, arc_length: float, head_xy, *, speed: float,
                dt: float, min_distance: float = MIN_DISTANCE,
                max_distance: float = MAX_DISTANCE) -> float:
  """The target's arc length after one control step (the authors' rule).

  Too close (under `min_distance`): it jumps ahead to `min_distance`; too
  far (over `max_distance`): it waits; otherwise it moves `speed * dt` on.
  It never moves back.
  """
  d = track.point(arc_length) - np.asarray(head_xy, dtype=np.float64)[:2]
  distance = math.hypot(d[0], d[1])
  if distance < min_distance:
    return track.first_at_distance(arc_length, head_xy, min_distance)
  if distance > max_distance:
    return float(arc_length)
  return float(arc_length + speed * dt)


# --- Reward and metric ------------------------------------------------------

def tracking_reward(distance: float, set_distance: float = SET_DISTANCE,
                    width: float = DISTANCE_RANGE) -> float:
  """max(0, 1 - |d - d*| / w): 1 at the set distance, 0 at d* +- w."""
  return max(0.0, 1.0 - abs(distance - set_distance) / width)


def authors_tracking_reward(distance_before: float, distance_after: float,
                            set_distance: float = SET_DISTANCE,
                            width: float = DISTANCE_RANGE) -> float:
  """The authors' reward: how much closer to d* the step brought the head,
  (|d* - d_before| - |d* - d_after|) / w; in [-1, 1] per 50 ms step."""
  return (abs(set_distance - distance_before)
          - abs(set_distance - distance_after)) / width


def tracking_error(distance, set_distance: float = SET_DISTANCE):
  """|d - d*|, m: how far the head is from where it should be."""
  return np.abs(np.asarray(distance, dtype=np.float64) - set_distance)


def mean_tracking_error(distances: Sequence[float],
                        set_distance: float = SET_DISTANCE) -> float:
  """An episode's mean tracking error: the mean over its steps of |d - d*|.

  The authors report the mean head-to-target distance of an episode (ENV's
  `head_target_distance`, averaged in `benchmark/info_collector.py`); its
  distance from d* hides errors of either sign that cancel, this does not.

  Raises:
    ValueError: No distances, or a non-finite one.
  """
  distances = np.asarray(distances, dtype=np.float64).ravel()
  if not distances.size:
    raise ValueError('mean_tracking_error needs at least one distance.')
  if not np.isfinite(distances).all():
    raise ValueError('distances must be finite (a diverged episode?).')
  return float(tracking_error(distances, set_distance).mean())


# --- Offscreen rendering for the head camera --------------------------------

class HeadCameraUnavailableError(RuntimeError):
  """head_camera=True where MuJoCo cannot render offscreen (message: why)."""


def _require_rendering() -> None:
  problem = rendering.rendering_problem()
  if problem:
    raise HeadCameraUnavailableError(
        f'head_camera=True renders the head camera offscreen: {problem} '
        'Leave head_camera off to run without rendering.')


# --- The task ---------------------------------------------------------------

class TrackTarget(snake.TrackVelocity):
  """Follow a target moving along a track, keeping the head 4 m behind it.

  Observation: the velocity task's (the paper's 26 values in
  `snake.OBSERVATION_KEYS`, with `target_velocity` the target's speed, and
  `heading_error`, now aimed at the moving target), then `target_bearing`
  (rad, the target's direction seen from the head, positive to the left, in
  [-pi, pi)) and `target_distance` (m, head centre to target); with
  `head_camera`, also `head_camera`: one grey row of 32 pixels in [0, 1]
  from the head camera (the authors' observation image). Action and
  episode as `TrackVelocity`. Reward: `tracking_reward` of the distance
  after the step ('distance') or the authors' change of it ('authors').

  The velocity task's figures (`last_velocity`, `last_power`, ...) are
  still computed; its own target point (`target_point`,
  `last_head_progress`) stays the fixed point 2 m ahead on x and is not
  this task's target (`target_position`).
  """

  CONFIG = TrackingConfig
  # `snake_suite.core` steps it: the velocity task's step, with the moving
  # target, the distances, the reward and the tracking observation added
  # copy by copy (`core_begin_step`, `core_end_step`, `core_observation`).
  STEPS_ON_CORE = True
  # The velocity task's, and the target on its track: where it stands
  # (arc length, point), the head's distance to it before and after the
  # step, and the random track's drawn headings (the track is rebuilt from
  # them, `_sync_track`).
  EPISODE_STATE = snake.TrackVelocity.EPISODE_STATE + (
      'arc_length', 'target_xy', 'target_distance', 'target_distance_before',
      'random_headings')

  def __init__(self, config: TrackingConfig | None = None, **kwargs):
    """Builds the task.

    Args:
      config: The task's parameters; None takes the defaults.
      **kwargs: Fields of `TrackingConfig` over `config`'s, and
        `TrackVelocity`'s `snake` and `arena`.

    Raises:
      ValueError: An invalid argument, named (`TrackingConfig`).
      HeadCameraUnavailableError: head_camera=True where MuJoCo cannot
        render offscreen.
    """
    super().__init__(config, **kwargs)
    config = self.config
    if config.head_camera:
      _require_rendering()
    self._track_name = track = config.track
    self._set_distance = config.set_distance
    self._min_distance = config.min_distance
    self._max_distance = config.max_distance
    self._reward_width = (self._max_distance - self._min_distance) / 2
    self._reward_mode = config.reward_mode
    speeds = ([config.target_velocity] if config.target_velocity is not None
              else list(config.schedule))
    episode_time = self.episode_steps * self.control_timestep
    # Far enough for any target the snake can push (it crawls at < 1 m/s).
    self._track_length = (self._set_distance + self._max_distance
                          + max(1.0, *speeds) * episode_time + _TRACK_MARGIN)
    self._track = (None if track == 'random'
                   else make_track(track, self._track_length))
    # The random track's headings: plain data, so that a saved environment
    # state (agents.ppo's checkpoints) restores the track too.
    self._random_headings = self._built_headings = None
    self._arc_length = self._set_distance
    self._target_xy = np.array([self._set_distance, 0.0])
    self._target_distance = self._target_distance_before = self._set_distance

    self._target_body = self.root_entity.mjcf_model.worldbody.add(
        'body', name='tracking_target', mocap=True,
        pos=(self._set_distance, 0.0, TARGET_HEIGHT))
    self._target_body.add('geom', name='tracking_target', type='sphere',
                          size=(TARGET_RADIUS,), rgba=(1, 0, 0, 1),
                          contype=0, conaffinity=0)

    observables = collections.OrderedDict(super().task_observables)
    observables['heading_error'] = observable.Generic(
        lambda physics: np.array([-self._bearing(physics)]))
    observables['target_bearing'] = observable.Generic(
        lambda physics: np.array([self._bearing(physics)]))
    observables['target_distance'] = observable.Generic(
        lambda physics: np.array([self._head_distance(physics)]))
    self._head_camera = None
    self._head_renderer = self._head_renderer_model = None
    if config.head_camera:
      self._head_camera = self.snake.mjcf_model.find('camera', _CAMERA_NAME)
      if self._head_camera is None:
        raise HeadCameraUnavailableError(
            f'head_camera=True needs the robot camera {_CAMERA_NAME!r}, '
            'which this snake model lacks.')
      observables[_CAMERA_KEY] = observable.Generic(self._camera_row)
    for obs in observables.values():
      obs.enabled = True
    self._tracking_observables = observables
    self._tracking_ids = None

  # --- What researchers read ----------------------------------------------

  @property
  def task_observables(self):
    return self._tracking_observables

  @property
  def policy_observation_keys(self) -> tuple[str, ...]:
    """The paper's 26 values, the target's bearing and distance, and the
    camera row when `head_camera` is on."""
    camera = (_CAMERA_KEY,) if self.head_camera else ()
    return snake.OBSERVATION_KEYS + TRACKING_KEYS + camera

  @property
  def track(self) -> Track | None:
    """This episode's track (None for 'random' before the first episode)."""
    return self._track

  @property
  def track_name(self) -> str:
    return self._track_name

  @property
  def set_distance(self) -> float:
    return self._set_distance

  @property
  def min_distance(self) -> float:
    return self._min_distance

  @property
  def max_distance(self) -> float:
    return self._max_distance

  @property
  def reward_mode(self) -> str:
    return self._reward_mode

  @property
  def head_camera(self) -> bool:
    """Whether the `head_camera` observation is on."""
    return self._head_camera is not None

  @property
  def target_position(self) -> np.ndarray:
    """The target (x, y), m, where it stands during the current step."""
    return self._target_xy.copy()

  @property
  def target_arc_length(self) -> float:
    """How far along the track the target is, m."""
    return self._arc_length

  @property
  def last_distance(self) -> float:
    """Head-to-target distance after the last step, m."""
    return self._target_distance

  @property
  def last_tracking_error(self) -> float:
    """|d - d*| after the last step, m."""
    return float(tracking_error(self._target_distance, self._set_distance))

  # --- Episode hooks --------------------------------------------------------

  def _bind(self, physics) -> None:
    snake_model = self.snake
    self._tracking_ids = (
        int(physics.bind(snake_model.head_centre_site).element_id),
        int(physics.bind(snake_model.camera_site).element_id),
        int(physics.bind(snake_model.root_body).element_id),
        int(physics.bind(self._target_body).mocapid))

  def _head_xy(self, physics) -> np.ndarray:
    return physics.data.site_xpos[self._tracking_ids[0], :2]

  def _head_distance(self, physics) -> float:
    if self._tracking_ids is None:  # observed once before any episode.
      self._bind(physics)
    d = self._target_xy - self._head_xy(physics)
    return math.hypot(d[0], d[1])

  def _bearing(self, physics) -> float:
    """The target's direction from the head camera, relative to the head's
    yaw, rad in [-pi, pi): minus the (wrapped) heading error."""
    if self._tracking_ids is None:
      self._bind(physics)
    data = physics.data
    _, camera, root, _ = self._tracking_ids
    d = self._target_xy - data.site_xpos[camera, :2]
    head_yaw = kinematics.yaw(data.xmat[root])
    return float(wrap_angle(math.atan2(d[1], d[0]) - head_yaw))

  def _camera_row(self, physics) -> np.ndarray:
    """Row `CAMERA_ROW` of the head camera's 32 x 20 image, grey in [0, 1].

    Rendered without shadows and floor reflections: in software GL they
    cost 7x the rest of the picture (255 ms against 37 ms a frame here) and
    barely change a 32-pixel row.
    """
    model = physics.model.ptr
    if self._head_renderer is None or self._head_renderer_model is not model:
      if self._head_renderer is not None:
        self._head_renderer.close()
      self._head_renderer = mujoco.Renderer(model, CAMERA_HEIGHT, CAMERA_WIDTH)
      self._head_renderer_model = model
      self._head_camera_id = int(physics.bind(self._head_camera).element_id)
    renderer = self._head_renderer
    renderer.update_scene(physics.data.ptr, camera=self._head_camera_id)
    flags = renderer.scene.flags
    flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
    flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
    image = renderer.render()
    grey = image[CAMERA_ROW].astype(np.float64) @ np.asarray(LUMINANCE)
    return grey / 255.0

  def _place(self, physics, arc_length: float) -> None:
    self._arc_length = float(arc_length)
    self._target_xy = self._track.point(self._arc_length)
    physics.data.mocap_pos[self._tracking_ids[3], :2] = self._target_xy

  def initialize_episode(self, physics, random_state):
    """The velocity task's start, a track (drawn for 'random') and the
    target on it `set_distance` ahead of the head (the authors' start)."""
    super().initialize_episode(physics, random_state)
    if self._track_name == 'random':
      self._random_headings = _random_headings(random_state)
    self._bind(physics)
    self._sync_track()
    # The head's position at the new state (composer runs mj_forward only
    # after this hook).
    mujoco.mj_kinematics(physics.model.ptr, physics.data.ptr)
    head = self._head_xy(physics)
    self._place(physics, self._track.first_at_distance(
        -self._track.spacing, head, self._set_distance))
    distance = self._head_distance(physics)
    self._target_distance = self._target_distance_before = distance

  def _sync_track(self) -> None:
    """Rebuilds the random track if its headings changed (a new episode,
    or a restored state)."""
    if self._random_headings is not self._built_headings:
      self._track = _segments(self._random_headings, self._track_length)
      self._built_headings = self._random_headings

  def before_step(self, physics, action, random_state):
    """The velocity task's step start, then the target moves (TG's rule)."""
    super().before_step(physics, action, random_state)
    self.core_begin_step(physics)

  def after_step(self, physics, random_state):
    super().after_step(physics, random_state)
    self._target_distance = self._head_distance(physics)

  # --- On the core (`snake_suite.core`): the same, copy by copy ----------------

  @property
  def core_observation_keys(self) -> tuple[str, ...]:
    return self.policy_observation_keys[len(snake.OBSERVATION_KEYS):]

  def core_begin_step(self, physics) -> None:
    """The target moves (TG's rule) from where the head starts the step."""
    self._sync_track()
    self._place(physics, move_target(
        self._track, self._arc_length, self._head_xy(physics),
        speed=self.target_velocity, dt=self.control_timestep,
        min_distance=self._min_distance, max_distance=self._max_distance))
    self._target_distance_before = self._head_distance(physics)

  def core_end_step(self, physics) -> float:
    """The distance after the step, and the tracking reward."""
    self._target_distance = self._head_distance(physics)
    return self.get_reward(physics)

  def core_observation(self, physics) -> dict[str, np.ndarray]:
    """heading_error aimed at the target, its bearing and distance, and
    the camera row, as the task's observables read them."""
    bearing = self._bearing(physics)
    observation = {'heading_error': np.array([-bearing]),
                   'target_bearing': np.array([bearing]),
                   'target_distance': np.array([self._head_distance(physics)])}
    if self._head_camera is not None:
      observation[_CAMERA_KEY] = self._camera_row(physics)
    return observation

  def get_reward(self, physics):
    del physics
    if self._reward_mode == 'authors':
      return authors_tracking_reward(
          self._target_distance_before, self._target_distance,
          self._set_distance, self._reward_width)
    return tracking_reward(self._target_distance, self._set_distance,
                           self._reward_width)


# --- Registered tasks ---------------------------------------------------------

def _register(track: str, about: str):
  """A named task: `TrackTarget` on one track (`track` not a task_kwarg)."""
  return snake.add_task(snake.SUITE, f'follow_{track}', TrackTarget, about,
                        'tracking', fixed={'track': track})


follow_line = _register(
    'line', 'Follow a target moving along a straight line, 4 m behind it.')
follow_wave = _register(
    'wave', 'Follow a target along a sine wave (5 m amplitude) after 5 m.')
follow_zigzag = _register(
    'zigzag', 'Follow a target along a zigzag (58 deg turns) after 5 m.')
follow_circle = _register(
    'circle', 'Follow a target around a 10 m circle reached along +x.')
follow_random = _register(
    'random', 'Follow a target along 5 m segments turning at random.')
