"""One control step of many `TrackVelocity` environments, batched.

`SnakeEnvironment.step` costs about 0.2 ms of Python per step beside the
physics (composer's hook dispatch and observation updater, the task's
hooks); with N copies in threads that Python runs one copy at a time under
the GIL, and caps what a second thread buys. `BatchedStep` does for N
copies at once what those hooks do, reading MuJoCo's arrays directly:

  1. per copy, a few array reads and one ctrl write (the task's
     `before_step`, with any joint damage due at the step); the action
     clip, heading and target point batched;
  2. the physics, `SnakeEnvironment.run_fast_substeps` of each copy (plain
     `mujoco.mj_step` calls, which release the GIL), in the caller's pool;
  3. per copy, a few array reads; the task's `after_step` figures (velocity,
     head progress, joint power), the reward, the time limit and the
     observation batched; the task's step state written back, so its
     properties (`last_power`, `step_count`, ...) read as after a `step`.

Numbers are the environment's own, bit for bit: the same kinematics
functions over a batch axis, the task's reward function per copy, the
observables' raw array reads (tests/vector_test.py checks it step by step
against single environments).

It applies only to copies whose step it reproduces: `applies_to` checks
the task's class does not override a hook, that no entity or extra hook
runs, that the fast substep loop is on, and that the observation is the
task's default one, read raw (no noise, delay, aggregation or buffer).
Anything else takes `SnakeEnvironment`'s own step (the vector env's 'split'
mode). Stepping a copy here does not touch composer's observation buffers:
a copy is stepped either here or by its own `step`, not both.
"""

from __future__ import annotations

from typing import Callable, Sequence

import numpy as np
from dm_control.rl import control

from snake_suite.physics import kinematics
from snake_suite.tasks import snake

__all__ = ['BatchedStep', 'applies_to']

# The hooks and figures a subclass could change; overriding any of them
# takes the copy off the batched path.
_TASK_METHODS = ('before_step', 'after_step', 'before_substep',
                 'after_substep', 'get_reward', 'get_discount',
                 'should_terminate_episode', 'run_substeps',
                 '_heading_error', 'reward_power', 'initialize_episode')
_STEP_HOOKS = ('_before_step', '_after_step')
# The observables this step computes, by observation key.
_RAW_KEYS = ('snake/joints_pos', 'snake/joints_vel', 'snake/joints_torque',
             'snake/head_velocity', 'target_velocity', 'heading_error')


def _plain_observable(obs) -> bool:
  """Whether an observable is read as is: no noise, delay, aggregation,
  buffering or update interval."""
  return (obs.corruptor is None and obs.aggregator is None
          and not obs.delay and obs.update_interval in (None, 1)
          and obs.buffer_size in (None, 1))


def applies_to(env) -> bool:
  """Whether `BatchedStep` reproduces `env.step` for this environment."""
  if not isinstance(env, snake.SnakeEnvironment) or not env.uses_fast_loop:
    return False
  task = env.task
  cls = type(task)
  if not isinstance(task, snake.TrackVelocity) or any(
      getattr(cls, name) is not getattr(snake.TrackVelocity, name)
      or name in vars(task) for name in _TASK_METHODS):
    return False
  hooks = env._hooks
  if any(getattr(hooks, name).entity_hooks or getattr(hooks, name).extra_hooks
         for name in _STEP_HOOKS):
    return False
  enabled = {key: obs for key, obs in task.observables.items()
             if obs.enabled}
  if set(enabled) != set(_RAW_KEYS):
    return False
  if not all(_plain_observable(obs) for obs in enabled.values()):
    return False
  # The raw reads' shapes: singleton buffers stripped.
  spec = env.observation_spec()
  n = env.task.snake.config.n_joints
  expected = {'snake/joints_pos': (n,), 'snake/joints_vel': (n,),
              'snake/joints_torque': (n,), 'snake/head_velocity': (1,),
              'target_velocity': (1,), 'heading_error': (1,)}
  return all(spec[k].shape == shape for k, shape in expected.items())


class _Copy:
  """One copy's raw MuJoCo arrays and indices, bound per compiled physics."""

  __slots__ = ('env', 'task', 'ptr', 'data', 'ctrl', 'ctrl_index',
               'qpos_index', 'dof', 'velocimeter', 'time_limit', 'dt')

  def __init__(self, env):
    self.env = env
    self.task = env.task
    self.ptr = None

  def bind(self) -> None:
    """(Re)reads the indices if the physics was recompiled (at reset)."""
    physics = self.env.physics
    if self.ptr is physics.data.ptr:
      return
    snake_entity = self.task.snake
    self.ptr = physics.data.ptr
    self.data = physics.data.ptr  # the mujoco.MjData itself.
    self.ctrl = self.data.ctrl
    self.ctrl_index = np.asarray(
        physics.bind(snake_entity.actuators).element_id, np.intp)
    self.qpos_index = np.asarray(
        physics.bind(snake_entity.joints).qposadr, np.intp)
    self.dof = np.asarray(physics.bind(snake_entity.joints).dofadr, np.intp)
    sensor = snake_entity.mjcf_model.sensor.velocimeter[0]
    self.velocimeter = int(physics.bind(sensor).adr)
    self.time_limit = self.env.time_limit - 0.5 * physics.timestep()
    self.dt = self.task.control_timestep


class BatchedStep:
  """Steps environments `applies_to` accepts together; see the module doc.

  Args:
    envs: The copies (equal specs), stepped only through this object (and
      their own `reset`) from now on.
  """

  def __init__(self, envs: Sequence):
    self._copies = [_Copy(env) for env in envs]
    self._n = len(self._copies)
    config = self._copies[0].task.snake.config
    self._config = config
    n, n_joints = self._n, config.n_joints
    self._start_com = np.zeros((n, 3))
    self._start_centre = np.zeros((n, 2))
    self._head = np.zeros((n, 3))
    self._tail = np.zeros((n, 3))
    self._root = np.zeros((n, 2))
    self._end_com = np.zeros((n, 3))
    self._end_centre = np.zeros((n, 2))
    self._stale_centre = np.zeros((n, 2))
    self._camera = np.zeros((n, 2))
    self._xmat = np.zeros((n, 9))
    self._joint_power = np.zeros((n, n_joints))

  def bind(self) -> None:
    """Rebinds the copies whose physics a reset recompiled."""
    for copy in self._copies:
      copy.bind()

  def step(self, actions: np.ndarray, run: Callable,
           observation: dict[str, np.ndarray],
           errors: list) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One control step of every copy.

    Args:
      actions: (N, n_joints) finite float64 actions.
      run: run(function) calls function(chunk) over chunks of copy indices,
        in the caller's threads.
      observation: The batch dict of (N, ...) arrays to write into.
      errors: N slots; a copy whose physics diverged gets its
        control.PhysicsError (its other figures are then meaningless).

    Returns:
      (reward, discount, last), each (N,).
    """
    copies = self._copies
    ctrl = self._config.action_to_ctrl(actions)
    start_com, start_centre = self._start_com, self._start_centre
    head, tail, root = self._head, self._tail, self._root
    for i, c in enumerate(copies):
      task, data = c.task, c.data
      site_xpos = data.site_xpos
      start_com[i] = data.sensordata[task._com_adr]
      start_centre[i] = site_xpos[task._centre_id, :2]
      head[i] = site_xpos[task._head_id]
      tail[i] = site_xpos[task._tail_id]
      root[i] = data.xpos[task._root_id, :2]
      c.ctrl[c.ctrl_index] = ctrl[i]
    heading = kinematics.heading(head, tail)
    target_point = kinematics.target_point(root)
    for i, c in enumerate(copies):
      task = c.task
      c.env._hooks._episode_step_count += 1
      task._start_com = start_com[i].copy()
      task._start_centre = start_centre[i].copy()
      task._heading = heading[i].copy()
      task._target_point = target_point[i].copy()
      task._step_start_time = c.data.time
      task._substeps_done = 0
      if task._damage_steps and task._step in task._damage_steps:
        task._apply_damage(c.env.physics, task._step)  # as before_step.

    def physics(chunk):
      for i in chunk:
        try:
          copies[i].env.run_fast_substeps()
        except control.PhysicsError as e:
          errors[i] = e

    run(physics)
    end_com, end_centre = self._end_com, self._end_centre
    stale_centre = self._stale_centre
    camera, xmat, joint_power = self._camera, self._xmat, self._joint_power
    joints_pos = observation['snake/joints_pos']
    joints_vel = observation['snake/joints_vel']
    joints_torque = observation['snake/joints_torque']
    head_velocity = observation['snake/head_velocity']
    target_velocity = observation['target_velocity']
    time = np.empty(self._n)
    time_limit = np.empty(self._n)
    steps = np.empty(self._n, np.int64)
    episode_steps = np.empty(self._n, np.int64)
    dt = np.empty(self._n)
    for i, c in enumerate(copies):
      task, data = c.task, c.data
      sensordata = data.sensordata
      end_com[i] = sensordata[task._com_adr]
      end_centre[i] = data.site_xpos[task._centre_id, :2]
      stale_centre[i] = task._stale_centre  # run_substeps wrote it.
      camera[i] = data.site_xpos[task._camera_id, :2]
      xmat[i] = data.xmat[task._root_id]
      joints_pos[i] = data.qpos[c.qpos_index]
      joints_vel[i] = data.qvel[c.dof]
      joints_torque[i] = data.qfrc_actuator[c.dof]
      head_velocity[i, 0] = sensordata[c.velocimeter]
      target_velocity[i, 0] = task._target
      joint_power[i] = snake.substep_mean_power(
          task._dof_power[:task._substeps_done, task._dof])
      time[i] = data.time
      time_limit[i] = c.time_limit
      steps[i] = task._step + 1
      episode_steps[i] = task._episode_steps
      dt[i] = c.dt
    velocity = kinematics.progress_velocity(start_com, end_com, heading, dt)
    progress = kinematics.head_progress(start_centre, end_centre,
                                        target_point, dt)
    authors = kinematics.head_progress(start_centre, stale_centre,
                                       target_point, dt)
    observation['heading_error'][:, 0] = kinematics.heading_error(
        kinematics.yaw(xmat), camera, target_point)
    reward = np.empty(self._n)
    for i, c in enumerate(copies):
      task = c.task
      task._velocity = float(velocity[i])
      task._head_progress = float(progress[i])
      task._authors_velocity = float(authors[i])
      task._joint_power = joint_power[i].copy()
      task._step = int(steps[i])
      reward[i] = snake.snake_reward(
          task._target, task.reward_velocity_value,
          float(task.reward_power(task.last_power)))
    last = (steps >= episode_steps) | (time >= time_limit)
    return reward, np.ones(self._n), last
