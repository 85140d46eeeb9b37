"""Snake domain: the paper's velocity-tracking task with its energy reward.

Reward (Bing et al. 2019, eq. 8): r = r_v * r_P with
  r_v = max(0, 1 - |v_t - v| / a1) ** (1 / a2)
  r_P = |1 - P_hat| ** (b1 ** -2)
and a1 = a2 = 0.2, b1 = 0.6. The floor max(0, .) is the suite's: the
printed equation and the authors' code have none, so beyond v_t +- a1 their
r_v is negative (an odd power, 1/a2 = 5). `velocity_reward_shape='authors'`
gives theirs; the default keeps every reward in [0, 1], as dm_control's
suite does and as the shipped policy was trained.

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

Three velocity readings of each step, all reported (`VELOCITY_READINGS`):

  'com_progress'   v above, the reward's by default;
  'head_progress'  the head box centre's approach to the authors' target
                   point, from fresh positions at both ends of the step;
  'authors'        the same approach read as the authors' gym environment
                   reads it (their `mujoco_planar_snake_cars_cam.py`,
                   commit 0137a80, `step`; the BO script of e413ec3 drives
                   the same environment): the start is fresh (`set_state`
                   runs `mj_forward`), but the end is `geom_xpos` after
                   `frame_skip` calls of `mj_step`, which computes positions
                   *before* it integrates, so it holds the head after n - 1
                   of the n substeps. Their progress over 3 of 4 substeps
                   is divided by the whole 0.05 s: about 0.75 x the head's
                   true progress. Every velocity of the paper (its targets,
                   Figure 3's axis, the 0.15 m/s headline) and of their logs
                   is in this reading.

`reward_velocity='authors'` makes the reward (and so the target v_t) use
their reading, to train as they trained; the metrics stay all three.

The authors' target point (2 m ahead of the head on the x axis, placed at the
start of every step) also defines `heading_error`, the observation their
closed-loop gait steers with; it is not part of the paper's 26 values.
"""

from __future__ import annotations

import collections
import dataclasses
import inspect
import math
from typing import Any, Mapping, Sequence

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
from snake_suite.tasks.config import (
  CONTROL_TIMESTEP,
  DAMAGE_MODES,
  DEFAULT_READING,
  ENTITY_KWARGS,
  EPISODE_STEPS,
  ROBUSTNESS_OPTIONS,
  SNAKE_KWARGS,
  TRAINING_SCHEDULE,
  VELOCITY_READINGS,
  VELOCITY_REWARD_SHAPES,
  JointDamage,
  Variation,
  VelocityConfig,
  _check_speed,
  check_reading,
  parse_damaged_joints,
)

__all__ = ['SUITE', 'INSTABILITY_WARNINGS', 'CONTROL_TIMESTEP',
    'EPISODE_STEPS', 'ACTION_LIMIT', 'TRAINING_SCHEDULE', 'A1', 'A2', 'B1',
    'OBSERVATION_KEYS', 'flatten_observation', 'policy_observation_keys', 'velocity_reward',
    'power_reward', 'snake_reward', 'TrackVelocity', 'step_substeps',
    'substep_mean_power', 'SnakeEnvironment', 'SimulationDivergedError',
    'SNAKE_KWARGS', 'task_kwargs_of', 'check_task_kwargs', 'make_environment',
    'add_task',
    'track_velocity', 'track_velocity_torque', 'Variation', 'DAMAGE_MODES',
    'JointDamage', 'parse_damaged_joints', 'ROBUSTNESS_OPTIONS',
    'format_parameters', 'VELOCITY_READINGS', 'DEFAULT_READING',
    'check_reading', 'VELOCITY_REWARD_SHAPES']

SUITE = containers.TaggedTasks()

# MuJoCo warnings that mean the simulation has gone unstable.
INSTABILITY_WARNINGS = np.array([
    int(mujoco.mjtWarning.mjWARN_BADQPOS), int(mujoco.mjtWarning.mjWARN_BADQVEL),
    int(mujoco.mjtWarning.mjWARN_BADQACC)])

ACTION_LIMIT = robot.ACTION_LIMIT  # the paper's action range +-1.5.
A1 = 0.2  # m/s: r_v reaches 0 at |v_t - v| = a1.
A2 = 0.2  # shape exponent of r_v.
B1 = 0.6  # slope of r_P.

# The paper's 26-value observation, in its order (Table 2): phi, dphi, v_1,
# tau, v_t. Environments return a dict (which also holds `heading_error`);
# agents flatten it in this order.
OBSERVATION_KEYS = ('snake/joints_pos', 'snake/joints_vel',
                    'snake/head_velocity', 'snake/joints_torque',
                    'target_velocity')


def flatten_observation(observation,
                        keys: Sequence[str] = OBSERVATION_KEYS) -> np.ndarray:
  """Concatenates an observation dict's `keys` (the paper's 26 values)."""
  return np.concatenate([np.ravel(observation[k]) for k in keys])


def policy_observation_keys(env) -> tuple[str, ...]:
  """The observation entries a learned policy reads from `env`, in order.

  The task's `policy_observation_keys` (the velocity tasks: the paper's
  `OBSERVATION_KEYS`; the tracking tasks add the target's bearing and
  distance); `OBSERVATION_KEYS` for an environment whose task has none.
  PPO and the Gym adapters flatten these.
  """
  keys = getattr(getattr(env, 'task', None), 'policy_observation_keys', None)
  return tuple(keys) if keys is not None else OBSERVATION_KEYS


# --- Reward terms: small pure functions, as dm_control's rewards.tolerance.

def velocity_reward(target: float, velocity: float, a1: float = A1,
                    a2: float = A2, clipped: bool = True) -> float:
  """r_v: 1 at the target, 0 at v_t +- a1; beyond, 0 if `clipped`, else
  the negative value the printed equation and the authors' code give (an
  odd power of a negative base, 1/a2 = 5)."""
  closeness = 1.0 - abs(target - velocity) / a1
  if clipped:
    return max(0.0, closeness) ** (1.0 / a2)
  return math.copysign(abs(closeness) ** (1.0 / a2), closeness)


def power_reward(p_hat: float, b1: float = B1) -> float:
  """r_P = |1 - P_hat| ** (b1 ** -2): 1 with no power, 0 at full power."""
  return abs(1.0 - p_hat) ** (b1 ** -2)


def snake_reward(target: float, velocity: float, p_hat: float,
                 clipped: bool = True) -> float:
  """The paper's r = r_v * r_P (r_v floored at 0 if `clipped`)."""
  return (velocity_reward(target, velocity, clipped=clipped)
          * power_reward(p_hat))


# --- Robustness variants (`VelocityConfig`'s options) ----------------------

def _draw(variation: float | tuple[float, float], random_state) -> float:
  """A fixed value as it is; a range drawn uniformly."""
  if isinstance(variation, tuple):
    return float(random_state.uniform(variation[0], variation[1]))
  return variation


@dataclasses.dataclass(frozen=True)
class _Nominal:
  """Indices of what the robustness options write, and nominal values."""

  model: object  # the mujoco.MjModel read.
  wheel_geoms: np.ndarray
  bodies: np.ndarray
  body_mass: np.ndarray
  body_inertia: np.ndarray
  wheel_dofs: np.ndarray
  joints: np.ndarray
  joint_qpos: np.ndarray
  jnt_range: np.ndarray
  actuators: np.ndarray
  forcerange: np.ndarray
  root_quat: slice
  meaninertia: float
  meanmass: float
  mean_diag_m: float  # `_mean_inertia` of the nominal model.

  @classmethod
  def read(cls, physics, snake: robot.Snake, root_joint) -> '_Nominal':
    def ids(elements):
      return np.asarray(physics.bind(elements).element_id, dtype=np.intp)

    model = physics.model
    bodies = ids(snake.modules + snake.wheels)
    joints = ids(snake.joints)
    actuators = ids(snake.actuators)
    root_qpos = int(physics.bind(root_joint).qposadr)
    return cls(
        model=model.ptr, wheel_geoms=ids(snake.wheel_geoms), bodies=bodies,
        body_mass=model.body_mass[bodies].copy(),
        body_inertia=model.body_inertia[bodies].copy(),
        wheel_dofs=(np.asarray(physics.bind(snake.wheel_joints).dofadr,
                               dtype=np.intp) if snake.wheel_joints
                    else np.zeros(0, np.intp)),
        joints=joints,
        joint_qpos=np.asarray(physics.bind(snake.joints).qposadr,
                              dtype=np.intp),
        jnt_range=model.jnt_range[joints].copy(), actuators=actuators,
        forcerange=model.actuator_forcerange[actuators].copy(),
        root_quat=slice(root_qpos + 3, root_qpos + 7),
        meaninertia=float(model.stat.meaninertia),
        meanmass=float(model.stat.meanmass),
        mean_diag_m=_mean_inertia(model.ptr))


def _mean_inertia(model) -> float:
  """The mean of diag(M) at qpos0, as the compiler's stat.meaninertia."""
  data = mujoco.MjData(model)
  mujoco.mj_forward(model, data)
  full = np.zeros((model.nv, model.nv))
  mujoco.mj_fullM(model, data, full)
  return float(np.mean(np.diag(full)))


def format_parameters(parameters: Mapping[str, object]) -> str:
  """'name=value, ...' with floats to 6 significant digits."""
  def text(value):
    if isinstance(value, tuple):
      return '(' + ', '.join(f'{v:.6g}' for v in value) + ')'
    return f'{value:.6g}' if isinstance(value, float) else repr(value)
  return ', '.join(f'{k}={text(v)}' for k, v in parameters.items())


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

  `STEPS_ON_CORE` declares that `snake_suite.core` steps this class exactly
  as its hooks do (the vector env's batched mode, the gait engine). A
  subclass inherits the attribute but not the declaration: the core reads
  it from the class's own body, so a subclass that changes a step (a
  reward, an observation, a hook) is stepped by its own hooks until it
  declares it too.
  """

  STEPS_ON_CORE = True
  # What an episode changes in the task, by attribute (each kept as `_name`):
  # the schedule and its position (a resumed copy may be rebuilt for a later
  # first episode, and goes on with its own), the step count, the last
  # step's figures (the task's properties), the target point and the step
  # state of composer's loop, and the robustness draws. `episode_state`
  # saves exactly these and `restore_episode_state` puts them back, so an
  # exact resume (`agents.ppo.workers.env_state`) reads no other attribute.
  # A subclass that keeps more per episode extends the tuple (`TrackTarget`);
  # tests/env_state_test.py checks, for every registered task, that nothing
  # else differs after a restore.
  EPISODE_STATE: tuple[str, ...] = (
      'fixed_target', 'schedule', 'schedule_mode', 'warmup_episodes',
      'warmup_velocity', 'episode', 'target', 'step', 'velocity',
      'head_progress', 'authors_velocity', 'joint_power', 'target_point',
      'stale_centre', 'step_start_time', 'substeps_done',
      'episode_parameters')
  # The config this task takes; a subclass with options of its own sets a
  # subclass of it (its fields are then the subclass's kwargs).
  CONFIG: type[VelocityConfig] = VelocityConfig
  # What a task builds when given no snake or arena: the wheel-less task
  # builds the snake without wheels on an elliptic friction cone.
  _SNAKE_DEFAULTS: Mapping[str, Any] = {}
  _FLOOR_CONE = 'pyramidal'

  def __init__(self, config: VelocityConfig | None = None, *,
               snake: robot.Snake | None = None, arena: Floor | None = None,
               **kwargs):
    """Builds the task.

    Args:
      config: The task's parameters (a `CONFIG`); None takes the defaults.
      snake: The robot; None builds the authors' (with `_SNAKE_DEFAULTS`).
      arena: The floor; None builds a `Floor` at the physics timestep.
      **kwargs: Fields of `CONFIG`, over `config`'s values (e.g.
        `TrackVelocity(target_velocity=0.1)`).

    Raises:
      ValueError: An unknown keyword (listing the valid ones) or an invalid
        value, named.
    """
    self._snake = snake or robot.Snake(**self._SNAKE_DEFAULTS)
    cfg = self._snake.config
    self._config = config = _config_of(self, config, kwargs, cfg)
    self._arena = arena or Floor(timestep=config.physics_timestep,
                                 cone=self._FLOOR_CONE)
    frame = self._arena.attach(self._snake)
    # The authors' root: free in the plane, may pitch and roll, with the
    # armature and frictionloss every joint of their model has.
    root_joint = frame.add('joint', type='free', name='root',
                           armature=cfg.joint_armature,
                           frictionloss=cfg.joint_frictionloss)
    # What the per-step code reads, as plain attributes; the schedule's are
    # in `EPISODE_STATE` with the episode count, so that a resumed copy goes
    # on with its own.
    self._fixed_target = config.target_velocity
    self._schedule = config.schedule
    self._schedule_mode = config.schedule_mode
    self._warmup_episodes = config.warmup_episodes
    self._warmup_velocity = config.warmup_velocity
    self._episode_steps = config.episode_steps
    self._phi_dot_max = config.phi_dot_max
    self._power_scale_w = config.power_scale_w
    self._reward_velocity = config.reward_velocity
    self._reward_clipped = config.velocity_reward_shape == 'clipped'
    self._episode = 0
    if self._warmup_episodes:
      self._target = self._warmup_velocity
    else:
      self._target = (self._schedule[0] if self._fixed_target is None
                      else self._fixed_target)
    self.set_timesteps(control_timestep=config.control_timestep,
                       physics_timestep=config.physics_timestep)
    self._arena.mjcf_model.option.timestep = config.physics_timestep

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
    self._root_joint = root_joint
    # Damage that starts mid-episode, by step; before_step applies it.
    self._damage_steps = frozenset(d.from_step for d in config.damaged_joints
                                   if d.from_step > 0)
    self._episode_parameters: dict[str, object] = {}
    self._nominal: _Nominal | None = None
    self._reset_step_state()

  # --- Properties researchers read ----------------------------------------

  @property
  def config(self) -> VelocityConfig:
    """The task's parameters as resolved (the snake's defaults filled in)."""
    return self._config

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
    """The head's approach to the authors' target in the last step, m/s,
    from fresh positions ('head_progress')."""
    return self._head_progress

  @property
  def last_authors_velocity(self) -> float:
    """The last step's velocity as the authors' code read it ('authors':
    the end position one substep stale; module docstring), m/s."""
    return self._authors_velocity

  @property
  def reward_velocity(self) -> str:
    """The velocity reading the reward uses (`VELOCITY_READINGS`)."""
    return self._reward_velocity

  @property
  def velocity_reward_shape(self) -> str:
    """The shape of r_v (`VELOCITY_REWARD_SHAPES`)."""
    return 'clipped' if self._reward_clipped else 'authors'

  def last_reading(self, name: str) -> float:
    """The last step's velocity in reading `name`, m/s."""
    check_reading(name, 'reading')
    return {'com_progress': self._velocity,
            'head_progress': self._head_progress,
            'authors': self._authors_velocity}[name]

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
  def policy_observation_keys(self) -> tuple[str, ...]:
    """What a learned policy reads: the paper's 26 values. (`heading_error`
    is the gait equation's steering input, not the policy's.)"""
    return OBSERVATION_KEYS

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
    self._authors_velocity = 0.0
    self._stale_centre = np.zeros(2)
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

  def episode_state(self) -> dict[str, Any]:
    """`EPISODE_STATE` by name, taken between steps: numbers, strings,
    tuples, a dict (the robustness draws) and copied arrays."""
    state = {}
    for name in self.EPISODE_STATE:
      value = getattr(self, '_' + name)
      if isinstance(value, np.ndarray):
        value = value.copy()
      elif isinstance(value, dict):
        value = dict(value)
      state[name] = value
    return state

  def restore_episode_state(self, state: Mapping[str, Any]) -> None:
    """Puts back what `episode_state` took (from a task of the same spec).

    Raises:
      ValueError: `state` lacks a name of `EPISODE_STATE` or has one it
        does not know, named.
    """
    missing = sorted(set(self.EPISODE_STATE) - set(state))
    unknown = sorted(set(state) - set(self.EPISODE_STATE))
    if missing or unknown:
      raise ValueError(f'{type(self).__name__} episode state: missing '
                       f'{missing}, unknown {unknown}.')
    for name in self.EPISODE_STATE:
      current = getattr(self, '_' + name)
      value = _restored(state[name])
      if isinstance(current, np.ndarray):
        value = np.array(value, current.dtype)
      setattr(self, '_' + name, value)

  # --- Robustness variants --------------------------------------------------

  @property
  def episode_parameters(self) -> dict[str, object]:
    """The robustness options' values in the current episode.

    One entry per option given (fixed or drawn): 'floor_friction',
    'mass_scale', 'wheel_hinge_damping' (floats), 'initial_joint_angles'
    (a tuple, rad, head joint first) and 'initial_heading' (rad). Empty
    without options, and before the first episode. Evaluation tables and
    the divergence error report them.
    """
    return dict(self._episode_parameters)

  @property
  def damaged_joints(self) -> tuple[JointDamage, ...]:
    """The joint failures of every episode, in the order given."""
    return self._config.damaged_joints

  @property
  def robustness_options(self) -> dict[str, object]:
    """The robustness options given (not None / empty), as checked."""
    return self._config.robustness_options

  def _has_robustness_options(self) -> bool:
    return bool(self.robustness_options)

  def _nominal_of(self, physics) -> '_Nominal':
    """The model's nominal values of what the options change.

    Read once per compiled model, before any option wrote into it, so
    that each episode starts from the nominal model.
    """
    if self._nominal is None or self._nominal.model is not physics.model.ptr:
      self._nominal = _Nominal.read(physics, self._snake, self._root_joint)
    return self._nominal

  def _initialize_variants(self, physics, random_state) -> None:
    """Sets the episode's physics and initial state from the options.

    Draws in a fixed order (that of `VelocityConfig`'s fields) with the
    environment's random state; only ranges and the initial-state options
    draw. Every value is written from the nominal model's, so episodes
    never compound.
    """
    nominal = self._nominal_of(physics)
    model, data = physics.model, physics.data
    config = self._config
    parameters: dict[str, object] = {}
    if config.floor_friction is not None:
      mu = _draw(config.floor_friction, random_state)
      model.geom_friction[nominal.wheel_geoms, 0] = mu
      parameters['floor_friction'] = mu
    if config.mass_scale is not None:
      scale = _draw(config.mass_scale, random_state)
      model.body_mass[nominal.bodies] = nominal.body_mass * scale
      model.body_inertia[nominal.bodies] = nominal.body_inertia * scale
      # Subtree masses, inverse weights and mean inertia follow the masses;
      # mj_setConst works on the reset state (qpos0), which the lines
      # below then set as every episode does.
      mujoco.mj_setConst(model.ptr, data.ptr)
      # The compiler's statistics of the masses, which mj_setConst leaves:
      # meaninertia (the mean of diag(M) at qpos0) scales the solver's
      # tolerance, meanmass is linear in the masses.
      model.stat.meaninertia = nominal.meaninertia * (
          _mean_inertia(model.ptr) / nominal.mean_diag_m)
      model.stat.meanmass = nominal.meanmass * scale
      physics.bind(self._snake.joints).qpos = 0.0
      if self._snake.wheel_joints:  # none on the wheel-less snake.
        physics.bind(self._snake.wheel_joints).qpos = 0.0
      parameters['mass_scale'] = scale
    if config.wheel_hinge_damping is not None:
      damping = _draw(config.wheel_hinge_damping, random_state)
      model.dof_damping[nominal.wheel_dofs] = damping
      parameters['wheel_hinge_damping'] = damping
    if config.initial_joint_noise is not None:
      noise = config.initial_joint_noise
      if isinstance(noise, tuple):
        angles = random_state.uniform(noise[0], noise[1], self._n_joints)
      else:
        limit = self._snake.config.joint_range
        angles = np.clip(random_state.normal(0.0, noise, self._n_joints),
                         -limit, limit)
      data.qpos[nominal.joint_qpos] = angles
      parameters['initial_joint_angles'] = tuple(float(a) for a in angles)
    if config.initial_heading is not None:
      yaw = _draw(config.initial_heading, random_state)
      data.qpos[nominal.root_quat] = (math.cos(yaw / 2), 0.0, 0.0,
                                      math.sin(yaw / 2))
      parameters['initial_heading'] = yaw
    if config.damaged_joints:
      model.jnt_range[nominal.joints] = nominal.jnt_range
      model.actuator_forcerange[nominal.actuators] = nominal.forcerange
      self.apply_damage(physics, 0)
    self._episode_parameters = parameters

  @property
  def damage_steps(self) -> frozenset[int]:
    """The control steps > 0 at which some damage sets in."""
    return self._damage_steps

  def apply_damage(self, physics, step: int) -> None:
    """Sets in the damage that starts at control step `step` (before its
    physics runs: `before_step` and the core call it)."""
    nominal = self._nominal_of(physics)
    model, data = physics.model, physics.data
    for damage in self._config.damaged_joints:
      if damage.from_step != step:
        continue
      i = damage.joint - 1
      joint, actuator = nominal.joints[i], nominal.actuators[i]
      if damage.mode == 'locked':
        angle = float(data.qpos[nominal.joint_qpos[i]])
        model.jnt_range[joint] = (angle, angle)
        model.actuator_forcerange[actuator] = (0.0, 0.0)
      else:
        model.jnt_range[joint] = nominal.jnt_range[i]
        model.actuator_forcerange[actuator] = (
            damage.fraction * nominal.forcerange[i])

  def initialize_episode(self, physics, random_state):
    """Straight snake at rest at the origin, heading +x; picks v_t.

    The first `warmup_episodes` episodes take `warmup_velocity`; then a
    fixed `target_velocity` holds (a `set_target_velocity` carries over
    into the next episodes), or the schedule picks one per episode, in
    'cycle' mode from its first value on. Then the robustness options
    draw their values (see `VelocityConfig`) and damage from step 0 sets in.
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
    if self._snake.wheel_joints:  # none on the wheel-less snake.
      physics.bind(self._snake.wheel_joints).qpos = 0.0
    if self._has_robustness_options():
      self._initialize_variants(physics, random_state)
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
    """Validates and applies the action; notes where the step starts.

    Damage that starts at this step (`damaged_joints`' from_step) sets in
    here, before the physics runs, so composer's substep loop and the core
    (`snake_suite.core`) see the same model.
    """
    del random_state
    action = _as_real_action(action, self._n_joints)
    data = physics.data
    self._start_com = data.sensordata[self._com_adr].copy()
    site_xpos = data.site_xpos
    self._start_centre = site_xpos[self._centre_id, :2].copy()
    # With one substep the authors' end reading is the start (see
    # `step_substeps`); with more, the substeps overwrite it.
    self._stale_centre = self._start_centre.copy()
    self._heading = kinematics.heading(site_xpos[self._head_id],
                                       site_xpos[self._tail_id])
    self._place_target(data)
    self._step_start_time = data.time
    self._substeps_done = 0
    if self._damage_steps and self._step in self._damage_steps:
      self.apply_damage(physics, self._step)
    self._snake.apply_action(
        physics, self._snake.config.action_to_ctrl(action), None)

  def after_substep(self, physics, random_state):
    """Takes one substep's joint power, for composer's own substep loop.

    The core (`snake_suite.core`, `step_substeps`) does the same for all
    substeps of a step at once; this hook is what composer's stock `step`
    (taken for a task off the core) calls, so that both ways give the same
    power.
    """
    del random_state
    data = physics.data
    if self._substeps_done == len(self._dof_power):  # n_sub_steps override.
      self._dof_power = np.concatenate(
          [self._dof_power, np.zeros_like(self._dof_power[:1])])
    np.multiply(data.qfrc_actuator, data.qvel,
                out=self._dof_power[self._substeps_done])
    self._substeps_done += 1
    # Positions are current after each of composer's substeps: after the
    # last but one they are what the authors' code reads at the step's end.
    if self._substeps_done == self.physics_steps_per_control_step - 1:
      self._stale_centre = data.site_xpos[self._centre_id, :2].copy()

  def _instability_time(self, time: float, integrations: int,
                        dt: float) -> float:
    """`instability_time` of this step (it started at `_step_start_time`)."""
    return instability_time(self._step_start_time, time, integrations, dt)

  # --- What a task adds to the velocity task's step on the core ------------
  #
  # `snake_suite.core` runs the velocity task's step for every copy as
  # arrays; a subclass that declares STEPS_ON_CORE and adds to the step (the
  # tracking tasks' moving target) overrides these, which the core calls
  # copy by copy, at the points where composer would run the task's hooks.

  @property
  def core_observation_keys(self) -> tuple[str, ...]:
    """Observation keys beyond `OBSERVATION_KEYS` + heading_error that
    `core_observation` fills."""
    return ()

  def core_begin_step(self, physics) -> None:
    """After the action and damage are applied, before the physics: what
    `before_step` adds to the velocity task's (nothing here)."""

  def core_end_step(self, physics) -> float | None:
    """After the physics and the velocity figures: what `after_step` adds,
    and the step's reward if it is the task's own (None: the velocity
    task's, which the core computes for all copies at once)."""
    del physics
    return None

  def core_observation(self, physics) -> Mapping[str, np.ndarray]:
    """Observation entries the task computes itself (its
    `core_observation_keys`, and any of the velocity task's it replaces)."""
    del physics
    return {}

  def record_step(self, step_count: int, velocity: float,
                  head_progress: float, authors_velocity: float,
                  joint_power: np.ndarray, target_point: np.ndarray) -> None:
    """Takes the figures of a step that `snake_suite.core` ran for this
    task's environment, so that the properties (`step_count`,
    `last_velocity`, `last_power`, ...) read as after the task's own step.

    The vector env calls it when its copies' tasks are read.
    """
    self._step = int(step_count)
    self._velocity = float(velocity)
    self._head_progress = float(head_progress)
    self._authors_velocity = float(authors_velocity)
    self._joint_power = np.array(joint_power, np.float64)
    self._target_point = np.array(target_point, np.float64)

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
    self._authors_velocity = float(kinematics.head_progress(
        self._start_centre, self._stale_centre, self._target_point, dt))
    if self._substeps_done:
      self._joint_power = substep_mean_power(
          self._dof_power[:self._substeps_done, self._dof])
    else:
      self._joint_power = np.full(self._n_joints, np.nan)
    self._step += 1

  def get_reward(self, physics):
    del physics
    return snake_reward(self._target, self.reward_velocity_value,
                        float(self.reward_power(self.last_power)),
                        self._reward_clipped)

  @property
  def reward_velocity_value(self) -> float:
    """The last step's velocity in the reward's reading (m/s): a plain
    branch, as the batched step reads it for every copy at every step."""
    if self._reward_velocity == 'authors':
      return self._authors_velocity
    if self._reward_velocity == 'head_progress':
      return self._head_progress
    return self._velocity

  def should_terminate_episode(self, physics):
    del physics
    return self._step >= self._episode_steps

  def get_discount(self, physics):
    del physics
    return 1.0  # The episode only ends by time limit: never a failure.


def _restored(value):
  """A saved episode-state value as the task keeps it: a checkpoint's
  round trip turns numpy scalars into 0-d arrays and may turn tuples into
  lists."""
  if isinstance(value, np.ndarray):
    return value[()] if value.ndim == 0 else value.copy()
  if isinstance(value, (list, tuple)):
    return tuple(_restored(v) for v in value)
  if isinstance(value, dict):
    return {k: _restored(v) for k, v in value.items()}
  return value


def step_substeps(model, data, signed_power: np.ndarray,
                  stale_site: int | None = None,
                  stale_xy: np.ndarray | None = None) -> None:
  """One control step of `len(signed_power)` physics substeps, in place.

  dm_control's order is mj_step2 then mj_step1 per substep (positions are
  current after the step); it runs here as step2, mj_step x (n - 1), step1,
  the same calls in the same order (mj_step is step1 + step2) with fewer
  round trips through Python and the GIL. After each substep's integration
  signed_power[i] = qfrc_actuator * qvel over all dofs. The task and
  `snake_suite.core` (the vector env, the gait engine) both step with it.

  With `stale_site`, `stale_xy` receives that site's (x, y) as it stands
  before the final mj_step1: the positions of the state after n - 1
  integrations, which is what `geom_xpos` holds after n `mj_step` calls in
  the authors' code (module docstring, reading 'authors'). Reading it costs
  nothing: those positions are computed anyway.
  """
  qfrc_actuator, qvel = data.qfrc_actuator, data.qvel
  mujoco.mj_step2(model, data)
  np.multiply(qfrc_actuator, qvel, out=signed_power[0])
  for i in range(1, len(signed_power)):
    mujoco.mj_step(model, data)
    np.multiply(qfrc_actuator, qvel, out=signed_power[i])
  if stale_site is not None:
    stale_xy[:] = data.site_xpos[stale_site, :2]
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


def instability_time(start: float, time: float, integrations: int,
                     dt: float) -> float:
  """The simulated time at which MuJoCo flagged an unstable state, s.

  MuJoCo's checks (mj_checkPos, mj_checkVel in mj_step1; mj_checkAcc in
  mj_step2) run before the call integrates; on a bad value they log that
  time and reset the state (mj_resetData: time 0); the call then
  completes, integrating from the reset state. So `data.time` after the
  step counts only the integrations after the reset, and the flagged time
  is the step's start plus the integrations before it.

  Args:
    start: `data.time` when the step began.
    time: `data.time` after the step (or the failing substep).
    integrations: Integrations the calls of the step would have made
      (mj_step2 and mj_step each integrate once, mj_step1 not): n for
      `step_substeps`, completed substeps + 1 for composer's loop, which
      stops after the substep that failed.
    dt: The physics timestep, s.

  Returns:
    The flagged time, or `time` if the state was not reset (MuJoCo's
    autoreset disabled), when only "by `time`" is known.
  """
  if abs(time - (start + integrations * dt)) <= 0.5 * dt:
    return time
  return start + (integrations - round(time / dt)) * dt


def warning_names(raised: np.ndarray) -> str:
  """The names of the MuJoCo warnings flagged in `raised` (by index)."""
  names = [mujoco.mjtWarning(int(w)).name for w in np.flatnonzero(raised)]
  return ', '.join(names) or 'a reset of the state'


_COMPOSER_ARGUMENTS = inspect.signature(composer.Environment.__init__)


class SnakeEnvironment(composer.Environment):
  """composer.Environment whose step runs on the suite's core, with a clear
  error.

  It takes every argument composer.Environment takes, with the same
  meaning; composer builds the model and starts each episode (`reset`).
  Which step runs is decided at each reset:
    * the core at N = 1 (`steps_on_core`): the velocity and tracking tasks
      with their default observation, stepped by `snake_suite.core`, the
      vector env's array-first step for one copy;
    * otherwise composer's own `step`, hook by hook and substep by substep
      (a task with hooks of its own, a noisy observable, an extra hook,
      RK4: `core_unsupported` names why, and the first such reset logs it).
  Both give composer's trajectory bit for bit (tests/contracts_test.py).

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
    self._n_sub_steps_override = arguments.arguments['n_sub_steps']
    self._extra_hook_names: set[str] = set()
    self._raise_on_physics_error = bool(
        arguments.arguments['raise_exception_on_physics_error'])
    # The time limit is applied in `_at_time_limit`, in both loops.
    arguments.arguments['time_limit'] = float('inf')
    # The core at N = 1 (`snake_suite.core`), for the episodes it steps:
    # None where it cannot (`steps_on_core`); its state between steps.
    self._core = None
    self._core_state = None
    self._core_reason = 'no episode has started'
    self._told_off_core = False
    # Whether the next `step` resets (composer keeps its own such flag
    # privately; this class reads none of composer's state).
    self._episode_over = True
    super().__init__(*arguments.args[1:], **arguments.kwargs)

  @property
  def time_limit(self) -> float:
    """The episode's time limit in s (inf for none)."""
    return self._time_limit_s

  @property
  def steps_on_core(self) -> bool:
    """Whether this episode steps on `snake_suite.core` at N = 1 (the
    velocity tasks with their default observation; decided at each reset,
    `core_unsupported` says why not)."""
    return self._core_state is not None

  @property
  def state(self):
    """The core's `State` after the last step or reset (N = 1), None off
    the core: the step's figures in `state.metrics` (velocity, the authors'
    reading, joint power, ...), as arrays of one row, beside what the task's
    properties report."""
    return self._core_state

  @property
  def core_unsupported(self) -> str | None:
    """Why this episode does not step on the core (`core.unsupported`);
    None where it does."""
    return None if self.steps_on_core else self._core_reason

  @property
  def n_sub_steps(self) -> int | None:
    """The n_sub_steps argument: None unless it overrides the task's."""
    return self._n_sub_steps_override

  @property
  def extra_hook_names(self) -> frozenset[str]:
    """The hooks given to `add_extra_hook` (`snake_suite.core` steps no
    environment that has any)."""
    return frozenset(self._extra_hook_names)

  def add_extra_hook(self, hook_name, hook_callable):
    super().add_extra_hook(hook_name, hook_callable)
    self._extra_hook_names.add(hook_name)

  def reset(self):
    timestep = super().reset()
    self._start_core_episode()
    return timestep

  def _start_core_episode(self) -> None:
    """Puts the episode on the core at N = 1 where the core steps it."""
    # Imported here: `snake_suite.core` is built on this module.
    from snake_suite import core  # pylint: disable=import-outside-toplevel
    self._episode_over = False
    self._core_reason = core.unsupported(self)
    if self._core_reason is not None:
      self._core = self._core_state = None
      if not self._told_off_core:
        self._told_off_core = True
        logging.warning('%s steps in composer\'s own loop, not on the core: '
                     '%s (the same numbers, more Python per step).',
                     type(self.task).__name__, self._core_reason)
      return
    if self._core is None:
      self._core = core.Core.over([self])
    self._core_state = self._core.observe()
    self._core_keys = tuple(self.observation_spec())

  def episode_state(self) -> dict[str, Any]:
    """What the next `step` reads besides the physics, the random state and
    the task's `episode_state`: whether the episode is over (the next step
    then resets)."""
    return {'episode_over': bool(self._episode_over)}

  def restore_episode_state(self, state: Mapping[str, Any]) -> None:
    """Puts back `episode_state`, after the physics and the task have been
    put back (a checkpoint's restore); the core's state is read afresh from
    them, so `state` and the next step start where they stand.

    Raises:
      ValueError: `state` is not `episode_state`'s (its keys named).
    """
    if set(state) != {'episode_over'}:
      raise ValueError(f'an environment episode state holds episode_over '
                       f'only, got {sorted(state)}.')
    self._episode_over = bool(state['episode_over'])
    if self._core_state is not None:
      self._core_state = self._core.observe()

  def _at_time_limit(self) -> bool:
    """Whether the physics time has reached `time_limit`.

    The time advances in whole physics timesteps, up to float rounding;
    within half a timestep of the limit is at it.
    """
    physics = self.physics
    return physics.time() >= self._time_limit_s - 0.5 * physics.timestep()

  def step(self, action):
    """Updates the environment using the action and returns a `TimeStep`.

    The first step, and the step after one that ended the episode (LAST,
    or a diverged simulation), resets and returns FIRST, as composer's.
    """
    if self._episode_over:
      return self.reset()
    if self._core_state is not None:
      return self._core_step(action)
    return self._composer_step(action)

  def _core_step(self, action) -> dm_env.TimeStep:
    """One step on the core at N = 1: the vector env's step, one copy.

    It starts where the physics and the task stand (`Core.resync`), so a
    pose set by hand between steps counts as in composer's loop; the task's
    figures are set from the step's metrics (`TrackVelocity.record_step`).
    """
    task = self.task
    action = _as_real_action(action, task._n_joints)  # pylint: disable=protected-access
    state = self._core.step(self._core.resync(self._core_state),
                            action[None])
    self._core_state = state
    metrics = state.metrics
    task.record_step(state.step[0], metrics['velocity'][0],
                     metrics['head_progress'][0],
                     metrics['authors_velocity'][0],
                     metrics['joint_power'][0], metrics['target_point'][0])
    error = state.errors[0]
    if error is not None:
      self._episode_over = True
      if self._raise_on_physics_error:
        raise _diverged_error(str(error), task) from error
      logging.warning('%s; the episode ends.', error)
    observation = collections.OrderedDict(
        (key, state.observation[key][0].copy()) for key in self._core_keys)
    if state.last[0]:
      self._episode_over = True
    return dm_env.TimeStep(
        dm_env.StepType.LAST if state.last[0] else dm_env.StepType.MID,
        float(state.reward[0]), float(state.discount[0]), observation)

  def _composer_step(self, action) -> dm_env.TimeStep:
    """composer's stock `step`, with this class's error and time limit."""
    try:
      timestep = super().step(action)
    except control.PhysicsError as e:
      self._episode_over = True
      detail = str(e)
      task, physics = self.task, self.physics
      if isinstance(task, TrackVelocity):
        # composer stopped after the failing substep, which the task's
        # after_substep did not count.
        when = task._instability_time(physics.data.time,
                                      task._substeps_done + 1,
                                      physics.timestep())
        detail += f' at t = {when:.4f} s'
      raise _diverged_error(detail, task) from e
    if timestep.last():
      self._episode_over = True
    elif self._at_time_limit():
      self._episode_over = True
      return timestep._replace(step_type=dm_env.StepType.LAST)
    return timestep


class SimulationDivergedError(control.PhysicsError):
  """MuJoCo reported an unstable state (NaN or huge accelerations).

  A `control.PhysicsError` (a RuntimeError), so code written for composer's
  error catches it.
  """


def _diverged_error(detail: str, task=None) -> SimulationDivergedError:
  """The error of a diverged step; it names the episode's robustness
  parameters (`TrackVelocity.episode_parameters`) when it has any, so that
  a failing draw can be reproduced."""
  parameters = getattr(task, 'episode_parameters', None)
  drawn = (f' in an episode with {format_parameters(parameters)}'
           if parameters else '')
  return SimulationDivergedError(
      f'The simulation diverged ({detail}){drawn}; the episode is over, call '
      'reset(). Usual causes: a physics_timestep too large for the contact '
      'stiffness, or extreme snake parameters.')


def _config_of(task: TrackVelocity, config: VelocityConfig | None,
               kwargs: Mapping[str, Any],
               snake_config: robot.SnakeConfig) -> VelocityConfig:
  """`task`'s config: `config` (or the defaults) with `kwargs` over it,
  checked once, on `snake_config`.

  Raises:
    ValueError: A key that is not a field, listing the fields (and the
      entities the constructor takes), or an invalid value.
  """
  config_class = task.CONFIG
  unknown = set(kwargs) - config_class.names()
  if unknown:
    raise ValueError(f'Unknown task_kwargs {sorted(unknown)} of '
                     f'{type(task).__name__}; valid: '
                     f'{sorted(config_class.names() | ENTITY_KWARGS)}; '
                     'snake constants build its snake (robot.Snake).')
  if config is None:
    return config_class(**kwargs, snake_config=snake_config)
  if not isinstance(config, config_class):
    raise ValueError(f'{type(task).__name__} takes a {config_class.__name__}, '
                     f'got {config!r}.')
  return dataclasses.replace(config, **kwargs, snake_config=snake_config)


def task_kwargs_of(task_class: type[TrackVelocity]) -> frozenset[str]:
  """The task_kwargs a factory building `task_class` accepts: its config's
  fields, the snake constants that `make_environment` turns into its
  `snake`, and the `snake` and `arena` themselves."""
  return task_class.CONFIG.names() | SNAKE_KWARGS | ENTITY_KWARGS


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
  task_kwargs against its own task's config and takes a preset and snake
  constants on top of them.

  Args:
    task_class: `TrackVelocity` or a subclass.
    random: Seed or `numpy.random.RandomState` of the environment.
    environment_kwargs: Arguments of `composer.Environment`.
    task_kwargs: Fields of the task's config, a snake `preset` and snake
      constants (see `SnakeConfig`), or the `snake` and `arena`.

  Raises:
    ValueError: An unknown key, or an invalid value, named.
  """
  task_kwargs = dict(task_kwargs or {})
  check_task_kwargs(task_class, task_kwargs)
  environment_kwargs = dict(environment_kwargs or {})
  environment_kwargs.setdefault('strip_singleton_obs_buffer_dim', True)
  task = task_class(**_split_snake_kwargs(task_class, task_kwargs))
  return SnakeEnvironment(task, random_state=random, **environment_kwargs)


def _split_snake_kwargs(task_class, task_kwargs: dict) -> dict:
  """Lets task_kwargs carry a preset and snake constants on top of it,
  e.g. {'preset': 'light', 'wheel_damping': 0.002}, which build its snake
  (over the task's `_SNAKE_DEFAULTS`)."""
  snake_kwargs = {k: v for k, v in task_kwargs.items() if k in SNAKE_KWARGS}
  rest = {k: v for k, v in task_kwargs.items() if k not in SNAKE_KWARGS}
  if snake_kwargs:
    if 'snake' in rest:
      raise ValueError('Pass either a snake or snake constants '
                       f'{sorted(snake_kwargs)}, not both.')
    rest['snake'] = robot.Snake(**{**task_class._SNAKE_DEFAULTS,
                                   **snake_kwargs})
  return rest


def add_task(tasks: containers.TaggedTasks, name: str,
             task_class: type[TrackVelocity], about: str, *tags: str,
             defaults: Mapping[str, Any] | None = None,
             fixed: Mapping[str, Any] | None = None):
  """Registers a task of `task_class` in `tasks`: every snake task's path.

  The factory builds its environment with `make_environment` and declares
  its `valid_task_kwargs` (`task_kwargs_of`, less `fixed`), so `suite.load`
  and `TaskSpec` name an unknown key before any model is built.

  Args:
    tasks: The domain's `TaggedTasks` (`SUITE` for the package's tasks;
      a user's own, then `suite.register_domain`).
    name: The task's name, and its factory's.
    task_class: `TrackVelocity` or a subclass.
    about: The factory's docstring; its first line is the task table's.
    *tags: Tags of the task (e.g. 'benchmarking').
    defaults: task_kwargs the task sets unless they are given.
    fixed: task_kwargs the task always sets (and takes from no one).

  Returns:
    The factory.
  """
  defaults, fixed = dict(defaults or {}), dict(fixed or {})

  def factory(random=None, environment_kwargs=None, **task_kwargs):
    if fixed.keys() & task_kwargs.keys():
      given = ', '.join(f'{k}={v!r}' for k, v in fixed.items())
      raise ValueError(f'{name} fixes {given}; build {task_class.__name__}'
                       f'({", ".join(fixed)}=...) for another.')
    return make_environment(task_class, random, environment_kwargs,
                            {**defaults, **task_kwargs, **fixed})

  factory.__name__ = factory.__qualname__ = name
  factory.__module__ = task_class.__module__
  factory.__doc__ = about
  factory.valid_task_kwargs = task_kwargs_of(task_class) - fixed.keys()
  return tasks.add(*tags)(factory)


track_velocity = add_task(
    SUITE, 'track_velocity', TrackVelocity,
    "The paper's task: track v_t (schedule 0.05-0.25 m/s) efficiently.",
    'benchmarking')
track_velocity_torque = add_task(
    SUITE, 'track_velocity_torque', TrackVelocity,
    'The same task driven by torque motors instead of servos.',
    'benchmarking', defaults={'actuator': 'torque'})
