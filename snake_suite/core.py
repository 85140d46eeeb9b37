"""One control step of N snakes, array-first: the suite's batched step.

    from snake_suite import core
    stepper = core.Core.over(envs)       # one copy per environment
    state = stepper.reset()
    state = stepper.step(state, actions)  # actions (N, n_joints)
    state.metrics['velocity']            # (N,) m/s, and so on

A `Core` owns N `mujoco.MjData` of a velocity task's compiled model and
steps them together, in the spirit of MuJoCo Playground's environments:
`step(state, actions) -> State`, every per-step quantity a numpy array
over a leading N axis (action to ctrl, heading, target point, the physics
substeps, the three velocity readings, joint power, reward, observation,
termination), the step's figures in `State.metrics` rather than in task
properties. Composer builds the model (`models/robot.py`, the task) and,
for copies made `over` environments, starts their episodes (`env.reset`:
the schedule, the robustness draws); it does not run the step loop, and
no composer state is read or written here.

The step is `TrackVelocity`'s, call for call in MuJoCo's order, so its
numbers equal `env.step`'s bit for bit (tests/vector_test.py checks every
observation, reward and figure against single environments):

  1. ctrl = `SnakeConfig.action_to_ctrl(actions)` for all copies; the
     heading (tail tip to head tip) and the authors' target point (2 m
     ahead of the head root) from the positions the last step left, held
     in the `State`; damage that starts at this step set in;
  2. the physics: per copy `snake.step_substeps` (plain `mj_step` calls,
     which release the GIL) with its joint power, in the caller's thread
     pool (`run`), a diverged copy flagged when MuJoCo warned or reset it;
  3. per copy a few array reads; then, batched, the velocities, joint
     power, observation, heading error, reward and termination.

Which tasks it steps is declared, not guessed: `unsupported(env)` names
what stops a copy (a task class that does not declare
`TrackVelocity.STEPS_ON_CORE` itself, a hook set on the instance, an
entity or extra hook, an observable that is not read raw, an n_sub_steps
override, RK4); `Core.over` refuses such copies with that reason.

A task that adds to the velocity task's step declares where
(`TrackVelocity.core_begin_step`, `core_end_step`, `core_observation`,
`core_observation_keys`): the tracking tasks move their target before the
physics and take their distance, reward and observation after it. The
core calls these copy by copy, where composer would run the task's hooks,
so such a task steps here bit for bit as in composer's loop
(tests/tracking_test.py).
"""

from __future__ import annotations

import dataclasses
from typing import Callable, Sequence

import mujoco
import numpy as np
from dm_control import composer
from dm_control.rl import control

from snake_suite.physics import kinematics
from snake_suite.tasks import snake

__all__ = ['OBSERVATION_KEYS', 'METRICS', 'State', 'Layout', 'is_raw',
           'unsupported', 'Core']

# The observation the core computes: the paper's 26 values and the gait's
# steering input, as `TrackVelocity` observes them (singleton buffers
# stripped).
OBSERVATION_KEYS = snake.OBSERVATION_KEYS + ('heading_error',)
# What `State.metrics` holds after a step, by key: (N,) unless noted.
METRICS = ('target_velocity', 'velocity', 'head_progress',
           'authors_velocity', 'joint_power', 'power', 'target_point',
           'instability')
# The task methods the core stands in for; set on an instance, one takes
# the copy off the core.
_TASK_HOOKS = ('before_step', 'after_step', 'before_substep', 'after_substep',
               'get_reward', 'get_discount', 'should_terminate_episode',
               'reward_power', 'core_begin_step',
               'core_end_step', 'core_observation')
_ENTITY_HOOKS = ('before_step', 'after_step', 'before_substep',
                 'after_substep')
_STATE_SPEC = mujoco.mjtState.mjSTATE_FULLPHYSICS
# Sites read per copy, in this order.
_HEAD, _TAIL, _CENTRE, _CAMERA = range(4)


@dataclasses.dataclass(frozen=True)
class State:
  """The N copies between two steps; leading axis N everywhere.

  Attributes:
    step: (N,) int64, control steps taken in each copy's episode.
    observation: `OBSERVATION_KEYS` -> (N, size) arrays: what the next
      action acts on.
    reward: (N,) float64, of the step that led here (0 after a reset).
    discount: (N,) float64 (1; 0 for a diverged copy).
    last: (N,) bool, the step ended the copy's episode (time limit or
      divergence).
    diverged: (N,) bool, MuJoCo flagged the copy's state in the step.
    errors: Per copy, the `control.PhysicsError` of a diverged step, else
      None.
    metrics: The step's figures (`METRICS`): target_velocity, velocity (the
      centre of mass's progress along the heading, 'com_progress'),
      head_progress, authors_velocity (the authors' stale reading, see
      `snake_suite.tasks.snake`), all m/s; joint_power (N, n_joints) and
      power (N,) W, substep means; target_point (N, 2) m; instability (N,)
      bool, a warning of `snake.INSTABILITY_WARNINGS` raised. NaN figures
      where nothing was stepped (at a reset).
    positions: Where each copy's next step starts: 'com' (N, 3), 'sites'
      (N, 4, 3) (head tip, tail tip, head centre, camera), 'root' (N, 2).
      The physics between steps must not be moved by hand; a caller that
      does so takes a fresh state with `Core.observe`.
  """

  step: np.ndarray
  observation: dict
  reward: np.ndarray
  discount: np.ndarray
  last: np.ndarray
  diverged: np.ndarray
  errors: tuple
  metrics: dict
  positions: dict


@dataclasses.dataclass(frozen=True)
class Layout:
  """The raw MuJoCo indices the step reads, of one compiled snake model."""

  com: slice  # sensordata of the snake's subtree centre of mass.
  velocimeter: int  # sensordata of the head velocimeter's axial reading.
  sites: np.ndarray  # head tip, tail tip, head centre, camera.
  root: int  # the head module's body.
  qpos: np.ndarray  # the joints' qpos addresses.
  dof: np.ndarray  # the joints' dof addresses.
  actuators: np.ndarray  # the joints' actuators, in joint order.

  @classmethod
  def of(cls, physics, robot) -> 'Layout':
    """Reads the indices of `robot` (a `Snake`) in `physics` (dm_control's,
    compiled from the task's MJCF)."""
    com = physics.bind(robot.mjcf_model.sensor.subtreecom[0])
    velocimeter = physics.bind(robot.mjcf_model.sensor.velocimeter[0])
    joints = physics.bind(robot.joints)
    return cls(
        com=slice(int(com.adr), int(com.adr) + 3),
        velocimeter=int(velocimeter.adr),
        sites=np.array([physics.bind(s).element_id for s in (
            robot.head_site, robot.tail_site, robot.head_centre_site,
            robot.camera_site)], np.intp),
        root=int(physics.bind(robot.root_body).element_id),
        qpos=np.asarray(joints.qposadr, np.intp),
        dof=np.asarray(joints.dofadr, np.intp),
        actuators=np.asarray(physics.bind(robot.actuators).element_id,
                             np.intp))


def is_raw(obs) -> bool:
  """Whether an observable is read as is: no noise, delay, aggregation,
  buffering or update interval."""
  return (obs.corruptor is None and obs.aggregator is None
          and not obs.delay and obs.update_interval in (None, 1)
          and obs.buffer_size in (None, 1))


def unsupported(env) -> str | None:
  """Why the core cannot step `env`'s task as `env.step` does; None if it
  can.

  The rule, checked at `Core.over` and at every reset (the physics may be
  recompiled): `env` is a `SnakeEnvironment` without an n_sub_steps
  override, extra hooks or RK4; its task's class declares
  `STEPS_ON_CORE = True` in its own body (a subclass inherits the
  attribute but not the declaration, since it may change what a step
  does), no hook of the step is set on the task instance, no entity class
  overrides a step or substep hook, and the enabled observables are
  exactly `OBSERVATION_KEYS` and the task's `core_observation_keys`, read
  raw.
  """
  if not isinstance(env, snake.SnakeEnvironment):
    return f'{type(env).__name__} is not a SnakeEnvironment'
  task = env.task
  cls = type(task)
  if not vars(cls).get('STEPS_ON_CORE', False):
    return (f'{cls.__name__} does not declare STEPS_ON_CORE = True (a '
            'subclass may change what a step does; see TrackVelocity\'s '
            'core_* methods)')
  patched = [name for name in _TASK_HOOKS if name in vars(task)]
  if patched:
    return f'the task instance sets {patched}'
  for entity in task.root_entity.iter_entities():
    overridden = [name for name in _ENTITY_HOOKS
                  if getattr(type(entity), name) is not getattr(
                      composer.Entity, name) or name in vars(entity)]
    if overridden:
      return (f'entity {type(entity).__name__} has its own {overridden}')
  if env.n_sub_steps is not None:
    return 'the environment overrides n_sub_steps'
  if env.extra_hook_names:
    return f'the environment has extra hooks {sorted(env.extra_hook_names)}'
  physics = env.physics
  if (not getattr(physics, 'legacy_step', True)
      or physics.model.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4):
    return 'the physics steps with RK4 or without legacy_step'
  enabled = {key: obs for key, obs in task.observables.items() if obs.enabled}
  expected = OBSERVATION_KEYS + tuple(task.core_observation_keys)
  if set(enabled) != set(expected):
    return (f'its observation is {sorted(enabled)}, not the task\'s '
            f'{sorted(expected)}')
  noisy = sorted(k for k, obs in enabled.items() if not is_raw(obs))
  if noisy:
    return f'observables {noisy} are not read raw'
  return None


def _views(data) -> tuple:
  """The arrays of `data` that a step reads, taken once: each attribute
  read of an MjData builds a new numpy view; these stay valid as long as
  `data` lives (a recompiled copy gets new ones, `_rebind`)."""
  return (data.sensordata, data.site_xpos, data.xpos, data.xmat, data.qpos,
          data.qvel, data.qfrc_actuator, data.warning.number)


@dataclasses.dataclass(frozen=True)
class _Constants:
  """What every copy of a core shares: the step's constants."""

  config: object  # the snake's `SnakeConfig`.
  n_substeps: int
  control_dt: float
  physics_dt: float
  reward_velocity: str
  reward_clipped: bool  # r_v floored at 0 (`velocity_reward_shape`).
  reward_power: Callable  # the task's: total W -> the reward's power term.


def _constants(task, physics) -> _Constants:
  n_substeps = int(task.physics_steps_per_control_step)
  return _Constants(config=task.snake.config, n_substeps=n_substeps,
                    control_dt=float(task.control_timestep),
                    physics_dt=float(physics.timestep()),
                    reward_velocity=task.reward_velocity,
                    reward_clipped=task.velocity_reward_shape == 'clipped',
                    reward_power=task.reward_power)


def _has_hooks(task) -> bool:
  """Whether the task adds to the velocity task's step on the core (the
  tracking tasks' moving target and reward: `TrackVelocity.core_end_step`)."""
  base = snake.TrackVelocity
  return any(getattr(type(task), name) is not getattr(base, name)
             for name in ('core_begin_step', 'core_end_step',
                          'core_observation'))


def _observation_sizes(env) -> dict:
  """Key -> size of what the core observes of `env`'s task, in order:
  `OBSERVATION_KEYS`, then the task's own (`core_observation_keys`)."""
  spec = env.observation_spec()
  keys = OBSERVATION_KEYS + tuple(env.task.core_observation_keys)
  return {key: int(np.prod(spec[key].shape)) for key in keys}


def _reward_signature(task) -> tuple:
  """What must agree between copies for one batched reward."""
  return (type(task), tuple(task.core_observation_keys),
          task.reward_velocity, task.velocity_reward_shape,
          task.power_scale_w, task.phi_dot_max,
          task.snake.config, float(task.control_timestep),
          int(task.physics_steps_per_control_step))


class Core:
  """Steps N copies of a velocity task together; see the module docstring.

  Build one with `Core.over(envs)` (copy i is environment i's physics; its
  `reset` starts the copy's episodes) or `Core.replicas(env, n)` (n MjData
  of `env`'s compiled model, all starting from its current state, as the
  gait engine evaluates many parameter sets from one episode start).
  """

  def __init__(self, models: Sequence, datas: Sequence, layout: Layout,
               constants: _Constants, episode_steps: np.ndarray,
               time_limit: np.ndarray, envs: Sequence | None = None,
               targets: np.ndarray | None = None,
               sizes: dict | None = None):
    self._models = list(models)
    n_joints = len(layout.dof)
    # What the core observes, key -> size (the velocity task's by default).
    self._sizes = sizes or {key: n_joints if key.startswith('snake/joints')
                            else 1 for key in OBSERVATION_KEYS}
    self._task_hooks = envs is not None and _has_hooks(envs[0].task)
    self._datas = list(datas)
    self._layout = layout
    self._constants = constants
    self._n = len(self._datas)
    self._episode_steps = np.asarray(episode_steps, np.int64)
    self._time_limit = np.asarray(time_limit, np.float64)
    self._envs = None if envs is None else list(envs)
    self._targets = targets  # replicas: the fixed target velocities.
    self._signed_power = np.zeros((self._n, constants.n_substeps,
                                   self._models[0].nv))
    self._stale = np.zeros((self._n, 2))
    self._views = [_views(data) for data in self._datas]

  # --- Construction ------------------------------------------------------

  @classmethod
  def over(cls, envs: Sequence) -> 'Core':
    """A core whose copy i is `envs[i]` (their specs equal).

    The environments keep their task (the schedule, warm-up, robustness
    draws and `set_target_velocity` stay theirs), their `reset` and their
    physics for rendering; from now on the core steps them.

    Raises:
      ValueError: A copy the core cannot step (`unsupported`, named), or
        copies whose reward or step constants differ.
    """
    envs = list(envs)
    if not envs:
      raise ValueError('envs must hold at least one environment.')
    for i, env in enumerate(envs):
      reason = unsupported(env)
      if reason is not None:
        raise ValueError(f'the core cannot step copy {i}: {reason}.')
    signature = _reward_signature(envs[0].task)
    for i, env in enumerate(envs):
      if _reward_signature(env.task) != signature:
        raise ValueError(f'copy {i} has other reward or step constants than '
                         'copy 0; the core steps copies of one task.')
    physics = [env.physics for env in envs]
    return cls([p.model.ptr for p in physics], [p.data.ptr for p in physics],
               Layout.of(physics[0], envs[0].task.snake),
               _constants(envs[0].task, physics[0]),
               [env.task.episode_steps for env in envs],
               [env.time_limit for env in envs], envs=envs,
               sizes=_observation_sizes(envs[0]))

  @classmethod
  def replicas(cls, env, n: int) -> 'Core':
    """n copies of `env`'s compiled model, each from `env`'s current state.

    Every copy shares the model, so options that change it during an
    episode (damage from a later step) are not stepped; `reset` puts every
    copy back at the state `env` had here.

    Raises:
      ValueError: n < 1, a task the core cannot step (named), or damage
        from a later step.
    """
    if not isinstance(n, (int, np.integer)) or n < 1:
      raise ValueError(f'n must be an integer >= 1, got {n!r}.')
    reason = unsupported(env)
    if reason is not None:
      raise ValueError(f'the core cannot step this environment: {reason}.')
    if env.task.damage_steps:
      raise ValueError('replicas share one model: damage from a later step '
                       '(damaged_joints from_step > 0) cannot be stepped.')
    if _has_hooks(env.task):
      raise ValueError(f'replicas step the velocity task alone; '
                       f'{type(env.task).__name__} adds to its step per '
                       'environment (use Core.over).')
    physics = env.physics
    model = physics.model.ptr
    datas = [mujoco.MjData(model) for _ in range(int(n))]
    core = cls([model] * int(n), datas, Layout.of(physics, env.task.snake),
               _constants(env.task, physics),
               np.full(int(n), env.task.episode_steps),
               np.full(int(n), np.inf),
               targets=np.full(int(n), env.task.target_velocity))
    core._initial = np.empty(mujoco.mj_stateSize(model, _STATE_SPEC))
    mujoco.mj_getState(model, physics.data.ptr, core._initial, _STATE_SPEC)
    core._initial_warmstart = physics.data.qacc_warmstart.copy()
    return core

  # --- Properties ----------------------------------------------------------

  @property
  def num_copies(self) -> int:
    return self._n

  @property
  def layout(self) -> Layout:
    return self._layout

  @property
  def n_substeps(self) -> int:
    return self._constants.n_substeps

  @property
  def models(self) -> tuple:
    """Each copy's `mujoco.MjModel` (the same object for replicas)."""
    return tuple(self._models)

  @property
  def datas(self) -> tuple:
    """Each copy's `mujoco.MjData`."""
    return tuple(self._datas)

  @property
  def initial_state(self) -> np.ndarray:
    """Replicas: the mjSTATE_FULLPHYSICS every copy starts from."""
    return self._initial.copy()

  @property
  def initial_warmstart(self) -> np.ndarray:
    """Replicas: the qacc_warmstart every copy starts from."""
    return self._initial_warmstart.copy()

  # --- Episodes --------------------------------------------------------------

  def reset(self, state: State | None = None,
            copies: Sequence[int] | None = None) -> State:
    """Starts the next episode of `copies` (all by default).

    Copies `over` environments start it with their environment's `reset`
    (its random state: the seed given when it was built); replicas go back
    to the state they were made from. The other copies' rows are `state`'s.

    Returns:
      The new state: step 0, reward 0, discount 1, NaN metrics for the
      reset copies.
    """
    if copies is None:
      copies = range(self._n)
    copies = [int(i) for i in copies]
    if state is None:
      if len(copies) != self._n:
        raise ValueError('a partial reset needs the state to keep.')
      state = self._empty_state()
    else:
      state = self._copy_state(state)
    observation = state.observation
    for i in copies:
      if self._envs is None:
        data = self._datas[i]
        mujoco.mj_resetData(self._models[i], data)
        mujoco.mj_setState(self._models[i], data, self._initial, _STATE_SPEC)
        data.qacc_warmstart[:] = self._initial_warmstart
        mujoco.mj_forward(self._models[i], data)
        self._read_positions(i, state.positions)
        self._observe_row(i, observation, state.positions,
                          kinematics.target_point(
                              state.positions['root'][i]))
      else:
        env = self._envs[i]
        timestep = env.reset()
        self._rebind(i)
        self._read_positions(i, state.positions)
        for key in self._sizes:
          observation[key][i] = np.reshape(timestep.observation[key], -1)
      state.step[i] = 0
      state.reward[i] = 0.0
      state.discount[i] = 1.0
      state.last[i] = False
      state.diverged[i] = False
      for value in state.metrics.values():
        value[i] = np.nan if value.dtype.kind == 'f' else False
    errors = list(state.errors)
    for i in copies:
      errors[i] = None
    return dataclasses.replace(state, errors=tuple(errors))

  def observe(self) -> State:
    """The state of the copies as they stand, without a reset.

    For copies `over` environments whose physics and task were put in
    place by hand (a restored checkpoint): the step counts are the tasks',
    the positions and observation the physics'.
    """
    if self._envs is None:
      raise ValueError('observe reads environments; replicas have none.')
    state = self._empty_state()
    for i, env in enumerate(self._envs):
      self._rebind(i)
      self._read_positions(i, state.positions)
      self._observe_row(i, state.observation, state.positions,
                        env.task.target_point)
      state.step[i] = env.task.step_count
    return state

  def resync(self, state: State) -> State:
    """`state` with where each copy starts read again from its physics and
    task: the positions, and the step count (`task.step_count`).

    For copies `over` environments that a caller may have moved between
    steps, as a dm_env user may (set a pose after `reset`, restore a
    checkpoint): the next `step` then starts where the physics stands, as
    the task's own step would. Cheap (three reads per copy); the
    observation is left as it was.
    """
    if self._envs is None:
      raise ValueError('resync reads environments; replicas have none.')
    positions = {key: value.copy() for key, value in state.positions.items()}
    for i in range(self._n):
      self._read_positions(i, positions)
    step = np.array([env.task.step_count for env in self._envs], np.int64)
    return dataclasses.replace(state, positions=positions, step=step)

  def _rebind(self, i: int) -> None:
    """Takes copy i's MjModel and MjData again (composer may recompile at a
    reset) and its episode's constants."""
    env = self._envs[i]
    physics = env.physics
    self._models[i] = physics.model.ptr
    self._datas[i] = physics.data.ptr
    self._views[i] = _views(self._datas[i])
    self._episode_steps[i] = env.task.episode_steps
    self._time_limit[i] = env.time_limit
    reason = unsupported(env)
    if reason is not None:
      raise ValueError(f'the core cannot step copy {i}: {reason}.')

  def _empty_state(self) -> State:
    n, n_joints = self._n, len(self._layout.dof)
    observation = {key: np.zeros((n, size))
                   for key, size in self._sizes.items()}
    metrics = {key: np.full((n,), np.nan) for key in METRICS}
    metrics['joint_power'] = np.full((n, n_joints), np.nan)
    metrics['target_point'] = np.full((n, 2), np.nan)
    metrics['instability'] = np.zeros(n, bool)
    positions = {'com': np.zeros((n, 3)), 'sites': np.zeros((n, 4, 3)),
                 'root': np.zeros((n, 2))}
    return State(step=np.zeros(n, np.int64), observation=observation,
                 reward=np.zeros(n), discount=np.ones(n),
                 last=np.zeros(n, bool), diverged=np.zeros(n, bool),
                 errors=(None,) * n, metrics=metrics, positions=positions)

  @staticmethod
  def _copy_state(state: State) -> State:
    def copied(d):
      return {k: v.copy() for k, v in d.items()}
    return dataclasses.replace(
        state, step=state.step.copy(), observation=copied(state.observation),
        reward=state.reward.copy(), discount=state.discount.copy(),
        last=state.last.copy(), diverged=state.diverged.copy(),
        metrics=copied(state.metrics), positions=copied(state.positions))

  def _read_positions(self, i: int, positions: dict) -> None:
    """Where copy i's next step starts (the step, a reset, a resync)."""
    layout = self._layout
    sensordata, site_xpos, xpos = self._views[i][:3]
    positions['com'][i] = sensordata[layout.com]
    positions['sites'][i] = site_xpos[layout.sites]
    positions['root'][i] = xpos[layout.root, :2]

  def _observe_row(self, i: int, observation: dict, positions: dict,
                   target_point: np.ndarray) -> None:
    """Copy i's observation from its physics, as the task's observables
    read it (the target velocity and heading error as the task's)."""
    layout, data = self._layout, self._datas[i]
    observation['snake/joints_pos'][i] = data.qpos[layout.qpos]
    observation['snake/joints_vel'][i] = data.qvel[layout.dof]
    observation['snake/joints_torque'][i] = data.qfrc_actuator[layout.dof]
    observation['snake/head_velocity'][i, 0] = data.sensordata[
        layout.velocimeter]
    observation['target_velocity'][i, 0] = self._target(i)
    observation['heading_error'][i, 0] = kinematics.heading_error(
        kinematics.yaw(data.xmat[layout.root]),
        positions['sites'][i, _CAMERA, :2], target_point)
    if self._task_hooks:
      env = self._envs[i]
      for key, value in env.task.core_observation(env.physics).items():
        observation[key][i] = np.reshape(value, -1)

  def _target(self, i: int) -> float:
    if self._envs is None:
      return float(self._targets[i])
    return self._envs[i].task.target_velocity

  # --- The step --------------------------------------------------------------

  def step(self, state: State, actions: np.ndarray,
           run: Callable | None = None,
           active: np.ndarray | None = None) -> State:
    """One control step of every copy (of the `active` ones, if given).

    Args:
      state: The state the step starts from (`reset` or the last `step`).
      actions: (N, n_joints) finite actions; clipped to +-1.5 as the
        task clips them.
      run: run(function) calls function(chunk) over chunks of copy indices
        covering all copies, in the caller's threads; None runs one chunk
        here.
      active: (N,) bool; copies outside it are not stepped (their rows
        keep `state`'s positions, their figures are meaningless).

    Returns:
      The state after the step. A diverged copy has `diverged`, `last`,
      reward 0, discount 0 and its error in `errors`; its other figures
      describe MuJoCo's reset state and mean nothing.
    """
    n, layout, constants = self._n, self._layout, self._constants
    actions = np.asarray(actions, np.float64)
    if actions.shape != (n, len(layout.dof)):
      raise ValueError(f'actions must have shape {(n, len(layout.dof))}, got '
                       f'{actions.shape}.')
    if active is None:
      active = np.ones(n, bool)
    ctrl = constants.config.action_to_ctrl(actions)
    start = state.positions
    start_com = start['com']
    start_centre = start['sites'][:, _CENTRE, :2]
    heading = kinematics.heading(start['sites'][:, _HEAD],
                                 start['sites'][:, _TAIL])
    target_point = kinematics.target_point(start['root'])
    datas, models = self._datas, self._models
    actuators = layout.actuators
    for i in np.flatnonzero(active):
      datas[i].ctrl[actuators] = ctrl[i]
      if self._envs is not None:
        task = self._envs[i].task
        if task.damage_steps and int(state.step[i]) in task.damage_steps:
          task.apply_damage(self._envs[i].physics, int(state.step[i]))
        if self._task_hooks:
          task.core_begin_step(self._envs[i].physics)
    errors: list = [None] * n
    instability = np.zeros(n, bool)
    signed, stale = self._signed_power, self._stale
    centre = int(layout.sites[_CENTRE])
    n_sub, dt = constants.n_substeps, constants.physics_dt

    observation, metrics, positions = self._unfilled()
    joints_pos = observation['snake/joints_pos']
    joints_vel = observation['snake/joints_vel']
    joints_torque = observation['snake/joints_torque']
    head_velocity = observation['snake/head_velocity']
    xmat = np.empty((n, 9))
    time = np.empty(n)
    com, sites = positions['com'], positions['sites']
    views = self._views
    velocimeter, root_id = layout.velocimeter, layout.root
    qpos_ids, dof_ids = layout.qpos, layout.dof

    def physics(chunk) -> None:
      for i in chunk:
        if not active[i]:
          continue
        data = datas[i]
        warnings = views[i][-1]
        before = warnings.copy()
        start_time = data.time
        snake.step_substeps(models[i], data, signed[i], centre, stale[i])
        raised = warnings > before
        instability[i] = raised[snake.INSTABILITY_WARNINGS].any()
        if raised.any() or abs(data.time - (start_time + n_sub * dt)) > (
            0.5 * dt):
          errors[i] = control.PhysicsError(
              f'MuJoCo reported {snake.warning_names(raised)} at t = '
              f'{snake.instability_time(start_time, data.time, n_sub, dt):.4f}'
              ' s')

    if run is None:
      physics(range(n))
    else:
      run(physics)
    # The reads stay on this thread: run inside the pool's threads, to
    # overlap one copy's reads with another's physics, they were slower
    # (docs/benchmarks.md, 2026-12-15: more GIL hand-offs).
    for i, data in enumerate(datas):
      self._read_positions(i, positions)
      sensordata, xmat_i, qpos, qvel, qfrc_actuator = (
          views[i][0], *views[i][3:7])
      xmat[i] = xmat_i[root_id]
      joints_pos[i] = qpos[qpos_ids]
      joints_vel[i] = qvel[dof_ids]
      joints_torque[i] = qfrc_actuator[dof_ids]
      head_velocity[i, 0] = sensordata[velocimeter]
      time[i] = data.time
    episode_steps = self._episode_steps
    if self._envs is None:
      targets = self._targets.astype(np.float64)
    else:  # the task's, read as its own step reads them.
      targets = np.empty(n)
      for i, env in enumerate(self._envs):
        task = env.task
        targets[i] = task.target_velocity
        episode_steps[i] = task.episode_steps
    observation['target_velocity'][:, 0] = targets
    dt_control = constants.control_dt
    velocity = kinematics.progress_velocity(start_com, com, heading,
                                            dt_control)
    end_centre = sites[:, _CENTRE, :2]
    head_progress = kinematics.head_progress(start_centre, end_centre,
                                             target_point, dt_control)
    authors = kinematics.head_progress(start_centre, stale, target_point,
                                       dt_control)
    observation['heading_error'][:, 0] = kinematics.heading_error(
        kinematics.yaw(xmat), sites[:, _CAMERA, :2], target_point)
    joint_power = snake.substep_mean_power(signed[:, :, layout.dof])
    power = np.array([row.sum() for row in joint_power])
    reading = {'com_progress': velocity, 'head_progress': head_progress,
               'authors': authors}[constants.reward_velocity]
    power_term = np.asarray(constants.reward_power(power), np.float64)
    clipped = constants.reward_clipped
    reward = np.array([snake.snake_reward(t, v, p, clipped) for t, v, p in zip(
        targets.tolist(), reading.tolist(), power_term.tolist())])
    if self._task_hooks:  # the task's own reward and observation, copy by copy.
      for i, env in enumerate(self._envs):
        task, physics_i = env.task, env.physics
        if active[i]:
          own = task.core_end_step(physics_i)
          if own is not None:
            reward[i] = own
        for key, value in task.core_observation(physics_i).items():
          observation[key][i] = np.reshape(value, -1)
    steps = state.step + active
    diverged = np.array([e is not None for e in errors])
    last = (steps >= episode_steps) | (
        time >= self._time_limit - 0.5 * dt) | diverged
    discount = np.where(diverged, 0.0, 1.0)
    reward[diverged] = 0.0
    metrics['target_velocity'][:] = targets
    metrics['velocity'][:] = velocity
    metrics['head_progress'][:] = head_progress
    metrics['authors_velocity'][:] = authors
    metrics['joint_power'][:] = joint_power
    metrics['power'][:] = power
    metrics['target_point'][:] = target_point
    metrics['instability'][:] = instability
    return State(step=steps, observation=observation, reward=reward,
                 discount=discount, last=last, diverged=diverged,
                 errors=tuple(errors), metrics=metrics, positions=positions)

  def _unfilled(self) -> tuple[dict, dict, dict]:
    """A step's observation, metrics and positions, allocated unfilled:
    the step writes every entry (np.empty, not np.full: at N = 1 the
    allocations were a tenth of the step's Python)."""
    n, n_joints = self._n, len(self._layout.dof)
    observation = {key: np.empty((n, size))
                   for key, size in self._sizes.items()}
    metrics = {key: np.empty(n) for key in METRICS}
    metrics['joint_power'] = np.empty((n, n_joints))
    metrics['target_point'] = np.empty((n, 2))
    metrics['instability'] = np.empty(n, bool)
    positions = {'com': np.empty((n, 3)), 'sites': np.empty((n, 4, 3)),
                 'root': np.empty((n, 2))}
    return observation, metrics, positions
