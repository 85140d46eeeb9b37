"""`snake-suite model-check`: the evidence behind the model constants.

This command measures, for the current constants (the authors' robot by
default), what a snake on passive wheels must satisfy:

* timestep convergence: speed, power and wheel slip of a reference gait at
  the default physics timestep (12.5 ms) against a 5x finer one (2.5 ms),
  and the rank correlation of speed over a sample of Table-1 gaits;
* rolling, not skidding: wheel slip |u - omega r| / |u|, where u is the wheel
  centre's speed along its module's axis;
* staying on the wheels: wheels within 1 mm of the floor (beyond the
  contact margin) and the largest module lift, under the gait, uniform
  random actions and bang-bang actions.

`--against-authors` instead compares the model with the authors' logged
Bayesian optimisation (`snake_suite.experiments.validation`).
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np

from snake_suite import suite
from snake_suite.agents import gait
from snake_suite.protocol import evaluation

GROUNDED_TOLERANCE = 1e-3  # m beyond the contact margin: a wheel this close
# to the floor counts as down (MuJoCo holds contacts at the margin).
FINE_FACTOR = 5  # 12.5 ms against 2.5 ms.


@dataclasses.dataclass(frozen=True)
class MotionStats:
  """What one episode says about the model."""

  velocity: float  # m/s, mean forward progress.
  power: float  # W, mean total actuator power.
  slip: float  # mean |u - omega r| / mean |u| over wheels and steps.
  grounded_wheels: float  # mean number of wheels on the floor.
  max_lift: float  # m, largest module-axis rise above its rest height.


def replay(actions: np.ndarray):
  """A policy that replays recorded actions, restarting at FIRST."""
  state = {'k': 0}

  def policy(timestep):
    if timestep.first():
      state['k'] = 0
    action = actions[min(state['k'], len(actions) - 1)]
    state['k'] += 1
    return action
  return policy


def measure(policy, steps: int, physics_timestep: float | None = None,
            skip: int = 100, **snake_constants) -> MotionStats:
  """Runs one episode of `policy` and measures it after `skip` steps.

  `snake_constants` override `SnakeConfig` fields, to compare variants;
  `physics_timestep` None keeps the snake's own.

  Raises:
    ValueError: skip outside [0, steps).
  """
  if not 0 <= skip < steps:
    raise ValueError(f'skip must lie in [0, steps={steps}), got {skip}.')
  task_kwargs = {'target_velocity': 0.1, 'episode_steps': steps, 'random': 0,
                 **snake_constants}
  if physics_timestep is not None:
    task_kwargs['physics_timestep'] = physics_timestep
  env = suite.load('snake', 'track_velocity', task_kwargs=task_kwargs)
  timestep = env.reset()
  physics = env.physics
  model, data = physics.model.ptr, physics.data.ptr
  snake = env.task.snake
  config = snake.config
  wheel_ids = np.asarray(physics.bind(snake.wheels).element_id)
  module_ids = model.body_parentid[wheel_ids]
  wheel_dofs = np.asarray(physics.bind(snake.wheel_joints).dofadr)
  modules = np.asarray(physics.bind(snake.modules).element_id)
  radius = config.wheel_radius
  rest = data.xpos[modules, 2].copy()
  velocity6 = np.zeros(6)
  stats = dict(v=[], p=[], u=[], omega_r=[], grounded=[], lift=[])
  for k in range(steps):
    timestep = env.step(policy(timestep))
    if k < skip:
      continue
    stats['v'].append(env.task.last_velocity)
    stats['p'].append(env.task.last_power)
    for body, module in zip(wheel_ids, module_ids):
      mujoco.mj_objectVelocity(model, data, mujoco.mjtObj.mjOBJ_BODY, body,
                               velocity6, 0)
      stats['u'].append(velocity6[3:] @ data.xmat[module].reshape(3, 3)[:, 0])
    # The wheel spins about its body's y axis: omega r is the rolling speed.
    stats['omega_r'].extend(data.qvel[wheel_dofs] * radius)
    heights = data.xpos[wheel_ids, 2] - radius
    stats['grounded'].append(np.sum(
        heights < config.margin + GROUNDED_TOLERANCE))
    stats['lift'].append(np.max(data.xpos[modules, 2] - rest))
  u, omega_r = np.array(stats['u']), np.array(stats['omega_r'])
  return MotionStats(
      velocity=float(np.mean(stats['v'])), power=float(np.mean(stats['p'])),
      slip=float(np.abs(u - omega_r).mean() / max(np.abs(u).mean(), 1e-12)),
      grounded_wheels=float(np.mean(stats['grounded'])),
      max_lift=float(np.max(stats['lift'])))


def sample_table1_gaits(n: int, seed: int) -> list[tuple[float, ...]]:
  """n gaits drawn uniformly from the (authors') Table-1 grid."""
  rng = np.random.default_rng(seed)
  axes = gait.TABLE1_VALUES
  return [tuple(float(rng.choice(axes[name])) for name in gait.PARAMETERS)
          for _ in range(n)]


def _rank_correlation(a, b) -> float:
  ranks_a = np.argsort(np.argsort(a))
  ranks_b = np.argsort(np.argsort(b))
  return float(np.corrcoef(ranks_a, ranks_b)[0, 1])


def run(steps: int = 600, n_gaits: int = 16, seed: int = 0,
        fine_factor: int = FINE_FACTOR) -> dict:
  """All model-check figures as a dict of printable rows.

  The reference gait's actions are recorded in closed loop at the default
  timestep and replayed at both timesteps, so the comparison sees identical
  controls; the rank correlation runs each sampled gait closed loop at both.
  """
  env = suite.load('snake', 'track_velocity')
  dt = float(env.physics.model.opt.timestep)
  fine = dt / fine_factor
  rng = np.random.default_rng(seed)
  actions = {
      'reference gait': evaluation.record_actions(
          gait.GaitEquation(*gait.REFERENCE_GAIT), steps),
      'uniform random': rng.uniform(-1.5, 1.5, size=(steps, 8)),
      'bang-bang random': 1.5 * rng.choice([-1.0, 1.0], size=(steps, 8)),
  }
  rows = {}
  skip = min(100, steps // 4)  # the start-up transient, at most 100 steps.
  for name, sequence in actions.items():
    for timestep in (dt, fine):
      rows[(name, timestep)] = measure(replay(sequence), steps, timestep,
                                       skip=skip)
  gaits = sample_table1_gaits(n_gaits, seed)
  speed = {timestep: [measure(gait.GaitEquation(*g), steps // 2, timestep,
                              skip=steps // 8).velocity for g in gaits]
           for timestep in (dt, fine)}
  return dict(rows=rows, rank_correlation=_rank_correlation(
      speed[dt], speed[fine]), gaits=gaits, speeds=speed, dt=dt,
              fine_factor=fine_factor)


def format_report(result: dict) -> str:
  lines = ['| actions | dt (ms) | v (m/s) | P (W) | wheel slip | wheels down '
           '(of 18) | max lift (mm) |', '|---|---|---|---|---|---|---|']
  for (name, timestep), s in result['rows'].items():
    lines.append(f'| {name} | {timestep * 1e3:g} | {s.velocity:.3f} | '
                 f'{s.power:.2f} | {s.slip:.1%} | {s.grounded_wheels:.1f} | '
                 f'{s.max_lift * 1e3:.1f} |')
  lines.append('')
  lines.append(f'Spearman rank correlation of speed over '
               f'{len(result["gaits"])} Table-1 gaits (closed loop), dt '
               f'{result["dt"] * 1e3:g} ms vs {result["fine_factor"]}x '
               f'finer: {result["rank_correlation"]:.3f}')
  return '\n'.join(lines)

