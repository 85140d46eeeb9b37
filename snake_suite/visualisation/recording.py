"""Records episodes of any controller to Rerun `.rrd` files, without a viewer.

The recorder is built around a plain data source, `Episode`: the arrays of
one episode (body poses, joint series, power, velocity, reward). Anything
that can fill one can be recorded:

* the dm_env loop: `record_episode(env, policy)`, or wrap any loop's
  environment in `RecordingEnvironment(env)` and read `.episodes` afterwards;
  `EpisodeCapture` copies a few arrays per step (under 10 us), nothing else;
* an evaluated episode: `episode_from_trajectory(geometry, trajectory)` of
  the `Trajectory` that `evaluation.evaluate(..., trajectory=True)` kept;
* the batched engine after the fact: `episode_from_states(env, qpos, ...)`
  computes the body poses from a trajectory's joint positions, or build
  `Episode(...)` from arrays directly.

`save_rrd(path, {'ppo': episode_a, 'gait': episode_b})` then sends each
episode with columnar `rr.send_columns` calls, one per entity, and writes a
blueprint. Several episodes share one file, side by side with an offset.

Entity paths, for a recording named NAME:
  world/NAME/module_i, world/NAME/wheel_{left,right}_i  body pose per step
  world/NAME/module_0/head, world/NAME/head_path        head tip, its path
  world/floor                                           floor grid (static)
  joints/NAME/{angle,torque,power}/joint_j              phi_j, tau_j, P_j
  summary/NAME/velocity/{forward,head,target}           v, v_1, v_t
  summary/NAME/power/{total,floor}                      P, P_floor
  summary/NAME/{normalised_power,reward}                P_hat, r
  summary/NAME/power_over_floor/{step,running}          P / P_floor
  meta/NAME                                             metadata, markdown
Timelines: `step` (control steps; 0 is the state after reset) and `sim_time`.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import pathlib
import shutil
import sys
import tempfile
import time
from typing import Any, Callable, Mapping, Sequence

import dm_env
import mujoco
import numpy as np
import pyarrow as pa
import rerun as rr
import rerun.blueprint as rrb
from rerun.chunk import RrdReader

from snake_suite import suite
from snake_suite.protocol import evaluation
from snake_suite.tasks.snake import snake_reward
from snake_suite.utils import fileio

__all__ = ['APP_ID', 'COMPARE_OFFSET', 'FLOOR_SPACING', 'FLOOR_MARGIN',
    'MAX_PATH_POINTS', 'HEAD_MARKER_RADIUS', 'PATH_RADIUS', 'PALETTE',
    'WHEEL_COLOR', 'HEAD_COLOR', 'FLOOR_COLOR', 'SnakeGeometry', 'Episode',
    'EpisodeCapture', 'episode_from_trajectory', 'episode_from_states',
    'record_episode',
    'RecordingEnvironment', 'log_episode', 'metadata_markdown',
    'parse_metadata', 'blueprint', 'save_rrd', 'log_episodes',
    'viewer_executable', 'RrdContents', 'read_rrd', 'benchmark']

APP_ID = 'snake_suite'
COMPARE_OFFSET = (0.0, 2.0, 0.0)  # m between two snakes of one recording.
FLOOR_SPACING = 0.5  # m between floor grid lines.
FLOOR_MARGIN = 1.0  # m of floor beyond the farthest body.
MAX_PATH_POINTS = 300  # points per growing head-path strip (decimated).
HEAD_MARKER_RADIUS = 0.03  # m
PATH_RADIUS = 0.01  # m
# Chassis colours of successive recordings in one file (RGB, 0-255).
PALETTE = ((204, 153, 51), (51, 153, 204), (153, 204, 51), (204, 51, 153))
WHEEL_COLOR = (40, 40, 40)
HEAD_COLOR = (255, 50, 50)
FLOOR_COLOR = (120, 130, 150)

Policy = Callable[[dm_env.TimeStep], np.ndarray]


@dataclasses.dataclass(frozen=True)
class SnakeGeometry:
  """What the 3D view draws: body names, box and wheel sizes, head tip.

  Body order is the snake's modules (head first) then its wheels (left then
  right of each module), the order of `Snake.modules` and `Snake.wheels`.
  """

  body_names: tuple[str, ...]
  n_modules: int
  module_half_size: tuple[float, float, float]
  wheel_radius: float
  module_centre: tuple[float, float, float]  # box centre in its body frame.
  head_offset: tuple[float, float, float]  # head site in module_0's frame.

  @classmethod
  def from_snake(cls, snake) -> 'SnakeGeometry':
    """Reads names and sizes from a `models.snake.Snake` (no physics)."""
    c = snake.config
    return cls(
        body_names=tuple(b.name for b in (*snake.modules, *snake.wheels)),
        n_modules=len(snake.modules),
        module_half_size=tuple(float(x) for x in c.body_half_size),
        wheel_radius=c.wheel_radius,
        module_centre=(-float(c.body_offset), 0.0, 0.0),
        head_offset=tuple(float(x) for x in snake.head_site.pos))

  @property
  def n_bodies(self) -> int:
    return len(self.body_names)


@dataclasses.dataclass
class Episode:
  """One episode as arrays: the recorder's only input.

  T is the number of control steps. Poses have T + 1 rows (row 0 is the
  state after reset, row k the state after step k); per-step series have T
  rows (row k - 1 belongs to step k). Angles in rad, torques in N m, powers
  in W, velocities in m/s.
  """

  geometry: SnakeGeometry
  body_pos: np.ndarray  # (T + 1, B, 3) world positions of the bodies.
  body_quat: np.ndarray  # (T + 1, B, 4) world orientations, MuJoCo w x y z.
  head_pos: np.ndarray  # (T + 1, 3) world position of the head tip.
  joint_angle: np.ndarray  # (T, J) phi_j after the step.
  joint_torque: np.ndarray  # (T, J) tau_j after the step.
  joint_power: np.ndarray  # (T, J) substep mean of |tau_j dphi_j|.
  normalised_power: np.ndarray  # (T,) P_hat.
  head_velocity: np.ndarray  # (T,) v_1, head speed along its axis.
  velocity: np.ndarray  # (T,) forward progress velocity v (the reward's).
  target_velocity: np.ndarray  # (T,) v_t.
  reward: np.ndarray  # (T,)
  constants: evaluation.ProtocolConstants  # mass, wheels... of the snake.
  metadata: dict[str, Any] = dataclasses.field(default_factory=dict)
  qpos: np.ndarray | None = None  # (T + 1, nq), for rendering videos.

  def __post_init__(self):
    t = len(self.reward)
    b = self.geometry.n_bodies
    expected = dict(
        body_pos=(t + 1, b, 3), body_quat=(t + 1, b, 4), head_pos=(t + 1, 3),
        normalised_power=(t,), head_velocity=(t,), velocity=(t,),
        target_velocity=(t,), reward=(t,))
    for name in ('joint_angle', 'joint_torque', 'joint_power'):
      expected[name] = (t, np.shape(self.joint_angle)[-1])
    for name, shape in expected.items():
      value = np.asarray(getattr(self, name), dtype=np.float64)
      if value.shape != shape:
        raise ValueError(f'Episode.{name} must have shape {shape} for {t} '
                         f'steps and {b} bodies, got {value.shape}.')
      setattr(self, name, value)
    if self.qpos is not None and len(self.qpos) != t + 1:
      raise ValueError(f'Episode.qpos must have {t + 1} rows, got '
                       f'{len(self.qpos)}.')

  @property
  def steps(self) -> int:
    return len(self.reward)

  @property
  def control_timestep(self) -> float:
    """Seconds per step."""
    return self.constants.control_timestep_s

  @property
  def power(self) -> np.ndarray:
    """P per step, W."""
    return self.joint_power.sum(axis=-1)

  @property
  def power_floor(self) -> np.ndarray:
    """P_floor at each step's forward velocity, W."""
    return self.constants.power_floor(self.velocity)

  def summary(self, skip: int = 0) -> dict[str, float]:
    """The protocol's figures (`evaluation.summarise`) after `skip` steps.

    Ratios are of means, as in the protocol: `p_over_floor` is mean P over
    P_floor(mean v). Also the mean v_t and the whole episode's return.
    """
    figures = evaluation.summarise(self.velocity, self.joint_power, skip,
                                   self.constants)
    return dict(steps=self.steps, skip=skip,
                **{k: float(v) for k, v in figures.items()},
                target_velocity_mps=float(self.target_velocity[skip:].mean()),
                episode_return=float(self.reward.sum()))


class EpisodeCapture(evaluation.TrajectoryCapture):
  """Copies what an `Episode` needs from a composer snake environment.

  Call `start(timestep)` after `reset()` and `step(timestep)` after each
  `step()`: each copies a handful of small arrays. `episode()` assembles
  them. The copying is the protocol's (`evaluation.TrajectoryCapture`), so
  that an episode captured by `evaluation.evaluate(..., trajectory=True)`
  records as this one does (`episode_from_trajectory`).
  """

  def start(self, timestep: dm_env.TimeStep) -> None:
    """Begins an episode at the state after reset."""
    self._geometry = SnakeGeometry.from_snake(self._env.task.snake)
    super().start(timestep)

  def episode(self, metadata: Mapping[str, Any] | None = None) -> Episode:
    """The episode so far (at least one step) as an `Episode`."""
    if not self.steps:
      raise ValueError('No step captured: nothing to record.')
    return episode_from_trajectory(self._geometry, self.trajectory(),
                                   metadata)


def episode_from_trajectory(geometry: SnakeGeometry,
                            trajectory: evaluation.Trajectory,
                            metadata: Mapping[str, Any] | None = None
                            ) -> Episode:
  """The `Episode` of a captured trajectory (`evaluation.Trajectory`).

  Args:
    geometry: The snake's, `SnakeGeometry.from_snake(env.task.snake)`.
    trajectory: At least one step.
    metadata: As for `record_episode`.
  """
  t = trajectory
  return Episode(
      geometry=geometry, body_pos=t.body_pos, body_quat=t.body_quat,
      head_pos=t.head_pos, joint_angle=t.joint_angle,
      joint_torque=t.joint_torque, joint_power=t.joint_power,
      normalised_power=t.constants.normalised_power(t.joint_power.sum(-1)),
      head_velocity=t.head_velocity, velocity=t.velocity,
      target_velocity=t.target_velocity, reward=t.reward,
      constants=t.constants, metadata=dict(metadata or {}), qpos=t.qpos)


def episode_from_states(env, qpos: np.ndarray, velocity: np.ndarray,
                        joint_power: np.ndarray, joint_torque: np.ndarray,
                        head_velocity: np.ndarray | None = None,
                        target_velocity: float | np.ndarray | None = None,
                        metadata: Mapping[str, Any] | None = None) -> Episode:
  """An `Episode` of a trajectory simulated elsewhere (the batched engine).

  Body poses, the head tip and the joint angles come from the forward
  kinematics of `qpos` in `env`'s model (`env` is not stepped); P_hat and the
  reward are the task's functions of the given series.

  Args:
    env: A snake environment with the model the trajectory ran in.
    qpos: (T + 1, nq) joint positions: after reset, then after each step.
    velocity: (T,) progress velocity per step, m/s.
    joint_power: (T, J) per-joint power per step, W.
    joint_torque: (T, J) joint torques after each step, N m.
    head_velocity: (T,) v_1 per step; NaN (a gap in the plot) if None.
    target_velocity: v_t, a scalar or (T,); the task's if None.
    metadata: As for `record_episode`.
  """
  physics, snake = env.physics, env.task.snake
  model = physics.model.ptr
  data = mujoco.MjData(model)
  bodies = np.asarray(physics.bind((*snake.modules, *snake.wheels)).element_id)
  head = int(physics.bind(snake.head_site).element_id)
  joints = np.asarray(physics.bind(snake.joints).qposadr)
  qpos = np.asarray(qpos, dtype=np.float64)
  xpos, xquat, head_pos = [], [], []
  for q in qpos:
    data.qpos[:] = q
    mujoco.mj_kinematics(model, data)
    xpos.append(data.xpos[bodies].copy())
    xquat.append(data.xquat[bodies].copy())
    head_pos.append(data.site_xpos[head].copy())
  steps = len(qpos) - 1
  constants = evaluation.protocol_constants(env)
  joint_power = np.asarray(joint_power, dtype=np.float64)
  p_hat = constants.normalised_power(joint_power.sum(-1))
  target = np.broadcast_to(np.asarray(
      env.task.target_velocity if target_velocity is None else
      target_velocity, dtype=np.float64), (steps,))
  velocity = np.asarray(velocity, dtype=np.float64)
  reward_power = env.task.reward_power(joint_power.sum(-1))
  reward = np.array([snake_reward(t, v, p)
                     for t, v, p in zip(target, velocity, reward_power)])
  return Episode(
      geometry=SnakeGeometry.from_snake(snake), body_pos=np.stack(xpos),
      body_quat=np.stack(xquat), head_pos=np.stack(head_pos),
      joint_angle=qpos[1:, joints], joint_torque=joint_torque,
      joint_power=joint_power, normalised_power=p_hat,
      head_velocity=(np.full(steps, np.nan) if head_velocity is None
                     else head_velocity),
      velocity=velocity, target_velocity=target, reward=reward,
      constants=constants, metadata=dict(metadata or {}), qpos=qpos)


def record_episode(env, policy: Policy, steps: int | None = None,
                   metadata: Mapping[str, Any] | None = None) -> Episode:
  """Runs one episode of `policy` (reset first) and returns its `Episode`.

  Args:
    env: A snake environment from `suite.load`.
    policy: Any controller, `policy(timestep) -> action`.
    steps: Control steps; the environment's episode length if None (an
      episode that ends earlier stops there).
    metadata: Controller, parameters, seed...: stored with the episode.

  Raises:
    ValueError: steps < 1.
  """
  if steps is not None and steps < 1:
    raise ValueError(f'steps must be >= 1, got {steps!r}.')
  capture = EpisodeCapture(env)
  timestep = env.reset()
  capture.start(timestep)
  while not timestep.last() and (steps is None or capture.steps < steps):
    timestep = env.step(policy(timestep))
    capture.step(timestep)
  return capture.episode(metadata)


class RecordingEnvironment(dm_env.Environment):
  """Wraps a snake environment so that any dm_env loop records its episodes.

  Every episode, finished or cut short by the next `reset()`, lands in
  `episodes` (and is passed to `on_episode` if given). Attributes other than
  the dm_env methods are those of the wrapped environment.
  """

  def __init__(self, env, metadata: Mapping[str, Any] | None = None,
               on_episode: Callable[[Episode], None] | None = None):
    self._env = env
    self._metadata = dict(metadata or {})
    self._on_episode = on_episode
    self._capture = EpisodeCapture(env)
    self.episodes: list[Episode] = []

  def _finish(self) -> None:
    if self._capture.steps:
      episode = self._capture.episode(self._metadata)
      self.episodes.append(episode)
      if self._on_episode:
        self._on_episode(episode)
    self._capture = EpisodeCapture(self._env)

  def reset(self):
    self._finish()
    timestep = self._env.reset()
    self._capture.start(timestep)
    return timestep

  def step(self, action):
    timestep = self._env.step(action)
    self._capture.step(timestep)
    if timestep.last():
      self._finish()
    return timestep

  def observation_spec(self):
    return self._env.observation_spec()

  def action_spec(self):
    return self._env.action_spec()

  def reward_spec(self):
    return self._env.reward_spec()

  def discount_spec(self):
    return self._env.discount_spec()

  def __getattr__(self, name):
    return getattr(self._env, name)


# --- Sending to Rerun -------------------------------------------------------

def _time_columns(episode: Episode, first_step: int) -> list[rr.TimeColumn]:
  steps = np.arange(first_step, episode.steps + 1)
  return [rr.TimeColumn('step', sequence=steps),
          rr.TimeColumn('sim_time', duration=steps * episode.control_timestep)]


def _xyzw(quat_wxyz: np.ndarray) -> np.ndarray:
  return quat_wxyz[..., [1, 2, 3, 0]]


def _growing_path(points: np.ndarray):
  """Strip k: the path up to point k (every stride-th point, then point k).

  Built as one Arrow array of Rerun's LineStrip3D type, at most
  MAX_PATH_POINTS + 1 points a strip: per-strip conversion by Rerun would
  cost ~30 ms for a 1000-step episode.
  """
  n = len(points)
  stride = max(1, math.ceil(n / MAX_PATH_POINTS))
  k = np.arange(n)
  earlier = (k + stride - 1) // stride  # points of points[:k:stride].
  lengths = earlier + 1
  offsets = np.concatenate([[0], np.cumsum(lengths)]).astype(np.int32)
  row = np.repeat(k, lengths)
  position = np.arange(offsets[-1]) - offsets[row]
  index = np.where(position < earlier[row], position * stride, row)
  arrow_type = rr.components.LineStrip3DBatch._ARROW_DATATYPE
  values = pa.FixedSizeListArray.from_arrays(
      pa.array(np.asarray(points, dtype=np.float32)[index].ravel()),
      type=arrow_type.value_type)
  return pa.ListArray.from_arrays(pa.array(offsets), values, type=arrow_type)


def _series(recording, path: str, values: np.ndarray, times, label: str,
            color=None) -> None:
  rr.log(path, rr.SeriesLines(names=label, colors=color), static=True,
         recording=recording)
  rr.send_columns(path, indexes=times,
                  columns=rr.Scalars.columns(scalars=values),
                  recording=recording)


def log_episode(episode: Episode, name: str = 'snake', *,
                recording: rr.RecordingStream,
                offset: Sequence[float] = (0.0, 0.0, 0.0),
                color: Sequence[int] = PALETTE[0]) -> None:
  """Sends one episode: static geometry once, then one column per entity.

  Args:
    episode: The data.
    name: The recording's name in entity paths (`world/NAME/...`).
    recording: The Rerun stream to send to.
    offset: Where `world/NAME` sits in `world`, m (side-by-side views).
    color: Chassis and path colour, RGB 0-255.

  Raises:
    ValueError: A name that is not a single entity path part.
  """
  if not name or name != rr.escape_entity_path_part(name):
    raise ValueError(f'name must be a plain entity path part, got {name!r}.')
  rec = recording
  geo = episode.geometry
  world = f'world/{name}'
  poses = _time_columns(episode, first_step=0)
  steps = _time_columns(episode, first_step=1)

  rr.log(world, rr.Transform3D(translation=offset), static=True, recording=rec)
  for i, body in enumerate(geo.body_names):
    path = f'{world}/{body}'
    if i < geo.n_modules:
      shape = rr.Boxes3D(half_sizes=[geo.module_half_size],
                         centers=[geo.module_centre], colors=[color],
                         fill_mode='solid')
    else:
      r = geo.wheel_radius
      shape = rr.Ellipsoids3D(half_sizes=[(r, r, r)], colors=[WHEEL_COLOR],
                              fill_mode='solid')
    rr.log(path, shape, static=True, recording=rec)
    rr.send_columns(path, indexes=poses, columns=rr.Transform3D.columns(
        translation=episode.body_pos[:, i],
        quaternion=_xyzw(episode.body_quat[:, i])), recording=rec)
  rr.log(f'{world}/{geo.body_names[0]}/head', rr.Points3D(
      [geo.head_offset], radii=HEAD_MARKER_RADIUS, colors=[HEAD_COLOR]),
         static=True, recording=rec)
  # Static radii and colour only: a static `strips` would hide the temporal.
  rr.log(f'{world}/head_path', rr.LineStrips3D.from_fields(
      radii=PATH_RADIUS, colors=[color]), static=True, recording=rec)
  strips = rr.LineStrips3D.columns(strips=_growing_path(episode.head_pos))
  rr.send_columns(f'{world}/head_path', indexes=poses, columns=strips.partition(
      np.ones(episode.steps + 1, dtype=np.int32)), recording=rec)

  kinds = (('angle', episode.joint_angle, 'phi'),
           ('torque', episode.joint_torque, 'tau'),
           ('power', episode.joint_power, 'P'))
  for kind, values, symbol in kinds:
    for j in range(values.shape[1]):
      _series(rec, f'joints/{name}/{kind}/joint_{j + 1}', values[:, j], steps,
              f'{name} {symbol}{j + 1}')

  power, floor = episode.power, episode.power_floor
  ratio = np.divide(power, floor, out=np.full_like(power, np.nan),
                    where=floor > 0)
  n = np.arange(1, episode.steps + 1)
  running_floor = episode.constants.power_floor(np.cumsum(episode.velocity) / n)
  running_power = np.cumsum(power) / n
  running = np.divide(running_power, running_floor,
                      out=np.full_like(power, np.nan), where=running_floor > 0)
  summary = f'summary/{name}'
  for path, values, label in (
      ('velocity/forward', episode.velocity, 'v'),
      ('velocity/head', episode.head_velocity, 'v1'),
      ('velocity/target', episode.target_velocity, 'v_t'),
      ('power/total', power, 'P'),
      ('power/floor', floor, 'P_floor'),
      ('normalised_power', episode.normalised_power, 'P_hat'),
      ('reward', episode.reward, 'r'),
      ('power_over_floor/step', ratio, 'P / P_floor'),
      ('power_over_floor/running', running, 'mean P / P_floor(mean v)')):
    _series(rec, f'{summary}/{path}', values, steps, f'{name} {label}')

  rr.log(f'meta/{name}', rr.TextDocument(
      metadata_markdown(name, episode), media_type=rr.MediaType.MARKDOWN),
         static=True, recording=rec)


def metadata_markdown(name: str, episode: Episode) -> str:
  """The episode's metadata and summary as markdown, with a JSON block."""
  record = dict(name=name, **episode.metadata,
                constants=dataclasses.asdict(episode.constants),
                summary=episode.summary())
  if episode.steps > evaluation.SKIP_STEPS:
    record['summary_after_skip'] = episode.summary(evaluation.SKIP_STEPS)
  lines = [f'# {name}', '']
  for key, value in record.items():
    lines.append(f'- **{key}**: `{json.dumps(value, default=str)}`')
  lines += ['', '```json', json.dumps(record, indent=1, default=str), '```']
  return '\n'.join(lines)


def parse_metadata(markdown: str) -> dict[str, Any]:
  """Inverse of `metadata_markdown`: the JSON block as a dict."""
  block = markdown.split('```json', 1)[1].split('```', 1)[0]
  return json.loads(block)


def _log_floor(recording, episodes: Sequence[Episode],
               offsets: Sequence[Sequence[float]]) -> None:
  """A static grid under every body of every episode."""
  xy = np.concatenate([e.body_pos[..., :2].reshape(-1, 2) + np.asarray(o)[:2]
                       for e, o in zip(episodes, offsets)])
  lo = np.floor((xy.min(0) - FLOOR_MARGIN) / FLOOR_SPACING) * FLOOR_SPACING
  hi = np.ceil((xy.max(0) + FLOOR_MARGIN) / FLOOR_SPACING) * FLOOR_SPACING
  strips = [[(x, lo[1], 0), (x, hi[1], 0)]
            for x in np.arange(lo[0], hi[0] + 1e-9, FLOOR_SPACING)]
  strips += [[(lo[0], y, 0), (hi[0], y, 0)]
             for y in np.arange(lo[1], hi[1] + 1e-9, FLOOR_SPACING)]
  rr.log('world/floor', rr.LineStrips3D(strips, radii=0.003,
                                        colors=[FLOOR_COLOR]),
         static=True, recording=recording)


def blueprint(names: Sequence[str]) -> rrb.Blueprint:
  """3D view, velocity/power/ratio/reward plots, per-joint tabs, metadata."""

  def plot(title, *parts):
    return rrb.TimeSeriesView(
        name=title, origin='summary',
        contents=[f'/summary/{n}/{p}' for n in names for p in parts])

  kinds = (('angle', 'joint angles phi (rad)'),
           ('torque', 'torques tau (N m)'), ('power', 'joint power (W)'))
  joints = [rrb.Vertical(*[
      rrb.TimeSeriesView(name=f'{n}: {title}', origin=f'joints/{n}/{kind}')
      for kind, title in kinds], name=n) for n in names]
  return rrb.Blueprint(rrb.Horizontal(
      rrb.Vertical(rrb.Spatial3DView(name='snake', origin='world'),
                   rrb.Tabs(*[rrb.TextDocumentView(name=f'{n} metadata',
                                                   origin=f'meta/{n}')
                              for n in names]),
                   row_shares=[3, 1]),
      rrb.Vertical(
          plot('velocity v, head v1, target v_t (m/s)', 'velocity/**'),
          plot('power P and floor P_floor (W)', 'power/**'),
          plot('P / P_floor', 'power_over_floor/**'),
          rrb.Tabs(plot('reward r', 'reward'),
                   plot('normalised power P_hat', 'normalised_power'))),
      rrb.Tabs(*joints)), collapse_panels=False)


def save_rrd(path: str | pathlib.Path,
             episodes: Episode | Mapping[str, Episode], *,
             spawn: bool = False, offsets: Sequence[Sequence[float]] | None =
             None, recording_id: str | None = None) -> pathlib.Path | None:
  """Writes episodes to one `.rrd` file (or streams them to a viewer).

  Args:
    path: The `.rrd` file to write; None with `spawn=True` only streams.
    episodes: One episode (named 'snake') or {name: episode}; several are
      shown side by side, the i-th offset by i * COMPARE_OFFSET.
    spawn: Also start a Rerun viewer and stream to it (needs a display).
    offsets: Per-episode offsets in m, instead of the default spacing.
    recording_id: Rerun recording id (random if None).

  Returns:
    The path written, or None.

  Raises:
    ValueError: No episode, or offsets of the wrong length.
  """
  if isinstance(episodes, Episode):
    episodes = {'snake': episodes}
  if not episodes:
    raise ValueError('save_rrd needs at least one episode.')
  names = list(episodes)
  if offsets is None:
    offsets = [tuple(i * x for x in COMPARE_OFFSET) for i in range(len(names))]
  if len(offsets) != len(names):
    raise ValueError(f'{len(offsets)} offsets for {len(names)} episodes.')
  if path is None and not spawn:
    raise ValueError('save_rrd needs a path or spawn=True.')
  with contextlib.ExitStack() as stack:
    sinks = []
    if path is not None:
      path = pathlib.Path(path)
      # Rerun writes the file as it goes: a temporary name, renamed once
      # every episode is flushed, so a killed save leaves no torn .rrd.
      sinks.append(rr.FileSink(str(stack.enter_context(
          fileio.atomic_path(path)))))
    _stream(episodes, names, offsets, sinks, spawn, recording_id)
  return path


def _stream(episodes: Mapping[str, Episode], names: list[str], offsets,
            sinks: list, spawn: bool, recording_id: str | None) -> None:
  """Logs the episodes to the sinks (and a spawned viewer), flushed."""
  rec = rr.RecordingStream(APP_ID, recording_id=recording_id)
  if spawn:
    rr.spawn(connect=False, executable_path=viewer_executable(),
             recording=rec)
    sinks.append(rr.GrpcSink())
  rec.set_sinks(*sinks, default_blueprint=blueprint(names))
  log_episodes(rec, episodes, offsets)
  rec.disconnect()


def log_episodes(rec: rr.RecordingStream, episodes: Mapping[str, Episode],
                 offsets: Sequence[Sequence[float]] | None = None) -> None:
  """Logs episodes side by side to a stream whose sinks are set; flushes.

  For streams set up elsewhere, e.g. by `rr.script_setup`.
  """
  if offsets is None:
    offsets = [tuple(i * x for x in COMPARE_OFFSET)
               for i in range(len(episodes))]
  rr.log('world', rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True,
         recording=rec)
  _log_floor(rec, list(episodes.values()), offsets)
  for i, (name, episode) in enumerate(episodes.items()):
    log_episode(episode, name, recording=rec, offset=offsets[i],
                color=PALETTE[i % len(PALETTE)])
  rec.flush(timeout_sec=60.0)


def viewer_executable() -> str | None:
  """The Rerun viewer of this installation: on PATH or beside Python."""
  beside = pathlib.Path(sys.executable).parent / 'rerun'
  return shutil.which('rerun') or (str(beside) if beside.is_file() else None)


# --- Reading back -------------------------------------------------------------

@dataclasses.dataclass
class RrdContents:
  """An `.rrd` file's recording as Arrow tables, one per entity path.

  `temporal[path]` holds the rows logged on timelines, sorted by `step`;
  `static[path]` the static rows. Paths are as logged, without the leading
  '/' (e.g. 'world/snake/module_3').
  """

  static: dict[str, Any]
  temporal: dict[str, Any]

  def column(self, path: str, component: str) -> np.ndarray:
    """One component of a temporal entity as an array, one row per step.

    `component` is 'Archetype:field', e.g. 'Scalars:scalars' (shape (T,)) or
    'Transform3D:translation' (shape (T, 3)).
    """
    table = self.temporal[path]
    rows = table.column(component).to_pylist()
    return np.array([r[0] if len(r) == 1 else r for r in rows])

  def steps(self, path: str) -> np.ndarray:
    """The `step` timeline values of a temporal entity."""
    return np.asarray(self.temporal[path].column('step'))

  def text(self, path: str) -> str:
    """A static text document, e.g. `text('meta/snake')`."""
    return self.static[path].column('TextDocument:text').to_pylist()[0][0]

  def metadata(self, name: str = 'snake') -> dict[str, Any]:
    """The metadata of recording `name` (see `metadata_markdown`)."""
    return parse_metadata(self.text(f'meta/{name}'))


def read_rrd(path: str | pathlib.Path) -> RrdContents:
  """Reads the first recording of an `.rrd` file with Rerun's own reader.

  Raises:
    FileNotFoundError: No such file.
  """
  path = pathlib.Path(path)
  if not path.is_file():
    raise FileNotFoundError(f'No .rrd file at {path}.')
  batches: dict[tuple[bool, str], list] = {}
  for chunk in RrdReader(path).stream():
    batch = chunk.to_record_batch()
    entity = batch.schema.metadata[b'rerun:entity_path'].decode().lstrip('/')
    kinds = {f.name: (f.metadata or {}).get(b'rerun:kind') for f in
             batch.schema}
    batch = batch.drop_columns([n for n, k in kinds.items()
                                if k == b'control'])
    is_static = b'index' not in kinds.values()
    batches.setdefault((is_static, entity), []).append(batch)
  static, temporal = {}, {}
  for (is_static, entity), parts in batches.items():
    table = pa.concat_tables([pa.Table.from_batches([p]) for p in parts],
                             promote_options='default')
    if is_static:
      static[entity] = table
    else:
      temporal[entity] = (table.sort_by('step') if 'step' in
                          table.column_names else table)
  return RrdContents(static=static, temporal=temporal)


# --- Overhead benchmark -------------------------------------------------------

def _wave_policy(env) -> Policy:
  """A travelling wave through the joints: a cheap, moving benchmark load."""
  n = env.action_spec().shape[0]
  phase = np.arange(n) * np.deg2rad(60.0)
  counter = iter(range(1 << 62))

  def policy(timestep):
    del timestep
    return 0.8 * np.sin(0.5 * 2 * np.pi * 0.05 * next(counter) - phase)
  return policy


def _log_per_step(episode: Episode, recording) -> None:
  """The per-step alternative to `log_episode` (poses and series only)."""
  geo = episode.geometry
  quat = _xyzw(episode.body_quat)
  series = dict(v=episode.velocity, v1=episode.head_velocity,
                r=episode.reward, p=episode.power)
  for k in range(episode.steps + 1):
    recording.set_time('step', sequence=k)
    recording.set_time('sim_time', duration=k * episode.control_timestep)
    for i, body in enumerate(geo.body_names):
      rr.log(f'world/snake/{body}', rr.Transform3D(
          translation=episode.body_pos[k, i], quaternion=quat[k, i]),
             recording=recording)
    if k:
      for j in range(episode.joint_angle.shape[1]):
        rr.log(f'joints/snake/angle/joint_{j + 1}',
               rr.Scalars(episode.joint_angle[k - 1, j]), recording=recording)
      for key, values in series.items():
        rr.log(f'summary/snake/{key}', rr.Scalars(values[k - 1]),
               recording=recording)


def _clock() -> np.ndarray:
  """(wall, process CPU) seconds; CPU counts Rerun's writer threads too."""
  return np.array([time.perf_counter(), time.process_time()])


def benchmark(steps: int = 1000, repeats: int = 3, target_velocity: float =
              0.15, seed: int = 0, out_dir: str | pathlib.Path | None = None,
              per_step_log: bool = False) -> dict[str, float]:
  """Times an episode without and with recording, interleaved.

  "With" is the whole cost: per-step capture, then `save_rrd` (send_columns
  and the file write). Odd repeats run the recorded episode first, so that
  neither side always follows the other. Figures are medians over `repeats`.

  Returns:
    Wall-clock seconds for 'plain', 'recorded' (capture + save), 'capture'
    (the episode loop with capture), 'save', 'save_first' (the first save,
    with Rerun's start-up); 'overhead_percent' (recorded / plain - 1, wall)
    and 'cpu_overhead_percent' (the same in process CPU time, steadier on a
    busy machine); with `per_step_log`, also 'per_step_log' (the same poses
    and a dozen series sent with one `rr.log` call per entity and step).
  """
  env = suite.load('snake', 'track_velocity', task_kwargs=dict(
      target_velocity=target_velocity, random=seed, episode_steps=steps))
  times = {k: [] for k in ('plain', 'capture', 'save', 'per_step_log')}

  def plain():
    policy = _wave_policy(env)
    start = _clock()
    timestep = env.reset()
    while not timestep.last():
      timestep = env.step(policy(timestep))
    times['plain'].append(_clock() - start)

  def recorded(path):
    start = _clock()
    episode = record_episode(env, _wave_policy(env))
    middle = _clock()
    save_rrd(path, episode)
    times['capture'].append(middle - start)
    times['save'].append(_clock() - middle)
    return episode

  with tempfile.TemporaryDirectory() as tmp:
    out = pathlib.Path(out_dir or tmp)
    for r in range(repeats):
      if r % 2:
        episode = recorded(out / f'bench_{r}.rrd')
        plain()
      else:
        plain()
        episode = recorded(out / f'bench_{r}.rrd')
      if per_step_log:
        rec = rr.RecordingStream(APP_ID)
        rec.save(out / f'bench_per_step_{r}.rrd')
        start = _clock()
        _log_per_step(episode, rec)
        rec.flush(timeout_sec=60.0)
        times['per_step_log'].append(_clock() - start)
        rec.disconnect()
  wall = {k: float(np.median([t[0] for t in v])) for k, v in times.items()
          if v}
  cpu = {k: float(np.median([t[1] for t in v])) for k, v in times.items()
         if v}
  result = dict(wall, steps=steps, save_first=float(times['save'][0][0]))
  result['recorded'] = result['capture'] + result['save']
  result['overhead_percent'] = 100.0 * (
      result['recorded'] / result['plain'] - 1.0)
  result['cpu_overhead_percent'] = 100.0 * (
      (cpu['capture'] + cpu['save']) / cpu['plain'] - 1.0)
  return result
