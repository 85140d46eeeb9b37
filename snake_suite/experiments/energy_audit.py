"""Where a gait's power goes, against the power floor's assumptions.

`energy.power_floor` bounds the mean actuator power of any gait from below
for Coulomb contacts and equal wheel loads (docs/energy.md, "The power
floor"). A controller measured below it (PPO's training seed 2 at
0.20-0.25 m/s) means one assumption fails in the simulator. This audit
runs one episode and reads, at every control step, from a copy of the
state on which `mj_forward` recomputes the constraint forces (the
environment's own data holds the positions of the next step's first
substep beside the forces of the last one):

* the wheel dampers' dissipation, sum c omega^2, against the floor's
  rolling term;
* the wheel-floor contacts' friction dissipation, -f_t . v_t (v_t the
  wheel's contact point velocity in the contact's tangent plane);
* while a wheel slides (|v_t| > 1 mm/s): |f_t| / (mu f_n), which Coulomb's
  law holds at 1 and MuJoCo's soft contacts may keep below it (creep);
* each wheel's mean normal load against m g / n_wheels.

The figures are samples at the control steps (not the substeps that the
task's power averages over), so the dissipation terms need not add up to
the power exactly.
"""

from __future__ import annotations

import dataclasses
from typing import Callable

import mujoco
import numpy as np
import pandas as pd

from snake_suite import suite
from snake_suite.physics import energy
from snake_suite.protocol import evaluation, intervals, replicates

__all__ = ['EnergyAudit', 'audit', 'audit_replicates', 'format_audit',
           'format_replicates']

SLIDING_MPS = 1e-3  # a contact point moving faster than this slides.


@dataclasses.dataclass(frozen=True)
class EnergyAudit:
  """One episode's power budget (W) and contact figures; see module doc."""

  target_velocity: float
  velocity: float
  power: float
  floor: float
  floor_rolling: float
  floor_sliding: float
  damper: float
  contact_friction: float
  sliding_force_ratio_mean: float
  sliding_force_ratio_p10: float
  sliding_force_ratio_median: float
  load_min_over_equal: float
  load_max_over_equal: float
  load_total_over_weight: float
  """Sum of the wheels' mean loads over m g: 1 within the bounce, a check
  that the forces read belong to the state read."""


def _wheel_contacts(model, data, wheel_geoms: frozenset[int]):
  """(contact index, wheel geom, sign of the force on the wheel) of every
  wheel-floor contact."""
  for i in range(data.ncon):
    contact = data.contact[i]
    g1, g2 = int(contact.geom1), int(contact.geom2)
    if g1 in wheel_geoms and model.geom_bodyid[g2] == 0:
      yield i, g1, -1.0  # the force returned acts on geom2.
    elif g2 in wheel_geoms and model.geom_bodyid[g1] == 0:
      yield i, g2, 1.0


def audit(policy: Callable, target_velocity: float,
          steps: int = evaluation.EPISODE_STEPS,
          skip: int = evaluation.SKIP_STEPS,
          seed: int = replicates.REPORT_SEED) -> EnergyAudit:
  """Runs one protocol episode of `policy` (report replicate `seed`) and
  audits it (module doc)."""
  evaluation.check_protocol(steps, skip)
  env = suite.load('snake', 'track_velocity', task_kwargs=dict(
      replicates.REPORT.task_kwargs({'target_velocity': target_velocity,
                                     'episode_steps': steps}), random=seed))
  timestep = env.reset()
  physics, task = env.physics, env.task
  model = physics.model.ptr
  wheel_geoms = frozenset(int(physics.bind(g).element_id)
                          for g in task.snake.wheel_geoms)
  wheel_index = {g: k for k, g in enumerate(sorted(wheel_geoms))}
  dofs = np.array([model.jnt_dofadr[physics.bind(j).element_id]
                   for j in task.snake.wheel_joints])
  scratch = mujoco.MjData(model)
  velocity, power, damper, friction = [], [], [], []
  ratios, loads = [], np.zeros(len(wheel_geoms))
  force, point = np.zeros(6), np.zeros(6)
  for step in range(steps):
    timestep = env.step(policy(timestep))
    if step < skip:
      continue
    velocity.append(task.last_velocity)
    power.append(task.last_power)
    mujoco.mj_copyData(scratch, model, physics.data.ptr)
    mujoco.mj_forward(model, scratch)
    w = scratch.qvel[dofs]
    damper.append(float((model.dof_damping[dofs] * w * w).sum()))
    dissipated = 0.0
    for i, geom, sign in _wheel_contacts(model, scratch, wheel_geoms):
      contact = scratch.contact[i]
      mujoco.mj_contactForce(model, scratch, i, force)
      mujoco.mj_objectVelocity(model, scratch, mujoco.mjtObj.mjOBJ_GEOM,
                               geom, point, 0)
      v = point[3:] + np.cross(point[:3],
                               contact.pos - scratch.geom_xpos[geom])
      tangent = contact.frame.reshape(3, 3)[1:] @ v
      f_t = sign * force[1:3]  # on the wheel, in the tangent axes.
      dissipated -= float(f_t @ tangent)
      loads[wheel_index[geom]] += force[0]
      if np.linalg.norm(tangent) > SLIDING_MPS and force[0] > 0:
        ratios.append(np.linalg.norm(force[1:3]) /
                      (contact.friction[0] * force[0]))
    friction.append(dissipated)
  constants = evaluation.protocol_constants(env)
  env.close()
  v = float(np.mean(velocity))
  a_star = energy.rolling_limit_speed(
      constants.wheel_damping, constants.wheel_radius_m,
      constants.normal_force_n, constants.friction)
  rolling = constants.n_wheels * constants.wheel_damping * (
      min(v, a_star) / constants.wheel_radius_m) ** 2
  equal = constants.normal_force_n * len(velocity)
  ratios = np.asarray(ratios) if ratios else np.full(1, np.nan)
  return EnergyAudit(
      target_velocity=float(target_velocity), velocity=v,
      power=float(np.mean(power)), floor=float(constants.power_floor(v)),
      floor_rolling=float(rolling),
      floor_sliding=float(constants.power_floor(v)) - float(rolling),
      damper=float(np.mean(damper)), contact_friction=float(np.mean(friction)),
      sliding_force_ratio_mean=float(np.mean(ratios)),
      sliding_force_ratio_p10=float(np.percentile(ratios, 10)),
      sliding_force_ratio_median=float(np.median(ratios)),
      load_min_over_equal=float(loads.min() / equal),
      load_max_over_equal=float(loads.max() / equal),
      load_total_over_weight=float(loads.sum() / (equal * len(loads))))


def format_audit(name: str, a: EnergyAudit) -> str:
  """A few lines for the terminal and the docs."""
  return (
      f'{name} at v_t = {a.target_velocity:.3f} m/s: v = {a.velocity:.4f} '
      f'm/s, P = {a.power:.2f} W, P_floor = {a.floor:.2f} W '
      f'(rolling {a.floor_rolling:.2f} + sliding {a.floor_sliding:.2f}), '
      f'P / P_floor = {a.power / a.floor:.3f}\n'
      f'  wheel dampers {a.damper:.2f} W, wheel-floor friction '
      f'{a.contact_friction:.2f} W (sampled at the control steps)\n'
      f'  sliding contacts: |f_t| / (mu f_n) mean '
      f'{a.sliding_force_ratio_mean:.3f}, median '
      f'{a.sliding_force_ratio_median:.3f}, 10th percentile '
      f'{a.sliding_force_ratio_p10:.3f} (Coulomb: 1)\n'
      f'  wheel loads: {a.load_min_over_equal:.2f}-'
      f'{a.load_max_over_equal:.2f} x m g / n_wheels (all together '
      f'{a.load_total_over_weight:.3f} x m g)')


def audit_replicates(make_policy: Callable[[], Callable], target_velocity: float,
                     k: int = replicates.REPORT.k,
                     steps: int = evaluation.EPISODE_STEPS,
                     skip: int = evaluation.SKIP_STEPS) -> pd.DataFrame:
  """`audit` of the protocol's first k report replicates (a fresh policy
  each): one row per replicate, so that every figure carries an interval
  (one chaotic episode is no evidence)."""
  rows = []
  for r in range(k):
    a = audit(make_policy(), target_velocity, steps, skip,
              seed=replicates.REPORT_SEED + r)
    rows.append({'replicate': r, **dataclasses.asdict(a)})
  return pd.DataFrame(rows)


# The figures `format_replicates` prints, with their digits.
_FIGURES = (('velocity', 4), ('power', 2), ('p_over_floor', 3),
            ('damper', 2), ('floor_rolling', 2), ('contact_friction', 2),
            ('sliding_force_ratio_mean', 3), ('sliding_force_ratio_p10', 3),
            ('load_min_over_equal', 2), ('load_max_over_equal', 2))


def format_replicates(name: str, table: pd.DataFrame) -> str:
  """Mean [95 % CI] over the replicates of each figure."""
  table = table.assign(p_over_floor=table['power'] / table['floor'])
  lines = [f"{name} at v_t = {table['target_velocity'].iloc[0]:.3f} m/s, "
           f'{len(table)} report replicates, mean [95 % CI]:']
  for figure, digits in _FIGURES:
    lines.append(f'  {figure}: ' + intervals.mean_interval(
        table[figure]).format(digits))
  return '\n'.join(lines)
