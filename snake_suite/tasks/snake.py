"""Snake domain: the paper's velocity-tracking task with its energy reward.

Reward (Bing et al. 2019, eq. 8): r = r_v * r_P with
  r_v = max(0, 1 - |v_t - v| / a1) ** (1 / a2)
  r_P = |1 - P_hat| ** (b1 ** -2)
and a1 = a2 = 0.2, b1 = 0.6.

The velocity v is the snake's *progress*: the displacement of its centre of
mass during the control step, projected on its heading (the horizontal unit
vector from the tail tip to the head tip at the start of the step), divided
by the step duration. The paper rewards the head velocity v_1 and the
authors' code the head's approach to a point 2 m ahead; but the head of an
undulating snake swings sideways at several times the forward speed, so a
snake that wiggles in place would earn velocity reward. Progress of the
centre of mass cannot be faked that way. v_1 stays in the observation, and
the authors' head-progress velocity is reported beside v
(`last_head_progress`).

The authors' target point (2 m ahead of the head on the x axis, placed at the
start of every step) also defines `heading_error`, the observation their
closed-loop gait steers with; it is not part of the paper's 26 values.
"""

from __future__ import annotations

import collections
from typing import Sequence

import dm_env
import mujoco
import numpy as np
from dm_control import composer
from dm_control.composer.observation import observable
from dm_control.rl import control
from dm_control.utils import containers

from snake_suite.physics import energy
from snake_suite.physics import kinematics
from snake_suite.models.arena import Floor
from snake_suite.models import robot

SUITE = containers.TaggedTasks()

# MuJoCo warnings that mean the simulation has gone unstable.
INSTABILITY_WARNINGS = np.array([
    int(mujoco.mjtWarning.mjWARN_BADQPOS), int(mujoco.mjtWarning.mjWARN_BADQVEL),
    int(mujoco.mjtWarning.mjWARN_BADQACC)])

CONTROL_TIMESTEP = 0.05  # s, the paper's 50 ms per step.
EPISODE_STEPS = 1000  # control steps per episode.
ACTION_LIMIT = robot.ACTION_LIMIT  # the paper's action range +-1.5.
TRAINING_SCHEDULE = (0.05, 0.10, 0.15, 0.20, 0.25)  # m/s, per episode.
A1 = 0.2  # m/s: r_v reaches 0 at |v_t - v| = a1.
A2 = 0.2  # shape exponent of r_v.
B1 = 0.6  # slope of r_P.
# The paper's 26-value observation, in its order (Table 2): phi, dphi, v_1,
# tau, v_t. Environments return a dict (which also holds `heading_error`);
# agents flatten it in this order.
OBSERVATION_KEYS = ('snake/joints_pos', 'snake/joints_vel',
                    'snake/head_velocity', 'snake/joints_torque',
                    'target_velocity')


def flatten_observation(observation) -> np.ndarray:
  """Concatenates an observation dict in `OBSERVATION_KEYS` order."""
  return np.concatenate([np.ravel(observation[k]) for k in OBSERVATION_KEYS])


# --- Reward terms: small pure functions, as dm_control's rewards.tolerance.

def velocity_reward(target: float, velocity: float, a1: float = A1,
                    a2: float = A2) -> float:
  """r_v: 1 at the target, 0 at and beyond v_t +- a1."""
  closeness = max(0.0, 1.0 - abs(target - velocity) / a1)
  return closeness ** (1.0 / a2)


def power_reward(p_hat: float, b1: float = B1) -> float:
  """r_P = |1 - P_hat| ** (b1 ** -2): 1 with no power, 0 at full power."""
  return abs(1.0 - p_hat) ** (b1 ** -2)


def snake_reward(target: float, velocity: float, p_hat: float) -> float:
  """The paper's r = r_v * r_P."""
  return velocity_reward(target, velocity) * power_reward(p_hat)


class TrackVelocity(composer.Task):
  """Slither forward at a commanded speed, spending as little power as possible.

  Observation (26 values in `OBSERVATION_KEYS`): the snake's joint angles,
  joint speeds, head speed and joint torques, then the target speed; the dict
  also holds `heading_error` (rad), the closed-loop gait's steering input.
  Action (8 values) in [-1.5, 1.5], mapped to ctrl by
  `SnakeConfig.action_to_ctrl`: for the authors' robot the ctrl of their
  position servos (the code's convention), for the `light` preset a joint
  target of +-90 deg (the paper's text), for torque motors the force.
  Values outside the range are clipped; NaN or inf raise ValueError.
  """

  def __init__(self,
               snake: robot.Snake | None = None,
               arena: Floor | None = None,
               target_velocity: float | None = None,
               schedule: Sequence[float] = TRAINING_SCHEDULE,
               schedule_mode: str = 'cycle',
               episode_steps: int = EPISODE_STEPS,
               physics_timestep: float | None = None,
               control_timestep: float = CONTROL_TIMESTEP,
               phi_dot_max: float | None = None):
    """Builds the task.

    Args:
      snake: The robot; a default `Snake()` (the authors' robot) if None.
      arena: The floor; a default `Floor` at `physics_timestep` if None.
      target_velocity: Fixed target speed v_t in m/s, or None to take it from
        `schedule` each episode.
      schedule: Target speeds an episode draws from when `target_velocity` is
        None (the paper's training schedule by default).
      schedule_mode: 'cycle' (the paper: iterate over the schedule, one value
        per episode) or 'random' (uniform draw with the task's random state).
      episode_steps: Control steps per episode (fixed length, no early end).
      physics_timestep: MuJoCo timestep in s, dividing control_timestep;
        None takes the snake config's (12.5 ms for the authors' robot).
      control_timestep: Duration of one agent step in s.
      phi_dot_max: Joint speed normalising P_hat, rad/s; None takes the
        snake config's (25 rad/s, the authors' normaliser).

    Raises:
      ValueError: For any invalid argument, naming it.
    """
    if target_velocity is not None:
      _check_speed('target_velocity', target_velocity)
    schedule = tuple(float(v) for v in schedule)
    if not schedule:
      raise ValueError('schedule must hold at least one target velocity.')
    for v in schedule:
      _check_speed('schedule entry', v)
    if schedule_mode not in ('cycle', 'random'):
      raise ValueError(
          f"schedule_mode must be 'cycle' or 'random', got {schedule_mode!r}.")
    if not isinstance(episode_steps, (int, np.integer)) or episode_steps < 1:
      raise ValueError(f'episode_steps must be an integer >= 1, got '
                       f'{episode_steps!r}.')

    self._snake = snake or robot.Snake()
    cfg = self._snake.config
    if physics_timestep is None:
      physics_timestep = cfg.physics_timestep
    if phi_dot_max is None:
      phi_dot_max = cfg.phi_dot_max
    if not (isinstance(phi_dot_max, (int, float, np.number))
            and np.isfinite(phi_dot_max) and phi_dot_max > 0):
      raise ValueError(f'phi_dot_max must be > 0, got {phi_dot_max!r}.')
    self._arena = arena or Floor(timestep=physics_timestep)
    frame = self._arena.attach(self._snake)
    # The authors' root: free in the plane, may pitch and roll, with the
    # armature and frictionloss every joint of their model has.
    frame.add('joint', type='free', name='root', armature=cfg.joint_armature,
              frictionloss=cfg.joint_frictionloss)
    self._fixed_target = target_velocity
    self._schedule = schedule
    self._schedule_mode = schedule_mode
    self._episode_steps = int(episode_steps)
    self._phi_dot_max = float(phi_dot_max)
    self._episode = 0
    self._target = float(target_velocity if target_velocity is not None
                         else schedule[0])

    self.set_timesteps(control_timestep=control_timestep,
                       physics_timestep=physics_timestep)
    self._arena.mjcf_model.option.timestep = physics_timestep

    for obs in self._snake.observables.proprioception:
      obs.enabled = True
    self._task_observables = collections.OrderedDict(
        target_velocity=observable.Generic(
            lambda physics: np.array([self._target])),
        heading_error=observable.Generic(self._heading_error))
    for obs in self._task_observables.values():
      obs.enabled = True

    self._n_joints = cfg.n_joints
    self._torque_limit = cfg.torque_limit
    # P_hat per watt of total power: energy.normalised_power, precomputed
    # because the reward needs it every step.
    self._p_hat_per_watt = float(energy.normalised_power(
        1.0, self._n_joints, self._torque_limit, self._phi_dot_max))
    self._reset_step_state()

  # --- Properties researchers read ----------------------------------------

  @property
  def root_entity(self):
    return self._arena

  @property
  def snake(self) -> robot.Snake:
    return self._snake

  @property
  def task_observables(self):
    return self._task_observables

  @property
  def target_velocity(self) -> float:
    """The current v_t in m/s."""
    return self._target

  def set_target_velocity(self, value: float) -> None:
    """Changes v_t mid-episode (the paper's dynamic speed command)."""
    _check_speed('target_velocity', value)
    self._target = float(value)

  @property
  def episode_steps(self) -> int:
    return self._episode_steps

  @property
  def phi_dot_max(self) -> float:
    return self._phi_dot_max

  @property
  def last_velocity(self) -> float:
    """Forward progress velocity v of the last control step, m/s."""
    return self._velocity

  @property
  def last_head_progress(self) -> float:
    """The authors' velocity of the last step: head approach to the target."""
    return self._head_progress

  @property
  def target_point(self) -> np.ndarray:
    """The authors' target point (x, y) in m, placed at the step's start."""
    return self._target_point.copy()

  @property
  def last_joint_power(self) -> np.ndarray:
    """Per-joint |tau dphi| averaged over the last step's substeps, W."""
    return self._joint_power.copy()

  @property
  def last_power(self) -> float:
    """Total power P of the last step (substep mean), W."""
    return float(self._joint_power.sum())

  @property
  def last_normalised_power(self) -> float:
    """P_hat of the last step."""
    return float(self._joint_power.sum()) * self._p_hat_per_watt

  def action_spec(self, physics):
    del physics
    names = [a.name for a in self._snake.actuators]
    return dm_env.specs.BoundedArray(
        shape=(self._n_joints,), dtype=np.float64, minimum=-ACTION_LIMIT,
        maximum=ACTION_LIMIT, name='\t'.join(names))

  # --- Episode hooks --------------------------------------------------------

  def _reset_step_state(self) -> None:
    self._step = 0
    self._velocity = 0.0
    self._head_progress = 0.0
    self._joint_power = np.zeros(self._n_joints)
    self._target_point = np.array([kinematics.TARGET_DISTANCE, 0.0])

  def initialize_episode(self, physics, random_state):
    """Straight snake at rest at the origin, heading +x; picks v_t."""
    if self._fixed_target is None:
      if self._schedule_mode == 'cycle':
        index = self._episode % len(self._schedule)
      else:
        index = random_state.randint(len(self._schedule))
      self._target = self._schedule[index]
    self._episode += 1
    physics.bind(self._snake.joints).qpos = 0.0
    physics.bind(self._snake.wheel_joints).qpos = 0.0
    self._reset_step_state()
    self._bind_indices(physics)
    self._place_target(physics.data)

  def _bind_indices(self, physics) -> None:
    """Caches raw indices: the per-step code reads MuJoCo arrays directly."""
    snake = self._snake
    self._dof = np.asarray(physics.bind(snake.joints).dofadr)
    com = physics.bind(snake.mjcf_model.sensor.subtreecom[0])
    self._com_adr = slice(int(com.adr), int(com.adr) + 3)
    self._head_id = int(physics.bind(snake.head_site).element_id)
    self._tail_id = int(physics.bind(snake.tail_site).element_id)
    self._centre_id = int(physics.bind(snake.head_centre_site).element_id)
    self._camera_id = int(physics.bind(snake.camera_site).element_id)
    self._root_id = int(physics.bind(snake.root_body).element_id)
    self._dof_power = np.zeros((0, physics.model.nv))  # (substeps, nv)

  def _place_target(self, data) -> None:
    """The authors' target point, 2 m ahead of the head root on x."""
    self._target_point = kinematics.target_point(
        data.xpos[self._root_id, :2])

  def _heading_error(self, physics) -> np.ndarray:
    if not hasattr(self, '_root_id'):  # observed once before any episode.
      self._bind_indices(physics)
    data = physics.data
    error = kinematics.heading_error(
        kinematics.yaw(data.xmat[self._root_id]),
        data.site_xpos[self._camera_id, :2], self._target_point)
    return np.array([error])

  def before_step(self, physics, action, random_state):
    """Validates and applies the action; notes where the step starts."""
    del random_state
    action = _as_real_action(action, self._n_joints)
    data = physics.data
    self._start_com = data.sensordata[self._com_adr].copy()
    site_xpos = data.site_xpos
    self._start_centre = site_xpos[self._centre_id, :2].copy()
    self._heading = kinematics.heading(site_xpos[self._head_id],
                                       site_xpos[self._tail_id])
    self._place_target(data)
    self._snake.apply_action(
        physics, self._snake.config.action_to_ctrl(action), None)

  def run_substeps(self, physics, n_substeps: int) -> None:
    """Advances the physics by one control step, integrating joint power.

    This is the hot loop of every environment step, so it runs in plain
    MuJoCo calls rather than through composer's per-substep hooks (this
    task and its entities have none). It keeps dm_control's stepping order
    (mj_step2 then mj_step1, so positions are current after the step);
    after each substep's integration |qfrc_actuator * qvel| is taken over
    all dofs (only the actuated joints carry actuator force).

    Raises:
      control.PhysicsError: MuJoCo flagged an unstable state.
    """
    model, data = physics.model.ptr, physics.data.ptr
    warnings_before = data.warning.number[INSTABILITY_WARNINGS].copy()
    if self._dof_power.shape[0] != n_substeps:
      self._dof_power = np.zeros((n_substeps, model.nv))
    step_substeps(model, data, self._dof_power)
    signed_power = self._dof_power
    raised = data.warning.number[INSTABILITY_WARNINGS] > warnings_before
    if raised.any():
      names = [mujoco.mjtWarning(int(w)).name
               for w in INSTABILITY_WARNINGS[raised]]
      raise control.PhysicsError(
          f'MuJoCo reported {", ".join(names)} at t = {data.time:.3f} s')
    self._joint_power = substep_mean_power(signed_power[:, self._dof])

  def after_step(self, physics, random_state):
    """Computes the step's forward progress and head-progress velocities."""
    del random_state
    data = physics.data
    dt = self.control_timestep
    self._velocity = float(kinematics.progress_velocity(
        self._start_com, data.sensordata[self._com_adr], self._heading, dt))
    self._head_progress = float(kinematics.head_progress(
        self._start_centre, data.site_xpos[self._centre_id, :2],
        self._target_point, dt))
    self._step += 1

  def get_reward(self, physics):
    del physics
    return snake_reward(self._target, self._velocity,
                        self.last_normalised_power)

  def should_terminate_episode(self, physics):
    del physics
    return self._step >= self._episode_steps

  def get_discount(self, physics):
    del physics
    return 1.0  # The episode only ends by time limit: never a failure.


def step_substeps(model, data, signed_power: np.ndarray) -> None:
  """One control step of `len(signed_power)` physics substeps, in place.

  dm_control's order is mj_step2 then mj_step1 per substep (positions are
  current after the step); it runs here as step2, mj_step x (n - 1), step1,
  the same calls in the same order (mj_step is step1 + step2) with fewer
  round trips through Python and the GIL. After each substep's integration
  signed_power[i] = qfrc_actuator * qvel over all dofs. The task and the
  batched engine both step with this function.
  """
  qfrc_actuator, qvel = data.qfrc_actuator, data.qvel
  mujoco.mj_step2(model, data)
  np.multiply(qfrc_actuator, qvel, out=signed_power[0])
  for i in range(1, len(signed_power)):
    mujoco.mj_step(model, data)
    np.multiply(qfrc_actuator, qvel, out=signed_power[i])
  mujoco.mj_step1(model, data)


def substep_mean_power(signed_power: np.ndarray) -> np.ndarray:
  """Per-joint power of a step: mean over substeps of |tau dphi|, W.

  Args:
    signed_power: tau * dphi after each substep, shape (..., substeps,
      joints).
  """
  return np.abs(signed_power).mean(axis=-2)


def _as_real_action(action, n_joints: int) -> np.ndarray:
  """The action as a float64 vector; ValueError for a bad one."""
  kind = np.asarray(action).dtype.kind
  if kind not in 'biuf':
    raise ValueError(f'action must be real numbers, got dtype '
                     f'{np.asarray(action).dtype}.')
  action = np.asarray(action, dtype=np.float64)
  if action.shape != (n_joints,):
    raise ValueError(f'action must have shape ({n_joints},), got '
                     f'{action.shape}.')
  if not np.isfinite(action).all():
    bad = ~np.isfinite(action)
    raise ValueError(
        f'action has non-finite entries at indices {np.flatnonzero(bad)}: '
        f'{action[bad]}; the environment state is unchanged.')
  return action


def _check_speed(name: str, value) -> None:
  if not isinstance(value, (int, float, np.floating, np.integer)) or not (
      np.isfinite(value)) or value < 0:
    raise ValueError(f'{name} must be a finite speed >= 0 m/s, got {value!r}.')


class SnakeEnvironment(composer.Environment):
  """composer.Environment with a tight substep loop and a clear divergence error.

  `step` follows `composer.Environment.step` hook for hook, except that the
  physics substeps run in `TrackVelocity.run_substeps` instead of one Python
  round trip through every hook per substep: that round trip was most of
  the overhead composer adds to raw MuJoCo (README, "Speed").
  """

  def step(self, action):
    if self._reset_next_step:
      self._reset_next_step = False
      return self.reset()
    physics = self._physics_proxy
    self._hooks.before_step(physics, action, self._random_state)
    self._observation_updater.prepare_for_next_control_step()
    try:
      self._task.run_substeps(self._physics, self._n_sub_steps)
    except control.PhysicsError as e:
      self._reset_next_step = True
      raise SimulationDivergedError(
          f'The simulation diverged ({e}); the episode is over, call '
          'reset(). Usual causes: a physics_timestep too large for the '
          'contact stiffness, or extreme snake parameters.') from e
    # The updater counts physics steps: its schedule needs one call per
    # substep, though only the last one computes observations.
    for _ in range(self._n_sub_steps - 1):
      self._observation_updater.update()
    self._hooks.after_step(physics, self._random_state)
    self._observation_updater.update()
    reward = self._task.get_reward(physics)
    discount = self._task.get_discount(physics)
    observation = self._observation_updater.get_observation()
    if self._task.should_terminate_episode(physics):
      self._reset_next_step = True
      return dm_env.TimeStep(dm_env.StepType.LAST, reward, discount,
                             observation)
    return dm_env.TimeStep(dm_env.StepType.MID, reward, discount, observation)


class SimulationDivergedError(RuntimeError):
  """MuJoCo reported an unstable state (NaN or huge accelerations)."""


def _make_env(task: TrackVelocity, random, environment_kwargs):
  environment_kwargs = dict(environment_kwargs or {})
  environment_kwargs.setdefault('strip_singleton_obs_buffer_dim', True)
  return SnakeEnvironment(task, random_state=random, **environment_kwargs)


@SUITE.add('benchmarking')
def track_velocity(random=None, environment_kwargs=None, **task_kwargs):
  """The paper's task: track v_t (schedule 0.05-0.25 m/s) efficiently."""
  return _make_env(TrackVelocity(**_split_snake_kwargs(task_kwargs)), random,
                   environment_kwargs)


@SUITE.add('benchmarking')
def track_velocity_torque(random=None, environment_kwargs=None, **task_kwargs):
  """The same task driven by torque motors instead of servos."""
  task_kwargs = dict(task_kwargs)
  task_kwargs.setdefault('actuator', 'torque')
  return _make_env(TrackVelocity(**_split_snake_kwargs(task_kwargs)), random,
                   environment_kwargs)


SNAKE_KWARGS = frozenset(robot.SnakeConfig.field_names()) | {'preset'}


def _split_snake_kwargs(task_kwargs: dict) -> dict:
  """Lets task_kwargs carry a preset and snake constants on top of it.

  E.g. {'preset': 'light', 'wheel_damping': 0.002}.
  """
  snake_fields = SNAKE_KWARGS
  snake_kwargs = {k: v for k, v in task_kwargs.items() if k in snake_fields}
  rest = {k: v for k, v in task_kwargs.items() if k not in snake_fields}
  if snake_kwargs:
    if 'snake' in rest:
      raise ValueError('Pass either a snake or snake constants '
                       f'{sorted(snake_kwargs)}, not both.')
    rest['snake'] = robot.Snake(**snake_kwargs)
  return rest
