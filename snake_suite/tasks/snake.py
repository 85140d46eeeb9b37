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
import inspect
from typing import Sequence

import dm_env
import mujoco
import numpy as np
from absl import logging
from dm_control import composer
from dm_control.composer.observation import observable
from dm_control.rl import control
from dm_control.utils import containers

from snake_suite.models import robot
from snake_suite.models.arena import Floor
from snake_suite.physics import energy, kinematics

__all__ = ['SUITE', 'INSTABILITY_WARNINGS', 'CONTROL_TIMESTEP',
    'EPISODE_STEPS', 'ACTION_LIMIT', 'TRAINING_SCHEDULE', 'A1', 'A2', 'B1',
    'OBSERVATION_KEYS', 'flatten_observation', 'velocity_reward',
    'power_reward', 'snake_reward', 'TrackVelocity', 'step_substeps',
    'substep_mean_power', 'SnakeEnvironment', 'SimulationDivergedError',
    'SNAKE_KWARGS', 'task_kwargs_of', 'check_task_kwargs', 'make_environment',
    'track_velocity', 'track_velocity_torque']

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
               phi_dot_max: float | None = None,
               power_scale_w: float | None = None,
               warmup_episodes: int = 0,
               warmup_velocity: float = 0.1):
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
      power_scale_w: A training option, not the paper's reward: the power
        term of the reward uses P / power_scale_w (capped at 1) instead of
        P_hat. On the authors' robot P_hat = P / 4000 W, so r_P moves by
        under 1 % over the gaits' 5-100 W and barely shapes a policy; a
        scale near the gaits' power makes it act. None (default) is the
        paper's reward. Reported P_hat and every metric are unchanged.
      warmup_episodes: The task's first this many episodes (counted from
        its construction) use `warmup_velocity` instead of their own target;
        the later ones take `target_velocity`, or the schedule from its
        first value (in 'cycle' mode). The paper's PPO protocol: 100
        episodes at 0.10 m/s. 0 (default): no warm-up.
      warmup_velocity: Target speed of the warm-up episodes, m/s.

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
    if (not isinstance(warmup_episodes, (int, np.integer))
        or isinstance(warmup_episodes, (bool, np.bool_))
        or warmup_episodes < 0):
      raise ValueError(f'warmup_episodes must be an integer >= 0, got '
                       f'{warmup_episodes!r}.')
    _check_speed('warmup_velocity', warmup_velocity)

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
    if power_scale_w is not None and not (
        isinstance(power_scale_w, (int, float, np.number))
        and np.isfinite(power_scale_w) and power_scale_w > 0):
      raise ValueError(f'power_scale_w must be None or > 0, got '
                       f'{power_scale_w!r}.')
    self._power_scale_w = (None if power_scale_w is None
                           else float(power_scale_w))
    self._warmup_episodes = int(warmup_episodes)
    self._warmup_velocity = float(warmup_velocity)
    self._episode = 0
    if self._warmup_episodes:
      self._target = self._warmup_velocity
    else:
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
  def step_count(self) -> int:
    """Control steps taken this episode (0 in the first `before_step`)."""
    return self._step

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

  @property
  def power_scale_w(self) -> float | None:
    """The reward's power scale (None: the paper's P_hat)."""
    return self._power_scale_w

  def reward_power(self, power_w):
    """What the reward's power term reads for total power P (W): P_hat,
    or P / power_scale_w capped at 1 under that training option."""
    power_w = np.asarray(power_w, dtype=np.float64)
    if self._power_scale_w is None:
      return power_w * self._p_hat_per_watt
    return np.minimum(power_w / self._power_scale_w, 1.0)

  def action_spec(self, physics):
    del physics
    names = [a.name for a in self._snake.actuators]
    return dm_env.specs.BoundedArray(
        shape=(self._n_joints,), dtype=np.float64, minimum=-ACTION_LIMIT,
        maximum=ACTION_LIMIT, name='\t'.join(names))

  # --- Episode hooks --------------------------------------------------------

  def _reset_step_state(self) -> None:
    self._step = 0
    self._step_start_time = 0.0
    self._substeps_done = 0
    self._velocity = 0.0
    self._head_progress = 0.0
    self._joint_power = np.zeros(self._n_joints)
    self._target_point = np.array([kinematics.TARGET_DISTANCE, 0.0])

  @property
  def warmup_episodes(self) -> int:
    """Episodes at `warmup_velocity` before the task's own targets."""
    return self._warmup_episodes

  @property
  def warmup_velocity(self) -> float:
    """Target speed of the warm-up episodes, m/s."""
    return self._warmup_velocity

  @property
  def episode(self) -> int:
    """Episodes started so far (the one in progress included)."""
    return self._episode

  def initialize_episode(self, physics, random_state):
    """Straight snake at rest at the origin, heading +x; picks v_t.

    The first `warmup_episodes` episodes take `warmup_velocity`; then a
    fixed `target_velocity` holds (a `set_target_velocity` carries over
    into the next episodes), or the schedule picks one per episode, in
    'cycle' mode from its first value on.
    """
    warmup = self._warmup_episodes
    if self._episode < warmup:
      self._target = self._warmup_velocity
    elif self._fixed_target is None:
      if self._schedule_mode == 'cycle':
        index = (self._episode - warmup) % len(self._schedule)
      else:
        index = random_state.randint(len(self._schedule))
      self._target = self._schedule[index]
    elif self._episode == warmup > 0:  # the warm-up is over.
      self._target = float(self._fixed_target)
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
    # Signed power of each substep, (substeps, nv).
    self._dof_power = np.zeros((self.physics_steps_per_control_step,
                                physics.model.nv))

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
    self._step_start_time = data.time
    self._substeps_done = 0
    self._snake.apply_action(
        physics, self._snake.config.action_to_ctrl(action), None)

  def after_substep(self, physics, random_state):
    """Takes one substep's joint power, for composer's own substep loop.

    `SnakeEnvironment` normally steps through `run_substeps`, which does the
    same for all substeps of a step at once; this hook is what composer's
    stock `step` (taken when some other substep hook must run) calls, so
    that both ways give the same power.
    """
    del random_state
    data = physics.data
    if self._substeps_done == len(self._dof_power):  # n_sub_steps override.
      self._dof_power = np.concatenate(
          [self._dof_power, np.zeros_like(self._dof_power[:1])])
    np.multiply(data.qfrc_actuator, data.qvel,
                out=self._dof_power[self._substeps_done])
    self._substeps_done += 1

  def run_substeps(self, physics, n_substeps: int) -> None:
    """Advances the physics by one control step, integrating joint power.

    This is the hot loop of every environment step, so it runs in plain
    MuJoCo calls rather than through composer's per-substep hooks
    (`SnakeEnvironment` calls it only when no substep hook but this task's
    `after_substep`, which it reproduces, would run). It keeps dm_control's
    stepping order (mj_step2 then mj_step1, so positions are current after
    the step); after each substep's integration |qfrc_actuator * qvel| is
    taken over all dofs (only the actuated joints carry actuator force).

    Raises:
      control.PhysicsError: MuJoCo raised a warning during the step (as
        dm_control's `Physics.step` does, any warning counts), or reset the
        state (time went back), naming when it flagged the state.
    """
    model, data = physics.model.ptr, physics.data.ptr
    warnings = data.warning.number
    warnings_before = warnings.copy()
    self._step_start_time = data.time
    if self._dof_power.shape[0] != n_substeps:
      self._dof_power = np.zeros((n_substeps, model.nv))
    step_substeps(model, data, self._dof_power)
    self._substeps_done = n_substeps
    raised = warnings > warnings_before
    dt = model.opt.timestep
    end = self._step_start_time + n_substeps * dt
    if raised.any() or abs(data.time - end) > 0.5 * dt:
      raise control.PhysicsError(
          f'MuJoCo reported {_warning_names(raised)} at t = '
          f'{self._instability_time(data.time, n_substeps, dt):.4f} s')

  def _instability_time(self, time: float, integrations: int,
                        dt: float) -> float:
    """The simulated time at which MuJoCo flagged an unstable state, s.

    MuJoCo's checks (mj_checkPos, mj_checkVel in mj_step1; mj_checkAcc in
    mj_step2) run before the call integrates; on a bad value they log that
    time and reset the state (mj_resetData: time 0); the call then
    completes, integrating from the reset state. So `physics.data.time`
    after the step counts only the integrations after the reset, and the
    flagged time is the step's start plus the integrations before it.

    Args:
      time: `data.time` after the step (or the failing substep).
      integrations: Integrations the calls of the step would have made
        (mj_step2 and mj_step each integrate once, mj_step1 not): n for
        `run_substeps`, completed substeps + 1 for composer's loop, which
        stops after the substep that failed.
      dt: The physics timestep, s.

    Returns:
      The flagged time, or `time` if the state was not reset (MuJoCo's
      autoreset disabled), when only "by `time`" is known.
    """
    start = self._step_start_time
    if abs(time - (start + integrations * dt)) <= 0.5 * dt:
      return time
    return start + (integrations - round(time / dt)) * dt

  def after_step(self, physics, random_state):
    """Computes the step's forward progress, head progress and power.

    After a step MuJoCo flagged (returned only with
    raise_exception_on_physics_error=False, with reward 0) these figures
    describe MuJoCo's reset state and mean nothing; the power is NaN if no
    substep completed.
    """
    del random_state
    data = physics.data
    dt = self.control_timestep
    self._velocity = float(kinematics.progress_velocity(
        self._start_com, data.sensordata[self._com_adr], self._heading, dt))
    self._head_progress = float(kinematics.head_progress(
        self._start_centre, data.site_xpos[self._centre_id, :2],
        self._target_point, dt))
    if self._substeps_done:
      self._joint_power = substep_mean_power(
          self._dof_power[:self._substeps_done, self._dof])
    else:
      self._joint_power = np.full(self._n_joints, np.nan)
    self._step += 1

  def get_reward(self, physics):
    del physics
    return snake_reward(self._target, self._velocity,
                        float(self.reward_power(self.last_power)))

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


def _warning_names(raised: np.ndarray) -> str:
  """The names of the MuJoCo warnings flagged in `raised` (by index)."""
  names = [mujoco.mjtWarning(int(w)).name for w in np.flatnonzero(raised)]
  return ', '.join(names) or 'a reset of the state'


def _noop_body():
  pass


def _noop_body_with_docstring():
  """A docstring shifts the constants' indices, so the bytecode differs."""


# Bytecode of a function whose body does nothing (composer skips such entity
# hooks by the same test).
_NOOP_CODES = frozenset(f.__code__.co_code for f in (
    _noop_body, _noop_body_with_docstring))


def _is_noop(method, base_function) -> bool:
  """Whether a bound hook is `base_function` (a no-op) or does nothing."""
  function = getattr(method, '__func__', method)
  if function is base_function:
    return True
  code = getattr(function, '__code__', None)
  return code is not None and code.co_code in _NOOP_CODES


def _entities_have_substep_hooks(task) -> bool:
  """Whether an entity of the task defines a substep hook that does anything.

  An entity's hook counts unless it is composer.Entity's own no-op or an
  empty function, the same rule composer uses to skip hooks; a hook set on
  the instance (monkeypatched) counts like an override.
  """
  for entity in task.root_entity.iter_entities():
    if not (_is_noop(entity.before_substep, composer.Entity.before_substep)
            and _is_noop(entity.after_substep,
                         composer.Entity.after_substep)):
      return True
  return False


def _task_substeps_run_fast(task) -> bool:
  """Whether `task.run_substeps` does all the task's substep hooks do.

  True for a task whose before_substep does nothing and whose after_substep
  is `TrackVelocity.after_substep` (the power integration `run_substeps`
  reproduces) or does nothing. A subclass or instance overriding either
  hook gets composer's stock loop.
  """
  if not callable(getattr(task, 'run_substeps', None)):
    return False
  after = task.after_substep
  return (_is_noop(task.before_substep, composer.Task.before_substep)
          and (getattr(after, '__func__', None) is TrackVelocity.after_substep
               or _is_noop(after, composer.Task.after_substep)))


# composer.Environment's state the fast step reads and writes (dm_control
# 1.0.x, see setup.py). If a release renames any, every step falls back to
# composer's own `step`.
_COMPOSER_STATE = ('_reset_next_step', '_hooks', '_observation_updater',
                   '_physics', '_n_sub_steps')
_SUBSTEP_HOOKS = ('before_substep', 'after_substep')
_COMPOSER_ARGUMENTS = inspect.signature(composer.Environment.__init__)


class SnakeEnvironment(composer.Environment):
  """composer.Environment with a tight substep loop and a clear error.

  It takes every argument composer.Environment takes, with the same
  meaning. `step` follows `composer.Environment.step` hook for hook,
  except that the physics substeps run in `TrackVelocity.run_substeps`
  instead of one Python round trip through every hook per substep: that
  round trip was most of the overhead composer adds to raw MuJoCo (README,
  "Speed"). The fast loop is taken only while it skips nothing: when the
  task has no substep hook but the power integration `run_substeps` does
  itself (checked every step), no entity has one and the physics steps as
  `run_substeps` does, dm_control's legacy step without RK4 (both checked
  at every reset, when composer memoises entity hooks and compiles the
  physics), and no extra substep hook was added. Otherwise `step` is
  composer's own.

  Two differences from composer, on purpose:
    * A diverged simulation raises `SimulationDivergedError` (a
      `control.PhysicsError`) that says when MuJoCo flagged the state, and
      the next `step` resets; composer raises a bare PhysicsError and steps
      on from MuJoCo's reset state. With
      raise_exception_on_physics_error=False both log a warning and end
      the episode (LAST, reward 0, discount 0).
    * `time_limit` ends the episode once the physics time is within half a
      physics timestep of the limit: composer compares the accumulated
      float time, which after 80 substeps of 12.5 ms is 0.9999999999999984
      s, so a 1 s limit ran 21 steps of 50 ms instead of 20.
  """

  def __init__(self, task, *args, **kwargs):
    """Builds the environment; arguments as `composer.Environment`'s."""
    arguments = _COMPOSER_ARGUMENTS.bind(self, task, *args, **kwargs)
    arguments.apply_defaults()
    self._time_limit_s = float(arguments.arguments['time_limit'])
    self._raise_on_physics_error = bool(
        arguments.arguments['raise_exception_on_physics_error'])
    # The time limit is applied in `_at_time_limit`, in both loops.
    arguments.arguments['time_limit'] = float('inf')
    self._extra_substep_hooks = False
    self._fast_loop_possible = False  # until scanned.
    super().__init__(*arguments.args[1:], **arguments.kwargs)
    self._fast_loop_supported = all(
        hasattr(self, name) for name in _COMPOSER_STATE)
    self._scan_for_fast_loop()

  @property
  def time_limit(self) -> float:
    """The episode's time limit in s (inf for none)."""
    return self._time_limit_s

  @property
  def uses_fast_loop(self) -> bool:
    """Whether the next `step` runs the substeps in `run_substeps`."""
    return self._fast_loop_possible and _task_substeps_run_fast(self._task)

  def add_extra_hook(self, hook_name, hook_callable):
    super().add_extra_hook(hook_name, hook_callable)
    if hook_name in _SUBSTEP_HOOKS:
      self._extra_substep_hooks = True
      self._fast_loop_possible = False

  def reset(self):
    timestep = super().reset()
    self._scan_for_fast_loop()
    return timestep

  def _scan_for_fast_loop(self) -> None:
    """What of `uses_fast_loop` holds for the episode, read at each reset.

    composer memoises entity hooks and builds the physics (legacy_step,
    integrator) when it compiles, at reset; so the entities and physics are
    scanned then, the task's own hooks (cheap to check) at every step.
    """
    if not self._fast_loop_supported or self._extra_substep_hooks:
      self._fast_loop_possible = False
      return
    physics = self._physics
    self._fast_loop_possible = (
        not _entities_have_substep_hooks(self._task)
        and getattr(physics, 'legacy_step', True)
        and physics.model.opt.integrator != mujoco.mjtIntegrator.mjINT_RK4)

  def _at_time_limit(self) -> bool:
    """Whether the physics time has reached `time_limit`.

    The time advances in whole physics timesteps, up to float rounding;
    within half a timestep of the limit is at it.
    """
    physics = self._physics
    return physics.time() >= self._time_limit_s - 0.5 * physics.timestep()

  def step(self, action):
    """Updates the environment using the action and returns a `TimeStep`."""
    if not self.uses_fast_loop:
      return self._composer_step(action)
    if self._reset_next_step:
      self._reset_next_step = False
      return self.reset()
    self.begin_fast_step(action)
    diverged = False
    try:
      self.run_fast_substeps()
    except control.PhysicsError as e:
      if self._raise_on_physics_error:
        self._reset_next_step = True
        raise _diverged_error(str(e)) from e
      logging.warning('%s; the episode ends.', e)
      diverged = True
    return self.finish_fast_step(diverged)

  # The fast step in three parts, so that `wrappers.vector` can run the
  # middle one (the physics, GIL released) for many copies in threads.

  def begin_fast_step(self, action) -> None:
    """Part 1 of a fast step: the task's before_step, in Python."""
    self._hooks.before_step(self.physics, action, self.random_state)
    self._observation_updater.prepare_for_next_control_step()

  def run_fast_substeps(self) -> None:
    """Part 2: the physics substeps (raises control.PhysicsError)."""
    self._task.run_substeps(self._physics, self._n_sub_steps)

  def finish_fast_step(self, diverged: bool = False) -> dm_env.TimeStep:
    """Part 3: after_step, reward, discount and the observation."""
    task, physics = self._task, self.physics
    updater = self._observation_updater
    # The updater counts physics steps: its schedule needs one call per
    # substep, though only the last one computes observations.
    for _ in range(self._n_sub_steps - 1):
      updater.update()
    self._hooks.after_step(physics, self.random_state)
    updater.update()
    if diverged:
      reward, discount, last = 0.0, 0.0, True
    else:
      reward = task.get_reward(physics)
      discount = task.get_discount(physics)
      last = task.should_terminate_episode(physics) or self._at_time_limit()
    observation = updater.get_observation()
    if last:
      self._reset_next_step = True
      return dm_env.TimeStep(dm_env.StepType.LAST, reward, discount,
                             observation)
    return dm_env.TimeStep(dm_env.StepType.MID, reward, discount, observation)

  def _composer_step(self, action) -> dm_env.TimeStep:
    """composer's stock `step`, with this class's error and time limit."""
    try:
      timestep = super().step(action)
    except control.PhysicsError as e:
      self._reset_next_step = True
      detail = str(e)
      task = self._task
      if isinstance(task, TrackVelocity):
        # composer stopped after the failing substep, which the task's
        # after_substep did not count.

        when = task._instability_time(self._physics.data.time,
                                      task._substeps_done + 1,
                                      self._physics.timestep())
        detail += f' at t = {when:.4f} s'
      raise _diverged_error(detail) from e
    if timestep.mid() and self._at_time_limit():
      self._reset_next_step = True
      return timestep._replace(step_type=dm_env.StepType.LAST)
    return timestep


class SimulationDivergedError(control.PhysicsError):
  """MuJoCo reported an unstable state (NaN or huge accelerations).

  A `control.PhysicsError` (a RuntimeError), so code written for composer's
  error catches it.
  """


def _diverged_error(detail: str) -> SimulationDivergedError:
  return SimulationDivergedError(
      f'The simulation diverged ({detail}); the episode is over, call '
      'reset(). Usual causes: a physics_timestep too large for the contact '
      'stiffness, or extreme snake parameters.')


SNAKE_KWARGS = frozenset(robot.SnakeConfig.field_names()) | {'preset'}


def task_kwargs_of(task_class) -> frozenset[str]:
  """The task_kwargs a factory building `task_class` accepts.

  The task's constructor arguments plus the snake constants that
  `make_environment` turns into its `snake`. A constructor taking **kwargs
  is taken to hand them to its base class's (`super().__init__(**kwargs)`),
  whose arguments count too.
  """
  names = set()
  for cls in task_class.__mro__:
    if '__init__' not in vars(cls):
      continue
    parameters = inspect.signature(vars(cls)['__init__']).parameters.values()
    names.update(p.name for p in parameters
                 if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY))
    if not any(p.kind is p.VAR_KEYWORD for p in parameters):
      break
  return frozenset(names - {'self'}) | SNAKE_KWARGS


def check_task_kwargs(task_class, task_kwargs) -> None:
  """Names the keys `task_class` does not take, before any model is built.

  Raises:
    ValueError: Unknown keys, listing the valid ones.
  """
  valid = task_kwargs_of(task_class)
  unknown = set(task_kwargs) - valid
  if unknown:
    raise ValueError(f'Unknown task_kwargs {sorted(unknown)} of '
                     f'{task_class.__name__}; valid: {sorted(valid)}.')


def make_environment(task_class, random=None, environment_kwargs=None,
                     task_kwargs=None) -> SnakeEnvironment:
  """A `SnakeEnvironment` of `task_class(**task_kwargs)`: a factory's body.

  Every snake task factory builds its environment here, so each checks the
  task_kwargs against its own task (a subclass with other arguments
  included) and takes a preset and snake constants on top of them.

  Args:
    task_class: `TrackVelocity` or a subclass.
    random: Seed or `numpy.random.RandomState` of the environment.
    environment_kwargs: Arguments of `composer.Environment`.
    task_kwargs: Arguments of the task, a snake `preset` and snake
      constants (see `SnakeConfig`).

  Raises:
    ValueError: An unknown key, or an invalid value, named.
  """
  task_kwargs = dict(task_kwargs or {})
  check_task_kwargs(task_class, task_kwargs)
  environment_kwargs = dict(environment_kwargs or {})
  environment_kwargs.setdefault('strip_singleton_obs_buffer_dim', True)
  task = task_class(**_split_snake_kwargs(task_kwargs))
  return SnakeEnvironment(task, random_state=random, **environment_kwargs)


def _builds(task_class):
  """Declares the task a factory builds, so `suite.load` checks its kwargs.

  `suite.load` reads the factory's `valid_task_kwargs` and names unknown
  keys before calling it.
  """
  def decorate(factory):
    factory.valid_task_kwargs = task_kwargs_of(task_class)
    return factory
  return decorate


@SUITE.add('benchmarking')
@_builds(TrackVelocity)
def track_velocity(random=None, environment_kwargs=None, **task_kwargs):
  """The paper's task: track v_t (schedule 0.05-0.25 m/s) efficiently."""
  return make_environment(TrackVelocity, random, environment_kwargs,
                          task_kwargs)


@SUITE.add('benchmarking')
@_builds(TrackVelocity)
def track_velocity_torque(random=None, environment_kwargs=None, **task_kwargs):
  """The same task driven by torque motors instead of servos."""
  task_kwargs = dict(task_kwargs)
  task_kwargs.setdefault('actuator', 'torque')
  return make_environment(TrackVelocity, random, environment_kwargs,
                          task_kwargs)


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
