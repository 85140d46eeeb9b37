"""The one evaluation protocol every controller is measured with.

An episode of `steps` control steps (1000) on the default task; the first
`skip` (200) are acceleration and discarded (the paper, section 4.1). The
remaining steps give:

  velocity_mps    mean of the task's per-step progress velocity (centre of
                  mass displacement along the tail-to-head heading, per
                  second; `TrackVelocity.last_velocity`),
  head_progress_mps  mean of the head's approach to the authors' target
                  point 2 m ahead, from fresh positions
                  (`TrackVelocity.last_head_progress`),
  authors_velocity_mps  the same approach read as the authors' code read
                  it, the step's end one substep stale: the scale of every
                  velocity in the paper and their logs
                  (`TrackVelocity.last_authors_velocity`; the readings are
                  defined in `snake_suite.tasks.snake`),
  power_w         mean total actuator power P = sum_j |tau_j dphi_j|,
  power_j<i>_w    the power profile P_bar_1..N (head joint first),
  normalised_power  P_hat of the mean power,
  appv_j_per_m    APPV = P / v, energy per metre,
  cot             P / (m g v),
  p_over_floor    P over the least power any gait needs at v
                  (`energy.power_floor`).

Ratios are of the window means (mean P over mean v), not means of per-step
ratios, as in the paper. Where v <= 0 they are inf.

`evaluate` steps the dm_env environment with any `policy(timestep) ->
action` (with `trajectory=True` it also returns the episode step by step, a
`Trajectory`, so that a recording or a gait measure reuses it instead of
simulating it again); `snake_suite.agents.gait_engine` computes the same figures for many gaits at
once with `mujoco.rollout`. Both hand their per-step velocities and joint
powers to `summarise`, so the figures are defined in one place. Results are
table rows (`result_columns(n_joints)`, units in the names; `RESULT_COLUMNS`
for the default 8-joint snake), written by `tables.write_table`. The number of
joints is the evaluated snake's, read from its environment.
"""

from __future__ import annotations

import dataclasses
import hashlib
import re
from typing import Callable, Iterable, Mapping

import dm_env
import numpy as np

from snake_suite import suite
from snake_suite.physics import energy
from snake_suite.tasks import snake, wheelless

__all__ = ['EPISODE_STEPS', 'SKIP_STEPS', 'profile_columns', 'table_joints',
    'metric_columns', 'result_columns', 'N_JOINTS', 'PROFILE_COLUMNS',
    'METRIC_COLUMNS', 'RESULT_COLUMNS', 'ProtocolConstants',
    'protocol_constants', 'check_protocol', 'make_environment',
    'model_fingerprint', 'summarise', 'EvalResult', 'Trajectory',
    'TrajectoryCapture', 'evaluate',
    'record_actions', 'LATER_COLUMNS', 'READING_COLUMNS', 'reading_column']

EPISODE_STEPS = 1000  # the paper's test run.
SKIP_STEPS = 200  # steps of acceleration left out.
DOMAIN, TASK = suite.DEFAULT_DOMAIN, suite.DEFAULT_TASK


def profile_columns(n_joints: int) -> tuple[str, ...]:
  """The power-profile columns of a snake with `n_joints` joints."""
  return tuple(f'power_j{j}_w' for j in range(1, n_joints + 1))


_PROFILE_COLUMN = re.compile(r'power_j([1-9][0-9]*)_w')


def table_joints(columns: Iterable[str]) -> int:
  """The joints a table's (or row's) power profile covers: its highest j.

  0 for columns without a profile. Tables hold one profile column per joint
  of the snake that produced them, so snakes of any size share the format.
  """
  indices = [int(m.group(1)) for m in map(_PROFILE_COLUMN.fullmatch,
                                          map(str, columns)) if m]
  return max(indices, default=0)


def metric_columns(n_joints: int) -> tuple[str, ...]:
  """The figures of a snake with `n_joints` joints, in table order."""
  return (('velocity_mps', 'head_progress_mps', 'authors_velocity_mps',
           'power_w') +
          profile_columns(n_joints) +
          ('normalised_power', 'appv_j_per_m', 'cot', 'p_over_floor'))


def result_columns(n_joints: int) -> tuple[str, ...]:
  """Every table row: controller, the figures, then protocol settings."""
  return (('controller',) + metric_columns(n_joints) +
          ('diverged', 'target_velocity_mps', 'steps', 'skip', 'seed'))


# The default snake's (8 joints) columns, those of the shipped tables. Code
# handling any snake takes them from `table_joints` or the environment
# (`protocol_constants(env).n_joints`) instead.
N_JOINTS = 8
PROFILE_COLUMNS = profile_columns(N_JOINTS)
METRIC_COLUMNS = metric_columns(N_JOINTS)
RESULT_COLUMNS = result_columns(N_JOINTS)
# Figures added after the shipped grid and BO search tables were computed
# (they are bit-identical under the lock, so they were not recomputed for
# a column): tables may lack them, and readers treat them as optional.
LATER_COLUMNS = ('authors_velocity_mps',)
# A velocity reading (`snake.VELOCITY_READINGS`) -> its table column.
READING_COLUMNS = {'com_progress': 'velocity_mps',
                   'head_progress': 'head_progress_mps',
                   'authors': 'authors_velocity_mps'}


def reading_column(reading: str) -> str:
  """The table column of a velocity reading; ValueError naming the valid
  readings for another name."""
  snake.check_reading(reading, 'reading')
  return READING_COLUMNS[reading]


Policy = Callable[[dm_env.TimeStep], np.ndarray]


@dataclasses.dataclass(frozen=True)
class ProtocolConstants:
  """The robot constants the efficiency figures need (from the model)."""

  mass_kg: float
  n_joints: int
  n_wheels: int
  wheel_damping: float
  wheel_radius_m: float
  friction: float
  torque_limit_nm: float
  phi_dot_max: float
  control_timestep_s: float
  sliding_friction: float | None = None
  """mu_f along the modules of a snake with no wheels (it slides)."""

  @property
  def normal_force_n(self) -> float:
    """Mean normal force per wheel, m g / n_wheels (m g with no wheels)."""
    return self.mass_kg * energy.GRAVITY / max(self.n_wheels, 1)

  def power_floor(self, velocity) -> np.ndarray:
    """`energy.power_floor` of the snake these constants describe, W; for
    a wheel-less snake `wheelless.sliding_power_floor`."""
    if self.n_wheels == 0:
      return np.asarray(wheelless.sliding_power_floor(
          velocity, self.mass_kg, self.sliding_friction))
    return np.asarray(energy.power_floor(
        velocity, self.n_wheels, self.wheel_damping, self.wheel_radius_m,
        self.normal_force_n, self.friction))

  def normalised_power(self, power) -> np.ndarray:
    """P_hat of total powers P, with the task's formula."""
    return np.asarray(energy.normalised_power(
        power, self.n_joints, self.torque_limit_nm, self.phi_dot_max))


def protocol_constants(env) -> ProtocolConstants:
  """Reads the constants from a loaded snake environment."""
  task = env.task
  config = task.snake.config
  mass = float(env.physics.bind(task.snake.root_body).subtreemass)
  return ProtocolConstants(
      mass_kg=mass, n_joints=config.n_joints, n_wheels=config.n_wheels,
      wheel_damping=config.wheel_damping, wheel_radius_m=config.wheel_radius,
      friction=config.wheel_friction[0], torque_limit_nm=config.torque_limit,
      phi_dot_max=task.phi_dot_max, control_timestep_s=task.control_timestep,
      sliding_friction=getattr(task, 'axial_friction', None))


def check_protocol(steps: int, skip: int) -> None:
  """Raises ValueError unless 0 <= skip < steps."""
  if not isinstance(steps, (int, np.integer)) or steps < 1:
    raise ValueError(f'steps must be an integer >= 1, got {steps!r}.')
  if not isinstance(skip, (int, np.integer)) or not 0 <= skip < steps:
    raise ValueError(f'skip must be an integer in [0, steps), got {skip!r} '
                     f'with steps={steps}.')


def make_environment(target_velocity: float | None = None, steps: int =
                     EPISODE_STEPS, seed: int = 0,
                     task_kwargs: Mapping | None = None,
                     domain: str = DOMAIN, task: str = TASK
                     ) -> dm_env.Environment:
  """The protocol's environment: a snake task (the paper's by default),
  `steps` long.

  Both engines build their model here, so they simulate the same robot.
  Any registered task whose kwargs take `episode_steps` and
  `target_velocity` (every snake task does) runs the protocol.
  """
  kwargs = dict(task_kwargs or {})
  kwargs.setdefault('episode_steps', steps)
  if kwargs['episode_steps'] < steps:
    raise ValueError(f"task_kwargs['episode_steps'] = "
                     f"{kwargs['episode_steps']} is shorter than "
                     f'steps={steps}.')
  if target_velocity is not None:
    kwargs['target_velocity'] = target_velocity
  kwargs['random'] = seed
  return suite.load(domain, task, task_kwargs=kwargs)


def model_fingerprint(env) -> str:
  """sha256 of the environment's MJCF: a changed robot invalidates results.

  Searches store it with their settings, so that resuming a run across a
  change of a model constant is refused instead of mixing two robots.
  """
  xml = env.task.root_entity.mjcf_model.to_xml_string()
  return hashlib.sha256(xml.encode('utf-8')).hexdigest()


def _ratio(numerator: np.ndarray, denominator: np.ndarray) -> np.ndarray:
  """numerator / denominator, inf where the denominator is <= 0."""
  return np.asarray(energy.appv(numerator, denominator), dtype=np.float64)


def summarise(step_velocity: np.ndarray, step_joint_power: np.ndarray,
              skip: int, constants: ProtocolConstants,
              step_head_progress: np.ndarray | None = None,
              step_authors_velocity: np.ndarray | None = None
              ) -> dict[str, np.ndarray]:
  """The protocol's figures from per-step data (vectorised over a batch).

  Args:
    step_velocity: Progress velocity of each control step, m/s, shape
      (..., steps).
    step_joint_power: Per-joint power of each step (substep mean), W, shape
      (..., steps, n_joints).
    skip: Leading steps to leave out.
    constants: See `protocol_constants`.
    step_head_progress: The head's progress velocity of each step, like
      `step_velocity`; NaN figures if None.
    step_authors_velocity: The authors' reading of each step, likewise.

  Returns:
    A dict from each metric name (`metric_columns(constants.n_joints)`: one
    profile column per joint) to an array of shape (...).

  Raises:
    ValueError: The power has another number of joints than the snake.
  """
  velocity = np.asarray(step_velocity, dtype=np.float64)[..., skip:].mean(-1)

  def window_mean(steps):
    if steps is None:
      return np.full(np.shape(velocity), np.nan)
    return np.asarray(steps, dtype=np.float64)[..., skip:].mean(-1)

  head_progress = window_mean(step_head_progress)
  authors_velocity = window_mean(step_authors_velocity)
  profile = energy.power_profile(
      np.asarray(step_joint_power, dtype=np.float64)[..., skip:, :])
  if profile.shape[-1] != constants.n_joints:
    raise ValueError(f'step_joint_power has {profile.shape[-1]} joints, the '
                     f'snake {constants.n_joints}.')
  power = profile.sum(axis=-1)
  c = constants
  floor = c.power_floor(velocity)
  figures = {'velocity_mps': velocity, 'head_progress_mps': head_progress,
             'authors_velocity_mps': authors_velocity, 'power_w': power}
  for j, column in enumerate(profile_columns(c.n_joints)):
    figures[column] = profile[..., j]
  figures['normalised_power'] = c.normalised_power(power)
  figures['appv_j_per_m'] = _ratio(power, velocity)
  figures['cot'] = np.asarray(
      energy.cost_of_transport(power, velocity, c.mass_kg), dtype=np.float64)
  figures['p_over_floor'] = _ratio(power, floor)
  return figures


@dataclasses.dataclass(frozen=True)
class EvalResult:
  """The protocol's figures for one controller at one target velocity.

  A diverged simulation gives NaN figures and `diverged=True`.
  """

  velocity_mps: float
  head_progress_mps: float
  authors_velocity_mps: float
  power_w: float
  power_profile_w: tuple[float, ...]
  normalised_power: float
  appv_j_per_m: float
  cot: float
  p_over_floor: float
  diverged: bool
  target_velocity_mps: float
  steps: int
  skip: int
  seed: int

  def as_row(self, controller: str = '', **columns) -> dict:
    """A table row: `RESULT_COLUMNS` plus `columns` (e.g. parameters)."""
    row = {'controller': controller, **columns}
    for field in dataclasses.fields(self):
      value = getattr(self, field.name)
      if field.name == 'power_profile_w':
        row.update(zip(profile_columns(len(value)), value))
      else:
        row[field.name] = value
    return row


# Trajectory fields with a row per state (after reset, then each step); the
# others have a row per step.
_POSE_FIELDS = ('qpos', 'body_pos', 'body_quat', 'head_pos')


@dataclasses.dataclass(frozen=True, eq=False)  # arrays: no elementwise ==.
class Trajectory:
  """One simulated episode, step by step: what its recording
  (`visualisation.recording`) and its gait measures (`experiments.claims`) read,
  so that an evaluated episode need not be simulated again for them.

  T is the number of steps simulated (fewer than asked where it diverged).
  Poses have T + 1 rows (row 0 the state after reset, row k after step k);
  series T rows (row k - 1 for step k). Bodies are the snake's modules
  (head first), then its wheels, the order of `Snake.modules` and
  `Snake.wheels`.
  """

  qpos: np.ndarray  # (T + 1, nq)
  body_pos: np.ndarray  # (T + 1, B, 3) world positions.
  body_quat: np.ndarray  # (T + 1, B, 4) world orientations, w x y z.
  head_pos: np.ndarray  # (T + 1, 3) the head tip (its site).
  joint_angle: np.ndarray  # (T, J) observed phi_j after the step.
  joint_velocity: np.ndarray  # (T, J) observed dphi_j after the step.
  joint_torque: np.ndarray  # (T, J) observed tau_j after the step.
  joint_power: np.ndarray  # (T, J) substep mean of |tau_j dphi_j|, W.
  head_velocity: np.ndarray  # (T,) observed v_1, m/s.
  velocity: np.ndarray  # (T,) progress velocity v, m/s.
  head_progress: np.ndarray  # (T,) the head's fresh reading, m/s.
  authors_velocity: np.ndarray  # (T,) the authors' stale reading, m/s.
  target_velocity: np.ndarray  # (T,) v_t, m/s.
  reward: np.ndarray  # (T,)
  constants: ProtocolConstants

  @property
  def steps(self) -> int:
    return len(self.reward)

  def prefix(self, steps: int) -> 'Trajectory':
    """The first `steps` steps: the shorter episode with the same seed,
    where the task's steps do not depend on the episode's length (those of
    `TrackVelocity` do not: `episode_steps` only ends the episode)."""
    return dataclasses.replace(self, **{
        f.name: getattr(self, f.name)[:steps + (f.name in _POSE_FIELDS)]
        for f in dataclasses.fields(self) if f.name != 'constants'})


class TrajectoryCapture:
  """Copies a `Trajectory` out of a snake environment as it steps.

  `start(timestep)` after `reset()`, `step(timestep)` after each `step()`:
  each copies a handful of small arrays (microseconds against a step's
  milliseconds); `trajectory()` assembles them.
  """

  def __init__(self, env):
    self._env = env
    self._poses = None

  def start(self, timestep: dm_env.TimeStep | None = None) -> None:
    """Begins at the state after reset (`timestep` is not read)."""
    del timestep
    physics, snake_ = self._env.physics, self._env.task.snake
    ids = np.asarray(physics.bind((*snake_.modules,
                                   *snake_.wheels)).element_id)
    # Copy the one slice of body rows that spans the snake (its bodies are
    # contiguous in practice) per step; pick and order them once at the end.
    self._lo, self._hi = int(ids.min()), int(ids.max()) + 1
    self._order = ids - self._lo
    self._head_id = int(physics.bind(snake_.head_site).element_id)
    self._constants = protocol_constants(self._env)
    self._poses, self._series = [], []
    self._capture_pose()

  def _capture_pose(self) -> None:
    data = self._env.physics.data
    self._poses.append((data.qpos.copy(), data.xpos[self._lo:self._hi].copy(),
                        data.xquat[self._lo:self._hi].copy(),
                        data.site_xpos[self._head_id].copy()))

  def step(self, timestep: dm_env.TimeStep) -> None:
    """Records the state and the task's figures after one control step."""
    if self._poses is None:
      raise RuntimeError(f'{type(self).__name__}.step before '
                         'start(timestep).')
    self._capture_pose()
    task, obs = self._env.task, timestep.observation
    self._series.append((
        obs['snake/joints_pos'].copy(), obs['snake/joints_vel'].copy(),
        obs['snake/joints_torque'].copy(), task.last_joint_power,
        float(obs['snake/head_velocity'][0]), task.last_velocity,
        task.last_head_progress, task.last_authors_velocity,
        task.target_velocity, float(timestep.reward)))

  @property
  def steps(self) -> int:
    return len(self._series) if self._poses is not None else 0

  def trajectory(self) -> Trajectory:
    """The episode so far (no step where the first one diverged)."""
    if self._poses is None:
      raise RuntimeError(f'{type(self).__name__}.trajectory before '
                         'start(timestep).')
    qpos, xpos, xquat, head = (np.stack(c) for c in zip(*self._poses))
    series = (np.array(c) for c in (zip(*self._series) if self._series
                                    else [()] * 10))
    return Trajectory(qpos, xpos[:, self._order], xquat[:, self._order],
                      head, *series, constants=self._constants)


def _nan_figures(n_joints: int) -> dict[str, np.ndarray]:
  return {c: np.array(np.nan) for c in metric_columns(n_joints)}


def evaluate(policy: Policy, target_velocity: float | None = None,
             steps: int = EPISODE_STEPS, skip: int = SKIP_STEPS,
             seed: int = 0, task_kwargs: Mapping | None = None,
             domain: str = DOMAIN, task: str = TASK, trajectory: bool = False
             ) -> EvalResult | tuple[EvalResult, Trajectory]:
  """Runs the shared protocol: one episode of the default task.

  Args:
    policy: A callable `policy(timestep) -> action` (gait, PPO, ...).
    target_velocity: v_t in m/s shown to the policy; None keeps the task's
      default (the first entry of its training schedule, 0.05 m/s).
    steps: Control steps in the episode.
    skip: Leading steps left out of the figures.
    seed: Seed of the environment.
    task_kwargs: Further task or snake constants (see `suite.load`).
    domain, task: The registered task (`snake-suite list`).
    trajectory: Also return the episode step by step (as numpy's
      `return_counts` does), for a recording or gait measure of this very
      episode; the figures are the same either way.

  Returns:
    An `EvalResult` with one power-profile entry per joint of the snake
    (`task_kwargs` may change its size); a diverged simulation ends the
    episode and gives NaN figures with `diverged=True` instead of raising.
    With `trajectory`, (that result, the episode's `Trajectory`: up to the
    divergence if it diverged).

  Raises:
    ValueError: Invalid steps/skip or task arguments, or a bad action.
  """
  check_protocol(steps, skip)
  env = make_environment(target_velocity, steps, seed, task_kwargs, domain,
                         task)
  task = env.task
  constants = protocol_constants(env)
  velocity = np.zeros(steps)
  head_progress = np.zeros(steps)
  authors_velocity = np.zeros(steps)
  joint_power = np.zeros((steps, constants.n_joints))
  capture = TrajectoryCapture(env) if trajectory else None
  timestep = env.reset()
  if capture is not None:
    capture.start(timestep)
  diverged = False
  for k in range(steps):
    try:
      timestep = env.step(policy(timestep))
    except snake.SimulationDivergedError:
      diverged = True
      break
    if capture is not None:
      capture.step(timestep)
    velocity[k] = task.last_velocity
    head_progress[k] = task.last_head_progress
    authors_velocity[k] = task.last_authors_velocity
    joint_power[k] = task.last_joint_power
  figures = (_nan_figures(constants.n_joints) if diverged else
             summarise(velocity, joint_power, skip, constants, head_progress,
                       authors_velocity))
  result = EvalResult(
      velocity_mps=float(figures['velocity_mps']),
      head_progress_mps=float(figures['head_progress_mps']),
      authors_velocity_mps=float(figures['authors_velocity_mps']),
      power_w=float(figures['power_w']),
      power_profile_w=tuple(float(figures[c]) for c in
                            profile_columns(constants.n_joints)),
      normalised_power=float(figures['normalised_power']),
      appv_j_per_m=float(figures['appv_j_per_m']),
      cot=float(figures['cot']),
      p_over_floor=float(figures['p_over_floor']),
      diverged=diverged, target_velocity_mps=task.target_velocity,
      steps=steps, skip=skip, seed=seed)
  return result if capture is None else (result, capture.trajectory())


def record_actions(policy: Policy, steps: int, seed: int = 0,
                   task_kwargs: Mapping | None = None,
                   target_velocity: float | None = None) -> np.ndarray:
  """The actions `policy` takes in one protocol episode, shape (steps, nu).

  Benchmarks and model checks replay them open loop, so that two engines or
  two timesteps see the same controls even for a closed-loop gait.
  """
  env = make_environment(target_velocity, steps, seed, task_kwargs)
  timestep = env.reset()
  out = []
  for _ in range(steps):
    action = np.asarray(policy(timestep), dtype=np.float64)
    out.append(action)
    timestep = env.step(action)
  return np.array(out)
