"""The wheel-less snake against Hu et al., "The mechanics of slithering
locomotion" (PNAS 106, 10081, 2009): speed against friction anisotropy.

Hu et al. model a snake as a curve of prescribed shape whose every point
feels Coulomb friction of its weight, with one coefficient forward (mu_f),
one backward (mu_b) and one transverse (mu_t):

    f = -w [mu_t (u.n) n + (mu_f H(u.t) + mu_b (1 - H(u.t))) (u.t) t],

u the point's unit velocity, t the body's unit tangent (towards the head),
n the normal, H the step function. The rigid motion of the body follows from
the friction alone; their snakes are slow enough (small Froude number) for
inertia not to matter, so force and torque balance at every instant. They
report that the speed rises with mu_t / mu_f and measured, for milk snakes on
cloth, mu_f = 0.11, mu_b = 0.14 and mu_t = 0.20 (means; the values as
printed in the paper and restated in public re-implementations; the full
text could not be opened offline, and no data point of its figures is
used here).

What is compared. No published curve is digitised: the reference is their
model itself, re-implemented (`hu_model_speed`) and driven by the very body
shapes the MuJoCo snake made (its recorded joint angles and speeds), so that
the two differ only in the physics: MuJoCo's contacts and the snake's
inertia against Hu et al.'s friction law under quasi-static balance. The
sweep holds mu_t at their 0.20 and lowers mu_f = mu_t / ratio, with a slow
gait (omega = 0.5 pi rad/s, a 4 s period: Froude number L / (T^2 mu_t g)
about 0.1, the regime of their snakes), and mu_b = mu_f as MuJoCo has it;
a second curve uses their measured mu_b / mu_f = 0.14 / 0.11.
Checked: the model's speed at ratio 1 (isotropic friction) is ~0, as they
state; MuJoCo's should be too, and both should rise with the ratio.

`gait_grid` runs a small gait-equation grid on the wheel-less task and
`grid_table` sets its most efficient gaits beside the wheeled snake's.
"""

from __future__ import annotations

import itertools
import pathlib
from typing import Mapping, Sequence

import numpy as np
import pandas as pd

from snake_suite.agents import gait
from snake_suite.physics import energy
from snake_suite.protocol import envelope, evaluation, replicates, tables
from snake_suite.utils import fileio

__all__ = ['HU2009', 'VALIDATION_GAIT', 'BUDGETS', 'DOMAIN', 'TASK',
    'body_kinematics', 'hu_friction', 'quasi_static_motion',
    'hu_model_speed', 'run_episode', 'validate', 'plot_validation',
    'evaluate_gait', 'gait_grid', 'grid_table', 'format_grid_table']

# Hu et al. (2009): milk snakes on cloth, means of their friction tests.
HU2009 = {'mu_f': 0.11, 'mu_b': 0.14, 'mu_t': 0.20}
# omega (pi rad/s), y, A (deg), lambda (deg): a slow, well-bent gait.
VALIDATION_GAIT = (0.5, 0.2, 60.0, 60.0)
DOMAIN, TASK = 'snake', 'track_velocity_wheelless'
# ratios mu_t / mu_f, episode steps, skipped steps, the model's points per
# module and substeps per control step, and the gait grid.
BUDGETS = {
    'tiny': dict(ratios=(1.0, 5.0), steps=40, skip=20, points=3, substeps=2,
                 grid={'omega': (0.5,), 'amplitude_deg': (60.0,),
                       'lambda_deg': (60.0, 120.0)}, grid_steps=(40, 20)),
    'small': dict(ratios=(1.0, 1.5, 1.82, 3.0, 10.0), steps=400, skip=200,
                  points=4, substeps=3,
                  grid={'omega': (0.5, 1.0, 2.0), 'amplitude_deg': (40.0, 80.0),
                        'lambda_deg': (60.0, 120.0)},
                  grid_steps=(evaluation.EPISODE_STEPS,
                              evaluation.SKIP_STEPS)),
    'default': dict(ratios=(1.0, 1.5, 1.82, 3.0, 5.0, 10.0, 20.0),
                    steps=600, skip=200, points=6, substeps=5,
                    grid={'omega': (0.5, 1.0, 1.5, 2.0),
                          'amplitude_deg': (40.0, 80.0, 120.0),
                          'lambda_deg': (40.0, 80.0, 120.0, 160.0)},
                    grid_steps=(evaluation.EPISODE_STEPS,
                                evaluation.SKIP_STEPS)),
}
# m/s: regularisations of the unit velocity, from nearly viscous (where
# the balance has one smooth solution) down to nearly Coulomb; each solve
# starts from the previous one.
_SLIPS = (10.0, 3.0, 1.0, 0.3, 0.1, 0.03, 0.01, 0.003, 0.001)


def _check_budget(budget: str) -> dict:
  if budget not in BUDGETS:
    raise ValueError(f'budget must be one of {sorted(BUDGETS)}, got '
                     f'{budget!r}.')
  return BUDGETS[budget]


# --- Hu et al.'s model on a chain of rigid modules -------------------------

def _rotate(angle: np.ndarray, vector: np.ndarray) -> np.ndarray:
  """Planar rotation of `vector` (..., 2) by `angle` (...)."""
  c, s = np.cos(angle), np.sin(angle)
  return np.stack([c * vector[..., 0] - s * vector[..., 1],
                   s * vector[..., 0] + c * vector[..., 1]], axis=-1)


def _perp(vector: np.ndarray) -> np.ndarray:
  """z x vector: the vector turned by +90 deg."""
  return np.stack([-vector[..., 1], vector[..., 0]], axis=-1)


def body_kinematics(q: np.ndarray, qdot: np.ndarray, module_length: float,
                    points: int):
  """Points along the modules, in the head module's frame.

  The head's frame sits at its front end, x forward; module i hangs from
  module i - 1 at (-module_length, 0), turned by joint angle q_i (the
  snake's MJCF). Each module carries `points` equally spaced points.

  Args:
    q, qdot: Joint angles (rad) and speeds (rad/s), head joint first.
    module_length: Joint-to-joint pitch, m.
    points: Points per module.

  Returns:
    (positions, tangents, shape velocities), each (modules * points, 2):
    the tangents point towards the head; the velocities are those of the
    shape change alone (the head frame held still).
  """
  q, qdot = np.asarray(q, float), np.asarray(qdot, float)
  angle = np.concatenate([[0.0], np.cumsum(q)])
  rate = np.concatenate([[0.0], np.cumsum(qdot)])
  back = np.array([-module_length, 0.0])
  origin, velocity = [np.zeros(2)], [np.zeros(2)]
  for i in range(1, len(angle)):
    arm = _rotate(angle[i - 1], back)
    origin.append(origin[-1] + arm)
    velocity.append(velocity[-1] + rate[i - 1] * _perp(arm))
  origin, velocity = np.array(origin), np.array(velocity)
  s = (np.arange(points) + 0.5) / points * module_length
  local = np.stack([-s, np.zeros_like(s)], axis=-1)  # (points, 2)
  arms = _rotate(angle[:, None], local[None])  # (modules, points, 2)
  positions = origin[:, None] + arms
  shape_velocity = velocity[:, None] + rate[:, None, None] * _perp(arms)
  tangents = np.broadcast_to(np.stack([np.cos(angle), np.sin(angle)],
                                      axis=-1)[:, None], arms.shape)
  return (positions.reshape(-1, 2), tangents.reshape(-1, 2),
          shape_velocity.reshape(-1, 2))


def hu_friction(velocity: np.ndarray, tangents: np.ndarray, mu_f: float,
                mu_t: float, mu_b: float | None = None,
                slip: float = _SLIPS[-1], law: str = 'hu') -> np.ndarray:
  """Friction per unit weight at each point, (n, 2).

  ``law='hu'``: Hu et al.'s, (mu_axial cos, mu_t sin) of the slip angle.
  ``'max_dissipation'``: the same ellipse of semi-axes mu_axial, mu_t,
  at its point of greatest dissipation (classical anisotropic Coulomb).
  MuJoCo's elliptic cone lands between the two (module doc of
  `snake_suite.tasks.wheelless`). The unit velocity is regularised (u /
  sqrt(|u|^2 + slip^2)) so that a point at rest feels no force and
  Newton's method sees a smooth function.
  """
  mu_b = mu_f if mu_b is None else mu_b
  normals = _perp(tangents)
  along = (velocity * tangents).sum(-1, keepdims=True)
  across = (velocity * normals).sum(-1, keepdims=True)
  mu_axial = np.where(along > 0, mu_f, mu_b)
  if law == 'max_dissipation':
    # The point of the same ellipse that dissipates most: the force's
    # components scale with mu^2 times the velocity's.
    norm = np.sqrt((mu_axial * along) ** 2 + (mu_t * across) ** 2 +
                   (mu_t * slip) ** 2)
    return -(mu_t ** 2 * across * normals +
             mu_axial ** 2 * along * tangents) / norm
  speed = np.sqrt(along ** 2 + across ** 2 + slip ** 2)
  return -(mu_t * across * normals + mu_axial * along * tangents) / speed


def _residual(motion: np.ndarray, positions, tangents, shape_velocity,
              mu_f, mu_t, mu_b, slip: float = _SLIPS[-1],
              law: str = 'hu') -> np.ndarray:
  """Net force and torque (per unit weight) for head-frame motion."""
  velocity = motion[:2] + motion[2] * _perp(positions) + shape_velocity
  force = hu_friction(velocity, tangents, mu_f, mu_t, mu_b, slip, law)
  torque = positions[:, 0] * force[:, 1] - positions[:, 1] * force[:, 0]
  n = len(positions)
  # The torque over the body's extent: all three residuals in one unit.
  extent = max(float(np.abs(positions).max()), 1e-9)
  return np.array([force[:, 0].sum() / n, force[:, 1].sum() / n,
                   torque.sum() / (n * extent)])


def quasi_static_motion(positions, tangents, shape_velocity, mu_f: float,
                        mu_t: float, mu_b: float | None = None,
                        guess: np.ndarray | None = None,
                        iterations: int = 50, law: str = 'hu') -> np.ndarray:
  """The head frame's (v_x, v_y, omega) that balances friction.

  Newton's method with a finite-difference Jacobian and a halving line
  search on the residual's norm, continued from a nearly viscous
  regularisation down to a nearly Coulomb one (`_SLIPS`); started from
  `guess` (the previous instant's solution) or rest, whichever balances
  better. Three unknowns, so cheap.
  """
  x = np.zeros(3)
  if guess is not None:
    args = (positions, tangents, shape_velocity, mu_f, mu_t, mu_b, _SLIPS[0],
            law)
    if (np.linalg.norm(_residual(np.asarray(guess, float), *args)) <
        np.linalg.norm(_residual(x, *args))):
      x = np.array(guess, dtype=float)
  for slip in _SLIPS:
    x = _newton(x, (positions, tangents, shape_velocity, mu_f, mu_t, mu_b,
                    slip, law), iterations)
  return x


def _newton(x: np.ndarray, args: tuple, iterations: int,
            residual=None) -> np.ndarray:
  """Damped Newton on `residual(x, *args)` (default `_residual`)."""
  residual = residual or _residual
  r = residual(x, *args)
  for _ in range(iterations):
    if np.abs(r).max() < 1e-10:
      break
    jacobian = np.empty((3, 3))
    h = 1e-6
    for k in range(3):
      step = np.zeros(3)
      step[k] = h
      jacobian[:, k] = (residual(x + step, *args) - r) / h
    try:
      dx = np.linalg.solve(jacobian, -r)
    except np.linalg.LinAlgError:
      dx = np.linalg.lstsq(jacobian, -r, rcond=None)[0]
    # A trust region: Coulomb friction saturates, so far from the solution
    # the residual flattens out and a full step can run off.
    scale = min(1.0, 2.0 * (np.linalg.norm(x) + 0.1) /
                max(np.linalg.norm(dx), 1e-300))
    while scale > 1e-4:
      trial = x + scale * dx
      r_trial = residual(trial, *args)
      if np.linalg.norm(r_trial) < np.linalg.norm(r):
        x, r = trial, r_trial
        break
      scale /= 2
    else:
      break
  return x


def _inertial_residual(motion, positions, tangents, shape_velocity, mu_f,
                       mu_t, mu_b, slip, pose, dt, before, law):
  """Backward-Euler momentum balance of the shape under friction.

  Momentum and angular momentum (about the world origin) of equal point
  masses, per unit weight and gravity: their change over `dt` from `before`
  must equal the friction force and torque at the new velocity.
  """
  momentum, angular, force, torque = _momenta(
      motion, positions, tangents, shape_velocity, mu_f, mu_t, mu_b, slip,
      pose, law)
  extent = max(float(np.abs(positions).max()), 1e-9)
  g = energy.GRAVITY
  return np.array([*(((momentum - before[0]) / (g * dt)) - force),
                   (((angular - before[1]) / (g * dt)) - torque) / extent])


def _momenta(motion, positions, tangents, shape_velocity, mu_f, mu_t, mu_b,
             slip, pose, law='hu'):
  """World momentum, angular momentum, friction force and torque, per
  unit mass (momenta) and unit weight (forces), means over the points."""
  local = motion[:2] + motion[2] * _perp(positions) + shape_velocity
  velocity = _rotate(pose[2], local)
  where = pose[:2] + _rotate(pose[2], positions)
  force = _rotate(pose[2], hu_friction(local, tangents, mu_f, mu_t, mu_b,
                                       slip, law))
  cross = lambda a, b: a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]  # noqa: E731
  return (velocity.mean(0), cross(where, velocity).mean(),
          force.mean(0), cross(where, force).mean())


def hu_model_speed(q: np.ndarray, qdot: np.ndarray, dt: float,
                   module_length: float, mu_f: float, mu_t: float,
                   mu_b: float | None = None, points: int = 8,
                   inertia: bool = True, substeps: int = 5,
                   law: str = 'hu') -> float:
  """Hu et al.'s model's speed for a recorded shape history, m/s.

  The shape is prescribed (joint angles and speeds, linearly interpolated
  between rows); the rigid motion follows from the friction, either with
  the body's inertia (their equations of motion, backward Euler over
  `substeps` per row) or, with ``inertia=False``, from force and torque
  balance at every instant (their small-Froude-number limit).

  Args:
    q, qdot: Joint angles and speeds, (steps, joints), one row per `dt`.
    dt: Time between rows, s.
    module_length: Module pitch, m.
    mu_f, mu_t, mu_b: Friction coefficients (mu_b None: mu_f).
    points: Points per module (equal masses: uniform weight, as theirs).
    inertia: Keep the inertial terms.
    substeps: Integration steps per row (inertia only).
    law: The friction law of `hu_friction`.

  Returns:
    The centre of mass's net displacement over the history, divided by its
    duration.
  """
  q, qdot = np.asarray(q, float), np.asarray(qdot, float)
  pose = np.zeros(3)  # head frame in the world: x, y, heading.
  shape = body_kinematics(q[0], qdot[0], module_length, points)
  motion = quasi_static_motion(*shape, mu_f, mu_t, mu_b, law=law)
  start = pose[:2] + _rotate(pose[2], shape[0].mean(0))
  h = dt / substeps if inertia else dt
  for k in range(1, len(q)):
    for j in range(1, (substeps if inertia else 1) + 1):
      # Advance the pose with the current motion (midpoint heading).
      heading = pose[2] + 0.5 * motion[2] * h
      before = _momenta(motion, *shape, mu_f, mu_t, mu_b, _SLIPS[-1],
                        pose, law)[:2]
      pose = np.array([*(pose[:2] + _rotate(heading, motion[:2]) * h),
                       pose[2] + motion[2] * h])
      a = j / substeps if inertia else 1.0
      shape = body_kinematics((1 - a) * q[k - 1] + a * q[k],
                              (1 - a) * qdot[k - 1] + a * qdot[k],
                              module_length, points)
      if not inertia:
        motion = quasi_static_motion(*shape, mu_f, mu_t, mu_b, motion,
                                     law=law)
        continue
      for slip in _SLIPS[-4:]:
        motion = _newton(motion, (*shape, mu_f, mu_t, mu_b, slip, pose, h,
                                  before, law), 50, _inertial_residual)
  end = pose[:2] + _rotate(pose[2], shape[0].mean(0))
  return float(np.linalg.norm(end - start) / (dt * max(len(q) - 1, 1)))


# --- MuJoCo episodes ---------------------------------------------------------

def run_episode(ratio: float, steps: int, skip: int, seed: int = 0,
                lateral_friction: float = HU2009['mu_t'],
                params: Sequence[float] = VALIDATION_GAIT,
                task_kwargs: Mapping | None = None) -> dict:
  """One closed-loop gait episode on the wheel-less task at mu_t / mu_f
  (`task_kwargs`: more task options, e.g. a replicate's perturbation).

  Returns:
    speed_mps (net centre-of-mass displacement over the window / time),
    velocity_mps (the protocol's mean progress velocity), power_w, and the
    window's joint angles `q` and speeds `qdot`, (steps - skip, joints).
  """
  env = evaluation.make_environment(
      None, steps, seed, {**(task_kwargs or {}),
                          'axial_friction': lateral_friction / ratio,
                          'lateral_friction': lateral_friction},
      DOMAIN, TASK)
  policy = gait.GaitEquation.for_env(env, *params)
  task = env.task
  timestep = env.reset()  # compiles the physics: bind after it.
  adr = int(env.physics.bind(task.snake.mjcf_model.sensor.subtreecom[0]).adr)
  com, q, qdot, velocity, power = [], [], [], [], []
  for _ in range(steps):
    timestep = env.step(policy(timestep))
    com.append(env.physics.data.sensordata[adr:adr + 2].copy())
    q.append(timestep.observation['snake/joints_pos'].copy())
    qdot.append(timestep.observation['snake/joints_vel'].copy())
    velocity.append(task.last_velocity)
    power.append(task.last_power)
  com = np.array(com[skip - 1:]) if skip else np.array(com)
  window = task.control_timestep * (len(com) - 1)
  return {'speed_mps': float(np.linalg.norm(com[-1] - com[0]) / window),
          'velocity_mps': float(np.mean(velocity[skip:])),
          'power_w': float(np.mean(power[skip:])),
          'q': np.array(q[skip - 1:] if skip else q),
          'qdot': np.array(qdot[skip - 1:] if skip else qdot),
          'dt': task.control_timestep,
          'module_length': task.snake.config.module_length}


def validate(out_path: str | pathlib.Path, budget: str = 'default',
             seed: int = 0, report: replicates.Replicates | None = None
             ) -> pd.DataFrame:
  """Sweeps mu_t / mu_f on MuJoCo and Hu et al.'s model; writes the figure.

  Args:
    out_path: The figure (.png or .svg), written atomically; a CSV of the
      table is written beside it (same name, .csv).
    budget: A key of `BUDGETS` ('tiny' for tests, seconds; 'default' a
      few minutes on one core).
    seed: Environment seed (of the one episode per ratio, without
      `report`).
    report: Replicates: K episodes per ratio from its perturbed starts
      (seed column: the replicate's), each compared with the model run on
      its own joint trajectory; the figure shows their means.

  Returns:
    One row per ratio (and replicate): the ratio, mu_f, mu_t, the seed,
    MuJoCo's speed, progress velocity and power, Hu et al.'s model's speed
    (with inertia) with mu_b = mu_f and with their measured mu_b / mu_f,
    and the same model with the maximal-dissipation friction law.

  Raises:
    ValueError: An unknown budget.
  """
  settings = _check_budget(budget)
  mu_t = HU2009['mu_t']
  asymmetry = HU2009['mu_b'] / HU2009['mu_f']
  rows = []
  seeds = (seed,) if report is None else report.seeds
  kwargs = None if report is None else report.task_kwargs()
  for ratio, seed in itertools.product(settings['ratios'], seeds):
    run = run_episode(ratio, settings['steps'], settings['skip'], seed,
                      mu_t, task_kwargs=kwargs)
    mu_f = mu_t / ratio
    model = [hu_model_speed(run['q'], run['qdot'], run['dt'],
                            run['module_length'], mu_f, mu_t, mu_b,
                            settings['points'],
                            substeps=settings['substeps'], law=law)
             for mu_b, law in ((mu_f, 'hu'), (mu_f * asymmetry, 'hu'),
                               (mu_f, 'max_dissipation'))]
    rows.append({'friction_ratio': ratio, 'mu_f': mu_f, 'mu_t': mu_t,
                 'seed': seed, 'mujoco_speed_mps': run['speed_mps'],
                 'mujoco_velocity_mps': run['velocity_mps'],
                 'mujoco_power_w': run['power_w'],
                 'hu_model_speed_mps': model[0],
                 'hu_model_speed_mu_b_mps': model[1],
                 'max_dissipation_speed_mps': model[2]})
  table = pd.DataFrame(rows)
  out_path = pathlib.Path(out_path)
  plot_validation(table.groupby('friction_ratio', as_index=False,
                                sort=False).mean(numeric_only=True), out_path)
  tables.write_table(table, out_path.with_suffix('.csv'))
  return table


def plot_validation(table: pd.DataFrame, out_path: str | pathlib.Path
                    ) -> None:
  """Speed against mu_t / mu_f: MuJoCo and Hu et al.'s model (atomic)."""
  # Local: pyplot only for this figure, imported after choosing the
  # headless Agg backend (the rest of the module needs no matplotlib).
  import matplotlib
  matplotlib.use('Agg')
  from matplotlib import pyplot as plt
  fig, ax = plt.subplots(figsize=(6.4, 4.2))
  x = table['friction_ratio']
  ax.plot(x, table['mujoco_speed_mps'], 'o-', color='tab:blue',
          label='MuJoCo, wheel-less snake (contact pairs, elliptic cone)')
  ax.plot(x, table['hu_model_speed_mps'], 's--', color='tab:orange',
          label='Hu et al. 2009 model on the same shapes, '
                r'$\mu_b=\mu_f$')
  ax.plot(x, table['hu_model_speed_mu_b_mps'], '^:', color='tab:green',
          label=r'the same, their measured $\mu_b/\mu_f = 0.14/0.11$')
  ax.plot(x, table['max_dissipation_speed_mps'], 'v-.', color='tab:red',
          label='the same shapes, maximal-dissipation friction (same '
                'ellipse)')
  measured = HU2009['mu_t'] / HU2009['mu_f']
  ax.axvline(measured, color='grey', lw=0.8)
  ax.text(measured, ax.get_ylim()[1], r' snakes on cloth (Hu et al.)',
          va='top', fontsize=8, color='grey')
  ax.axhline(0.0, color='black', lw=0.5)
  ax.set_xscale('log')
  ax.set_xlabel(r'friction ratio $\mu_t/\mu_f$ ($\mu_t$ = 0.20)')
  ax.set_ylabel('centre-of-mass speed (m/s)')
  ax.set_title(f'Slithering speed against friction anisotropy (gait '
               f'{VALIDATION_GAIT})', fontsize=9)
  ax.legend(fontsize=7, loc='lower right')
  fig.tight_layout()
  out_path = pathlib.Path(out_path)
  with fileio.atomic_path(out_path) as tmp:
    fig.savefig(tmp, format=out_path.suffix.lstrip('.') or 'png', dpi=120)
  plt.close(fig)


# --- A gait-equation grid on the wheel-less task ---------------------------

def evaluate_gait(params: Sequence[float], steps: int, skip: int,
                  seed: int = 0, task_kwargs: Mapping | None = None
                  ) -> dict:
  """The protocol's figures for one gait on the wheel-less task.

  `evaluation.evaluate` itself: its protocol constants give a snake
  without wheels the sliding power floor (`wheelless.sliding_power_floor`).
  """
  result = evaluation.evaluate(gait.GaitEquation(*params), None, steps, skip,
                               seed, task_kwargs, DOMAIN, TASK)
  row = result.as_row()
  figures = evaluation.metric_columns(len(result.power_profile_w))
  return {**dict(zip(gait.PARAMETERS, map(float, params))),
          **{k: row[k] for k in figures}, 'diverged': result.diverged}


def gait_grid(budget: str = 'small', y: float = 0.2, seed: int = 0,
              task_kwargs: Mapping | None = None,
              report: replicates.Replicates | None = None) -> pd.DataFrame:
  """The budget's grid over (omega, A, lambda) at fixed y, one row per set
  (one episode, `seed`) or, with `report`, per set and replicate (`seed`
  column: the replicate's).

  Raises:
    ValueError: An unknown budget.
  """
  settings = _check_budget(budget)
  grid = settings['grid']
  steps, skip = settings['grid_steps']  # the protocol's, but for 'tiny'.
  seeds = (seed,) if report is None else report.seeds
  kwargs = task_kwargs if report is None else report.task_kwargs(
      task_kwargs)
  rows = [{**evaluate_gait((omega, y, amplitude, lam), steps, skip, seed,
                           kwargs), 'seed': seed}
          for omega, amplitude, lam in itertools.product(
              grid['omega'], grid['amplitude_deg'], grid['lambda_deg'])
          for seed in seeds]
  return pd.DataFrame(rows)


def grid_table(results: pd.DataFrame, bins: int = 8,
               wheeled: pd.DataFrame | None = None) -> pd.DataFrame:
  """The grid's most efficient gaits beside the wheeled snake's.

  The wheel-less lower envelope (least power per velocity bin), each row
  with the wheeled snake's gait envelope interpolated at the same velocity
  (NaN outside its range) and both power floors. Where `results` holds
  replicates (several rows per set), each set is its means first, and the
  rows keep each figure's 95 % interval (`<figure>_ci_low`, `_ci_high`).

  Args:
    results: `gait_grid` rows.
    bins: Velocity bins of the wheel-less envelope.
    wheeled: The wheeled envelope (velocity_mps, power_w); default the
      shipped one (`envelope.default_envelope`).
  """
  if results.duplicated(list(gait.PARAMETERS)).any():
    results = replicates.summarise_table(
        results, list(gait.PARAMETERS), ('velocity_mps', 'power_w',
                                          'p_over_floor'))
  # Gaits that progress (0.01 m/s at least), as the comparison's targets.
  best = envelope.lower_envelope(
      results[results['velocity_mps'] >= 0.01], bins=bins)
  wheeled = envelope.default_envelope() if wheeled is None else wheeled
  constants = evaluation.protocol_constants(evaluation.make_environment())
  v = best['velocity_mps'].to_numpy(dtype=float)
  table = pd.DataFrame({
      'velocity_mps': v,
      'wheelless_power_w': best['power_w'].to_numpy(dtype=float),
      'wheelless_p_over_floor': best['p_over_floor'].to_numpy(dtype=float),
      'wheeled_power_w': envelope.envelope_power_at(v, wheeled),
      'omega': best['omega'].to_numpy(), 'y': best['y'].to_numpy(),
      'amplitude_deg': best['amplitude_deg'].to_numpy(),
      'lambda_deg': best['lambda_deg'].to_numpy()})
  for figure, name in (('velocity_mps', 'velocity_mps'),
                       ('power_w', 'wheelless_power_w'),
                       ('p_over_floor', 'wheelless_p_over_floor')):
    for end in ('ci_low', 'ci_high'):
      if f'{figure}_{end}' in best:
        table[f'{name}_{end}'] = best[f'{figure}_{end}'].to_numpy(float)
  with np.errstate(divide='ignore', invalid='ignore'):
    table['wheeled_p_over_floor'] = (table['wheeled_power_w'] /
                                     constants.power_floor(v))
  return table


def format_grid_table(table: pd.DataFrame) -> str:
  """`grid_table` as Markdown, in the comparison table's style."""
  lines = ['| v (m/s) | wheel-less best gait P (W) | wheel-less P / P_floor '
           '| wheeled best gait P (W) | wheeled P / P_floor | gait '
           '(omega, y, A, lambda) |', '|---|---|---|---|---|---|']
  for _, r in table.iterrows():
    wheeled = ('n/a' if not np.isfinite(r['wheeled_power_w'])
               else f'{r["wheeled_power_w"]:.1f}')
    wheeled_floor = ('n/a' if not np.isfinite(r['wheeled_p_over_floor'])
                     else f'{r["wheeled_p_over_floor"]:.2f}')
    lines.append(
        f'| {r["velocity_mps"]:.3f} | {r["wheelless_power_w"]:.1f} | '
        f'{r["wheelless_p_over_floor"]:.2f} | {wheeled} | {wheeled_floor} | '
        f'{r["omega"]:g}, {r["y"]:g}, {r["amplitude_deg"]:g}, '
        f'{r["lambda_deg"]:g} |')
  return '\n'.join(lines)
