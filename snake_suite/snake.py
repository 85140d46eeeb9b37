"""Snake domain: the paper's velocity-tracking task with its energy reward.

Reward (Bing et al. 2019, eq. 8): r = r_v * r_P with
  r_v = max(0, 1 - |v_t - v| / a1) ** (1 / a2)
  r_P = |1 - P_hat| ** (b1 ** -2)
and a1 = a2 = 0.2, b1 = 0.6.

The velocity v is the snake's *progress*: the displacement of its centre of
mass during the control step, projected on its heading (the horizontal unit
vector from the tail tip to the head tip at the start of the step), divided
by the step duration. The paper rewards the head velocity v_1, but the head
of an undulating snake swings sideways at several times the forward speed: a
snake that wiggles in place would earn velocity reward. Progress of the
centre of mass cannot be faked that way. v_1 stays in the observation.
"""

from __future__ import annotations

import collections
import math
from typing import Sequence

import dm_env
import mujoco
import numpy as np
from dm_control import composer
from dm_control.composer.observation import observable
from dm_control.rl import control
from dm_control.utils import containers

from snake_suite import energy
from snake_suite.models import arena as arena_lib
from snake_suite.models import snake as snake_lib

SUITE = containers.TaggedTasks()

# MuJoCo warnings that mean the simulation has gone unstable.
_INSTABILITY_WARNINGS = np.array([
    int(mujoco.mjtWarning.mjWARN_BADQPOS), int(mujoco.mjtWarning.mjWARN_BADQVEL),
    int(mujoco.mjtWarning.mjWARN_BADQACC)])

CONTROL_TIMESTEP = 0.05  # s, the paper's 50 ms per step.
EPISODE_STEPS = 1000  # control steps per episode.
ACTION_LIMIT = 1.5  # the paper's action range [-1.5, 1.5] ...
# ... maps linearly onto joint targets in [-90 deg, 90 deg].
ACTION_TO_ANGLE = snake_lib.JOINT_RANGE / ACTION_LIMIT
TRAINING_SCHEDULE = (0.05, 0.10, 0.15, 0.20, 0.25)  # m/s, per episode.
A1 = 0.2  # m/s: r_v reaches 0 at |v_t - v| = a1.
A2 = 0.2  # shape exponent of r_v.
B1 = 0.6  # slope of r_P.
# The paper's 26-value observation, in its order (Table 2): phi, dphi, v_1,
# tau, v_t. Environments return a dict; agents flatten it in this order.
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

  Observation (26 values): the snake's joint angles, joint speeds, head speed
  and joint torques, then the target speed. Action (8 values) in
  [-1.5, 1.5]: joint targets, scaled linearly to [-90 deg, 90 deg] (for the
  torque-motor variant: the actuator force, scaled to [-20 N, 20 N]).
  Values outside the range are clipped; NaN or inf raise ValueError.
  """

  def __init__(self,
               snake: snake_lib.Snake | None = None,
               arena: arena_lib.Floor | None = None,
               target_velocity: float | None = None,
               schedule: Sequence[float] = TRAINING_SCHEDULE,
               schedule_mode: str = 'cycle',
               episode_steps: int = EPISODE_STEPS,
               physics_timestep: float = arena_lib.PHYSICS_TIMESTEP,
               control_timestep: float = CONTROL_TIMESTEP,
               phi_dot_max: float = energy.PHI_DOT_MAX):
    """Builds the task.

    Args:
      snake: The robot; a default `Snake()` if None.
      arena: The floor; a default `Floor` at `physics_timestep` if None.
      target_velocity: Fixed target speed v_t in m/s, or None to take it from
        `schedule` each episode.
      schedule: Target speeds an episode draws from when `target_velocity` is
        None (the paper's training schedule by default).
      schedule_mode: 'cycle' (the paper: iterate over the schedule, one value
        per episode) or 'random' (uniform draw with the task's random state).
      episode_steps: Control steps per episode (fixed length, no early end).
      physics_timestep: MuJoCo timestep in s; must divide control_timestep.
      control_timestep: Duration of one agent step in s.
      phi_dot_max: Joint speed normalising P_hat, rad/s.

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
    if not phi_dot_max > 0:
      raise ValueError(f'phi_dot_max must be > 0, got {phi_dot_max!r}.')

    self._snake = snake or snake_lib.Snake()
    self._arena = arena or arena_lib.Floor(timestep=physics_timestep)
    self._arena.add_free_entity(self._snake)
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
            lambda physics: np.array([self._target])))
    self._task_observables['target_velocity'].enabled = True

    cfg = self._snake.config
    self._n_joints = cfg.n_joints
    self._torque_limit = cfg.torque_limit
    # P_hat per watt of total power: energy.normalised_power, precomputed
    # because the reward needs it every step.
    self._p_hat_per_watt = float(energy.normalised_power(
        1.0, self._n_joints, self._torque_limit, self._phi_dot_max))
    self._ctrl_scale = (ACTION_TO_ANGLE if cfg.actuator == 'servo'
                        else cfg.force_limit / ACTION_LIMIT)
    self._reset_step_state()

  # --- Properties researchers read ----------------------------------------

  @property
  def root_entity(self):
    return self._arena

  @property
  def snake(self) -> snake_lib.Snake:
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
    self._joint_power = np.zeros(self._n_joints)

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

  def _bind_indices(self, physics) -> None:
    """Caches raw indices: the per-step code reads MuJoCo arrays directly."""
    self._dof = np.asarray(physics.bind(self._snake.joints).dofadr)
    com = physics.bind(self._snake.mjcf_model.sensor.subtreecom[0])
    self._com_adr = slice(int(com.adr), int(com.adr) + 3)
    self._head_id = int(physics.bind(self._snake.head_site).element_id)
    self._tail_id = int(physics.bind(self._snake.tail_site).element_id)
    self._dof_power = np.zeros((0, physics.model.nv))  # (substeps, nv)

  def before_step(self, physics, action, random_state):
    """Validates and applies the action; notes where the step starts."""
    del random_state
    action = np.asarray(action, dtype=np.float64)
    if action.shape != (self._n_joints,):
      raise ValueError(f'action must have shape ({self._n_joints},), got '
                       f'{action.shape}.')
    if not np.isfinite(action).all():
      bad = ~np.isfinite(action)
      raise ValueError(
          f'action has non-finite entries at indices {np.flatnonzero(bad)}: '
          f'{action[bad]}; the environment state is unchanged.')
    action = np.minimum(np.maximum(action, -ACTION_LIMIT), ACTION_LIMIT)
    data = physics.data
    self._start_com = data.sensordata[self._com_adr].copy()
    self._heading = self._heading_of(data)
    self._snake.apply_action(physics, action * self._ctrl_scale, None)

  def run_substeps(self, physics, n_substeps: int) -> None:
    """Advances the physics by one control step, integrating joint power.

    This is the hot loop of every environment step, so it runs in plain
    MuJoCo calls rather than through composer's per-substep hooks (this
    task and its entities have none). It keeps dm_control's stepping order
    (mj_step2 then mj_step1, so positions are current after each substep);
    after each substep |qfrc_actuator * qvel| accumulates over all dofs
    (only the actuated joints carry actuator force).

    Raises:
      control.PhysicsError: MuJoCo flagged an unstable state.
    """
    model, data = physics.model.ptr, physics.data.ptr
    warnings_before = data.warning.number[_INSTABILITY_WARNINGS].copy()
    if self._dof_power.shape[0] != n_substeps:
      self._dof_power = np.zeros((n_substeps, model.nv))
    signed_power = self._dof_power
    qfrc_actuator, qvel = data.qfrc_actuator, data.qvel
    for i in range(n_substeps):
      mujoco.mj_step2(model, data)
      mujoco.mj_step1(model, data)
      np.multiply(qfrc_actuator, qvel, out=signed_power[i])
    raised = data.warning.number[_INSTABILITY_WARNINGS] > warnings_before
    if raised.any():
      names = [mujoco.mjtWarning(int(w)).name
               for w in _INSTABILITY_WARNINGS[raised]]
      raise control.PhysicsError(
          f'MuJoCo reported {", ".join(names)} at t = {data.time:.3f} s')
    self._joint_power = np.abs(signed_power[:, self._dof]).mean(axis=0)

  def after_step(self, physics, random_state):
    """Computes the step's forward progress velocity."""
    del random_state
    displacement = physics.data.sensordata[self._com_adr] - self._start_com
    self._velocity = float(displacement[:2] @ self._heading) / (
        self.control_timestep)
    self._step += 1

  def _heading_of(self, data) -> np.ndarray:
    """Horizontal unit vector from tail tip to head tip."""
    site_xpos = data.site_xpos
    chord = site_xpos[self._head_id, :2] - site_xpos[self._tail_id, :2]
    norm = math.hypot(chord[0], chord[1])
    return chord / norm if norm > 1e-9 else np.array([1.0, 0.0])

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


def _split_snake_kwargs(task_kwargs: dict) -> dict:
  """Lets task_kwargs carry snake constants, e.g. {'wheel_damping': 0.002}."""
  snake_fields = set(snake_lib.SnakeConfig.__dataclass_fields__)
  snake_kwargs = {k: v for k, v in task_kwargs.items() if k in snake_fields}
  rest = {k: v for k, v in task_kwargs.items() if k not in snake_fields}
  if snake_kwargs:
    if 'snake' in rest:
      raise ValueError('Pass either a snake or snake constants '
                       f'{sorted(snake_kwargs)}, not both.')
    rest['snake'] = snake_lib.Snake(**snake_kwargs)
  return rest
