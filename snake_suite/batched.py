"""Batched evaluation of gait-equation parameter sets with `mujoco.rollout`.

Stepping the dm_env environment costs Python work on every substep; an
open-loop gait needs none of it, so this engine hands whole episodes of
controls to `mujoco.rollout` (multi-threaded C) and computes the protocol's
figures afterwards with numpy. It mirrors `TrackVelocity` exactly:

* the model is the environment's own compiled `MjModel`
  (`env.physics.model.ptr`) and the initial state is the environment's after
  `reset()` (`mjSTATE_FULLPHYSICS` plus `qacc_warmstart`);
* each control step's ctrl (clip(action) * ACTION_TO_ANGLE) is held for the
  task's 5 physics substeps;
* the power of a substep is |tau dphi| with tau the `torque_i` sensor
  (qfrc_actuator, computed during the substep from the pre-substep state)
  and dphi the joint speed after it: what the task's `after_substep` reads
  after dm_control's legacy step. A step's power is the substep mean;
* the step's velocity is the `com` sensor's displacement over the step,
  projected on the tail-to-head heading at its start, over 50 ms.

Rollout writes the sensors of substep i from the state before it, so the
position sensors at substep k * 5 are those at the start of control step k;
one extra substep at the end yields the state after the last step.

A trajectory that trips a MuJoCo warning (NaN or exploding accelerations)
is stopped by rollout; it is flagged `diverged` with NaN figures and the
rest of the batch goes on.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import time
from typing import Mapping

import mujoco
import numpy as np
import pandas as pd
from mujoco import rollout as mj_rollout

from snake_suite import energy
from snake_suite import evaluation
from snake_suite import snake as snake_task
from snake_suite.agents import gait

DEFAULT_THREADS = 2  # the cores of the reference machine.
DEFAULT_CHUNK = 32  # parameter sets per rollout call (~110 MB of buffers).
CONTROLLER = 'gait_equation'  # `controller` column of the rows.
# The task's heading falls back to +x below this chord length
# (`TrackVelocity._heading_of`).
_MIN_CHORD = 1e-9
_STATE_SPEC = mujoco.mjtState.mjSTATE_FULLPHYSICS
# Grid sets the benchmark draws from, reproducibly.
_BENCH_SEED = 0


def action_to_ctrl(actions: np.ndarray) -> np.ndarray:
  """The task's action-to-ctrl map: clip to +-1.5, scale to radians."""
  return (np.clip(actions, -snake_task.ACTION_LIMIT,
                  snake_task.ACTION_LIMIT)
          * snake_task.ACTION_TO_ANGLE)


def substep_controls(ctrl: np.ndarray, n_substeps: int) -> np.ndarray:
  """Holds each step's ctrl for its substeps, plus one trailing substep.

  Args:
    ctrl: Shape (batch, steps, nu).
    n_substeps: Physics steps per control step.

  Returns:
    C-contiguous controls of shape (batch, steps * n_substeps + 1, nu); the
    last substep only serves to read the sensors after the last step.
  """
  held = np.repeat(ctrl, n_substeps, axis=1)
  return np.ascontiguousarray(np.concatenate([held, ctrl[:, -1:]], axis=1))


def headings(head: np.ndarray, tail: np.ndarray) -> np.ndarray:
  """Horizontal unit vectors tail tip -> head tip, as the task computes them.

  Args:
    head, tail: Site positions, shape (..., 3).

  Returns:
    Shape (..., 2); +x where the chord is shorter than `_MIN_CHORD`.
  """
  chord = (head - tail)[..., :2]
  norm = np.hypot(chord[..., 0], chord[..., 1])[..., None]
  safe = np.where(norm > _MIN_CHORD, norm, 1.0)
  return np.where(norm > _MIN_CHORD, chord / safe, np.array([1.0, 0.0]))


def step_velocity(com: np.ndarray, head: np.ndarray, tail: np.ndarray,
                  control_timestep: float) -> np.ndarray:
  """Per-step progress velocity from positions at step boundaries.

  Args:
    com: Centre of mass at the boundaries, shape (..., steps + 1, 3).
    head, tail: Tip positions at the starts of the steps, (..., steps, 3).
    control_timestep: Seconds per step.

  Returns:
    m/s, shape (..., steps).
  """
  displacement = np.diff(com, axis=-2)[..., :2]
  heading = headings(head, tail)
  return (displacement[..., 0] * heading[..., 0] +
          displacement[..., 1] * heading[..., 1]) / control_timestep


def step_joint_power(torque: np.ndarray, joint_velocity: np.ndarray,
                     n_substeps: int) -> np.ndarray:
  """Per-step joint power: the mean of |tau dphi| over each step's substeps.

  Args:
    torque, joint_velocity: Shape (batch, steps * n_substeps, n_joints).
    n_substeps: Physics steps per control step.

  Returns:
    W, shape (batch, steps, n_joints).
  """
  power = energy.joint_power(torque, joint_velocity)
  batch, substeps, joints = power.shape
  power = power.reshape(batch, substeps // n_substeps, n_substeps, joints)
  total = power[:, :, 0]
  for i in range(1, n_substeps):  # the task's accumulation order.
    total = total + power[:, :, i]
  return total / n_substeps


@dataclasses.dataclass(frozen=True)
class _Layout:
  """Where the engine's inputs sit in rollout's state and sensordata rows."""

  com: slice
  head: slice
  tail: slice
  torque: np.ndarray  # sensordata columns of torque_1..N.
  joint_qvel: np.ndarray  # state columns of the joints' speeds.


def _layout(env) -> _Layout:
  physics, snake = env.physics, env.task.snake
  sensors = snake.mjcf_model.sensor

  def columns(element) -> slice:
    bound = physics.bind(element)
    return slice(int(bound.adr), int(bound.adr + bound.dim))

  torque = np.array([physics.bind(s).adr for s in sensors.jointactuatorfrc])
  qvel_start = mujoco.mj_stateSize(
      physics.model.ptr,
      mujoco.mjtState.mjSTATE_TIME | mujoco.mjtState.mjSTATE_QPOS)
  dof = np.asarray(physics.bind(snake.joints).dofadr)
  return _Layout(com=columns(sensors.subtreecom[0]),
                 head=columns(sensors.framepos[0]),
                 tail=columns(sensors.framepos[1]), torque=torque,
                 joint_qvel=qvel_start + dof)


class BatchedEngine:
  """Evaluates many gait parameter sets with the protocol, in parallel."""

  def __init__(self, nthread: int = DEFAULT_THREADS,
               steps: int = evaluation.EPISODE_STEPS,
               skip: int = evaluation.SKIP_STEPS, seed: int = 0,
               task_kwargs: Mapping | None = None,
               chunk_size: int = DEFAULT_CHUNK,
               target_velocity: float | None = None):
    """Loads the protocol's environment and takes its model and state.

    Args:
      nthread: Rollout threads (1 runs on the calling thread).
      steps: Control steps per episode.
      skip: Leading steps left out of the figures.
      seed: Environment seed, as in `evaluation.evaluate`.
      task_kwargs: Task or snake constants, as in `evaluation.evaluate`.
      chunk_size: Parameter sets per rollout call; bounds memory to about
        chunk_size * steps * 3.4 kB.
      target_velocity: Recorded in the rows as in `evaluation.evaluate`
        (open-loop gaits ignore it).

    Raises:
      ValueError: Invalid steps/skip/nthread/chunk_size or task arguments.
    """
    evaluation.check_protocol(steps, skip)
    for name, value in (('nthread', nthread), ('chunk_size', chunk_size)):
      if not isinstance(value, (int, np.integer)) or value < 1:
        raise ValueError(f'{name} must be an integer >= 1, got {value!r}.')
    self._env = evaluation.make_environment(target_velocity, steps, seed,
                                            task_kwargs)
    self._env.reset()
    physics = self._env.physics
    self._model = physics.model.ptr  # the environment's compiled model.
    self._state0 = np.empty(mujoco.mj_stateSize(self._model, _STATE_SPEC))
    mujoco.mj_getState(self._model, physics.data.ptr, self._state0,
                       _STATE_SPEC)
    self._warmstart0 = physics.data.qacc_warmstart.copy()
    self._layout = _layout(self._env)
    self._constants = evaluation.protocol_constants(self._env)
    self._n_substeps = self._env.task.physics_steps_per_control_step
    self._timestep = float(self._model.opt.timestep)
    self._nthread = int(nthread)
    self._rollout = mj_rollout.Rollout(
        nthread=self._nthread if self._nthread > 1 else 0)
    self._data = [mujoco.MjData(self._model) for _ in range(self._nthread)]
    self._steps, self._skip, self._seed = steps, skip, seed
    self._chunk_size = int(chunk_size)
    self._target = self._env.task.target_velocity
    self._buffers = None

  # --- Properties ------------------------------------------------------------

  @property
  def model(self) -> mujoco.MjModel:
    return self._model

  @property
  def initial_state(self) -> np.ndarray:
    return self._state0.copy()

  @property
  def initial_warmstart(self) -> np.ndarray:
    return self._warmstart0.copy()

  @property
  def n_substeps(self) -> int:
    return self._n_substeps

  @property
  def nthread(self) -> int:
    return self._nthread

  @property
  def steps(self) -> int:
    return self._steps

  @property
  def skip(self) -> int:
    return self._skip

  @property
  def chunk_size(self) -> int:
    return self._chunk_size

  @property
  def constants(self) -> evaluation.ProtocolConstants:
    return self._constants

  def close(self) -> None:
    """Stops the thread pool and frees the buffers."""
    if self._rollout is not None:
      self._rollout.close()
      self._rollout = None
    self._buffers = None

  def __enter__(self):
    return self

  def __exit__(self, *exc_info):
    self.close()

  # --- Simulation ------------------------------------------------------------

  def rollout_inputs(self, actions: np.ndarray):
    """The rollout arguments for a batch of action sequences.

    Returns:
      (initial_state, initial_warmstart, control) for `mujoco.rollout`.
    """
    actions = np.asarray(actions, dtype=np.float64)
    nu = self._model.nu
    if actions.ndim != 3 or actions.shape[1:] != (self._steps, nu):
      raise ValueError(f'actions must have shape (batch, {self._steps}, '
                       f'{nu}), got {actions.shape}.')
    batch = len(actions)
    control = substep_controls(action_to_ctrl(actions), self._n_substeps)
    state0 = np.tile(self._state0, (batch, 1))
    warmstart0 = np.tile(self._warmstart0, (batch, 1))
    return state0, warmstart0, control

  def output_buffers(self, batch: int):
    """Reused state and sensordata arrays: large, so allocated once."""
    nstep = self._steps * self._n_substeps + 1
    if self._buffers is None or len(self._buffers[0]) < batch:
      self._buffers = (
          np.empty((batch, nstep, len(self._state0))),
          np.empty((batch, nstep, self._model.nsensordata)))
    return self._buffers[0][:batch], self._buffers[1][:batch]

  def simulate(self, actions: np.ndarray):
    """Rolls out action sequences; the per-step data of the protocol.

    Args:
      actions: Shape (batch, steps, nu), in the task's action units.

    Returns:
      (velocity (batch, steps) m/s, joint_power (batch, steps, nu) W,
      diverged (batch,) bool).
    """
    if self._rollout is None:
      raise RuntimeError('BatchedEngine.simulate called after close().')
    state0, warmstart0, control = self.rollout_inputs(actions)
    state, sensordata = self.output_buffers(len(control))
    self._rollout.rollout(self._model, self._data, state0, control,
                          initial_warmstart=warmstart0, state=state,
                          sensordata=sensordata)
    return self._step_data(state, sensordata)

  def _step_data(self, state: np.ndarray, sensordata: np.ndarray):
    layout, n = self._layout, self._n_substeps
    substeps = self._steps * n
    boundaries = sensordata[:, ::n]  # steps + 1 rows: starts, then the end.
    velocity = step_velocity(
        boundaries[:, :, layout.com], boundaries[:, :-1, layout.head],
        boundaries[:, :-1, layout.tail], self._constants.control_timestep_s)
    torque = sensordata[:, :substeps, layout.torque]
    joint_velocity = state[:, :substeps, layout.joint_qvel]
    joint_power = step_joint_power(torque, joint_velocity, n)
    # Rollout stops a warned trajectory and repeats its last state, so its
    # clock falls behind; MuJoCo resets a NaN state, which does the same.
    expected_time = self._state0[0] + substeps * self._timestep
    lagging = np.abs(state[:, substeps - 1, 0] - expected_time) > (
        0.5 * self._timestep)
    non_finite = ~(np.isfinite(velocity).all(axis=1) &
                   np.isfinite(joint_power).all(axis=(1, 2)))
    return velocity, joint_power, lagging | non_finite

  def evaluate_actions(self, actions: np.ndarray) -> pd.DataFrame:
    """Protocol figures for action sequences, one row each (no parameters).

    Args:
      actions: Shape (batch, steps, nu); processed in chunks.

    Returns:
      A table with `evaluation.RESULT_COLUMNS`.
    """
    frames = []
    for start in range(0, len(actions), self._chunk_size):
      velocity, joint_power, diverged = self.simulate(
          actions[start:start + self._chunk_size])
      figures = evaluation.summarise(velocity, joint_power, self._skip,
                                     self._constants)
      table = pd.DataFrame({k: np.where(diverged, np.nan, v)
                            for k, v in figures.items()})
      table['diverged'] = diverged
      frames.append(table)
    table = pd.concat(frames, ignore_index=True)
    table.insert(0, 'controller', CONTROLLER)
    table['target_velocity_mps'] = self._target
    table['steps'], table['skip'], table['seed'] = (
        self._steps, self._skip, self._seed)
    return table

  def evaluate(self, params: pd.DataFrame | Mapping, *,
               allow_out_of_range: bool = False) -> pd.DataFrame:
    """Protocol figures for gait parameter sets, one row each.

    Args:
      params: Parameter sets: a DataFrame or mapping with the
        `gait.PARAMETER_COLUMNS` columns (omega_rad_s, y, amplitude_deg,
        lambda_deg) or the `gait.PARAMETERS` names, equal lengths.
      allow_out_of_range: Accept values outside Table 1.

    Returns:
      The parameter columns followed by the result columns, in input order.

    Raises:
      ValueError: Missing or invalid parameters.
    """
    columns = parameter_arrays(params)
    check = gait.check_parameters(**columns,
                                  allow_out_of_range=allow_out_of_range)
    n_sets = int(np.size(check['omega']))
    frames = []
    for start in range(0, n_sets, self._chunk_size):
      chunk = {k: np.ravel(v)[start:start + self._chunk_size]
               for k, v in check.items()}
      actions = gait.control_sequence(
          **chunk, steps=self._steps, allow_out_of_range=allow_out_of_range)
      frames.append(self.evaluate_actions(actions))
    results = (pd.concat(frames, ignore_index=True) if frames else
               pd.DataFrame(columns=evaluation.RESULT_COLUMNS))
    table = pd.DataFrame({gait.PARAMETER_COLUMNS[k]: np.ravel(v)
                          for k, v in check.items()})
    return pd.concat([table, results], axis=1)


def parameter_arrays(params: pd.DataFrame | Mapping) -> dict[str, np.ndarray]:
  """The four gait parameters from table columns or keyword names."""
  result = {}
  for name, column in gait.PARAMETER_COLUMNS.items():
    if column in params:
      result[name] = np.asarray(params[column], dtype=np.float64)
    elif name in params:
      result[name] = np.asarray(params[name], dtype=np.float64)
    else:
      raise ValueError(f'parameter sets lack {column!r} (or {name!r}).')
  return result


# --- Benchmark ---------------------------------------------------------------

def _bench_params(n_sets: int) -> pd.DataFrame:
  """A reproducible random sample of the Table 1 grid."""
  rng = np.random.default_rng(_BENCH_SEED)
  return pd.DataFrame({gait.PARAMETER_COLUMNS[k]: rng.choice(v, n_sets)
                       for k, v in gait.TABLE1_VALUES.items()})


def _timed(function) -> tuple[float, float]:
  """(wall seconds, CPU seconds of this process) of one call."""
  wall, cpu = time.perf_counter(), time.process_time()
  function()
  return time.perf_counter() - wall, time.process_time() - cpu


def benchmark(n_sets: int = 32, steps: int = evaluation.EPISODE_STEPS,
              repeats: int = 2, chunk_size: int = DEFAULT_CHUNK) -> dict:
  """Times the engine at 1 and 2 threads and a bare rollout, side by side.

  The bare rollout gets the same model, initial state, controls (built
  beforehand, outside the timing), substeps and output buffers; its time is
  the simulation alone, so engine / bare measures the engine's overhead.
  Each figure is the best of `repeats`, interleaved, to be fair under load.

  Returns:
    A dict of sets/s and ratios, plus the extrapolated full-grid minutes.
  """
  params = _bench_params(n_sets)
  engines = {n: BatchedEngine(nthread=n, steps=steps, skip=0,
                              chunk_size=chunk_size) for n in (1, 2)}
  reference = engines[2]
  actions = gait.control_sequence(
      **parameter_arrays(params), steps=steps)
  inputs = [reference.rollout_inputs(actions[i:i + chunk_size])
            for i in range(0, n_sets, chunk_size)]
  bare_pool = mj_rollout.Rollout(nthread=2)
  bare_data = [mujoco.MjData(reference.model) for _ in range(2)]
  state, sensordata = reference.output_buffers(chunk_size)

  def bare():
    for state0, warmstart0, control in inputs:
      b = len(control)
      bare_pool.rollout(reference.model, bare_data, state0, control,
                        initial_warmstart=warmstart0, state=state[:b],
                        sensordata=sensordata[:b])

  runs = {'engine_1': lambda: engines[1].evaluate(params),
          'engine_2': lambda: engines[2].evaluate(params), 'bare_2': bare}
  wall = dict.fromkeys(runs, np.inf)
  cpu = dict.fromkeys(runs, np.inf)
  for _ in range(repeats):  # interleaved, so that load hits all alike.
    for name, run in runs.items():
      w, c = _timed(run)
      wall[name], cpu[name] = min(wall[name], w), min(cpu[name], c)
  bare_pool.close()
  for engine in engines.values():
    engine.close()
  rate = {k: n_sets / v for k, v in wall.items()}
  grid_sets = int(np.prod([len(v) for v in gait.TABLE1_VALUES.values()]))
  return {
      'n_sets': n_sets, 'steps': steps, 'repeats': repeats,
      'sets_per_s_engine_1_thread': rate['engine_1'],
      'sets_per_s_engine_2_threads': rate['engine_2'],
      'sets_per_s_bare_rollout_2_threads': rate['bare_2'],
      'speedup_2_vs_1_thread': rate['engine_2'] / rate['engine_1'],
      'engine_vs_bare_rollout': rate['engine_2'] / rate['bare_2'],
      # CPU time is less sensitive to other processes than wall time: the
      # engine's overhead as bare CPU time over the engine's.
      'engine_vs_bare_rollout_cpu': cpu['bare_2'] / cpu['engine_2'],
      'cpu_s_per_set_engine_2_threads': cpu['engine_2'] / n_sets,
      'full_grid_minutes_2_threads':
          grid_sets * steps / evaluation.EPISODE_STEPS / rate['engine_2'] / 60,
      # Other processes on the machine distort every ratio: report them.
      'load_average_1min_at_end': os.getloadavg()[0],
  }


def add_subparser(subparsers) -> None:
  parser = subparsers.add_parser(
      'bench-grid', help='time the batched gait engine (1 vs 2 threads, vs '
                         'a bare mujoco.rollout)')
  parser.add_argument('--sets', type=int, default=32,
                      help='parameter sets per measurement')
  parser.add_argument('--steps', type=int, default=evaluation.EPISODE_STEPS)
  parser.add_argument('--repeats', type=int, default=2,
                      help='interleaved repetitions; the best counts')
  parser.add_argument('--json', help='also write the figures to this file')
  parser.set_defaults(func=_bench_main)


def _bench_main(args: argparse.Namespace) -> int:
  result = benchmark(n_sets=args.sets, steps=args.steps, repeats=args.repeats)
  for key, value in result.items():
    print(f'{key:36s} {value:.3f}' if isinstance(value, float) else
          f'{key:36s} {value}')
  if args.json:
    with open(args.json, 'w', encoding='utf-8') as f:
      json.dump(result, f, indent=2)
  return 0
