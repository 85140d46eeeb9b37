"""The batched engine agrees with the dm_env engine, and flags divergence."""

import numpy as np
import pandas as pd
import pytest

from snake_suite.agents import GaitEquation, gait, gait_engine
from snake_suite.protocol import evaluation, tables

STEPS, SKIP = 60, 10
SETS = pd.DataFrame(
    [(1.0, 0.2, 90.0, 60.0), (3.0, 0.4, 120.0, 180.0),
     (0.25, 0.1, 40.0, 40.0), (2.25, 0.3, 110.0, 80.0)],
    columns=list(gait.PARAMETER_COLUMNS.values()))
COMPARED = [c for c in evaluation.METRIC_COLUMNS if c != 'cot']


def _dm_env_rows(sets, convention='authors', task_kwargs=None, **kwargs):
  env = evaluation.make_environment(steps=STEPS, task_kwargs=task_kwargs)
  kwargs['task_kwargs'] = task_kwargs
  rows = []
  for params in sets.to_dict('records'):
    policy = GaitEquation.for_env(env, *params.values(),
                                  convention=convention,
                                  allow_out_of_range=True)
    result = evaluation.evaluate(policy, steps=STEPS, skip=SKIP, **kwargs)
    rows.append(result.as_row(gait_engine.CONTROLLER, **params,
                              convention=convention))
  return tables.results_table(
      rows, tuple(gait.PARAMETER_COLUMNS.values()) + ('convention',))


@pytest.mark.parametrize('convention, task_kwargs', [
    ('authors', None), ('paper', None), ('paper', {'preset': 'light'}),
    ('authors', {'actuator': 'torque'})])
def test_engines_agree_on_every_figure(convention, task_kwargs):
  sets = SETS if convention == 'authors' else SETS.assign(lambda_deg=60.0)
  with gait_engine.BatchedEngine(nthread=2, steps=STEPS, skip=SKIP, chunk_size=3,
                             convention=convention,
                             task_kwargs=task_kwargs) as engine:
    batch = engine.evaluate(sets)
  reference = _dm_env_rows(sets, convention, task_kwargs=task_kwargs)
  assert list(batch.columns) == list(reference.columns)
  np.testing.assert_allclose(batch[COMPARED].to_numpy(float),
                             reference[COMPARED].to_numpy(float), rtol=1e-9)
  # The figures tell the sets apart: matching rows, not a shared constant
  # (say all zeros), make the engines agree.
  assert not np.allclose(batch[COMPARED].to_numpy(float),
                         reference[COMPARED].iloc[::-1].to_numpy(float),
                         rtol=1e-3)
  assert not batch.diverged.any()
  pd.testing.assert_frame_equal(batch.drop(columns=COMPARED),
                                reference.drop(columns=COMPARED),
                                check_dtype=False)


def test_engines_agree_step_by_step():
  params = dict(omega=2.0, y=0.3, amplitude_deg=120.0, lambda_deg=80.0)
  with gait_engine.BatchedEngine(nthread=1, steps=STEPS, skip=SKIP) as engine:
    velocity, progress, joint_power, diverged, authors = engine.simulate(
        gait.check_parameters(*[np.array([v]) for v in params.values()]))
  env = evaluation.make_environment(steps=STEPS)
  policy, timestep = GaitEquation(**params), env.reset()
  for k in range(STEPS):
    timestep = env.step(policy(timestep))
    assert velocity[0, k] == pytest.approx(env.task.last_velocity,
                                           rel=1e-9, abs=1e-14)
    assert progress[0, k] == pytest.approx(env.task.last_head_progress,
                                           rel=1e-9, abs=1e-14)
    assert authors[0, k] == pytest.approx(env.task.last_authors_velocity,
                                          rel=1e-9, abs=1e-14)
    np.testing.assert_allclose(joint_power[0, k], env.task.last_joint_power,
                               rtol=1e-9, atol=1e-14)
  assert not diverged[0]
  # The engine steers as the task's closed loop does: the same gait blind
  # to its heading error (open loop) moves measurably otherwise.
  env = evaluation.make_environment(steps=STEPS)
  blind, timestep = GaitEquation(**params), env.reset()
  open_loop = []
  for k in range(STEPS):
    observation = dict(timestep.observation, heading_error=np.zeros(1))
    timestep = env.step(blind(timestep._replace(observation=observation)))
    open_loop.append(env.task.last_velocity)
  assert np.abs(velocity[0] - open_loop).max() > 1e-3  # m/s


def test_power_rises_with_amplitude_and_frequency():
  # Larger and faster joint swings cost more: a physical check of the
  # figures, independent of the dm_env engine.
  omegas, amplitudes = (0.5, 1.0, 2.0), (40.0, 80.0, 120.0)
  sets = pd.DataFrame([(w, 0.2, a, 120.0) for w in omegas
                       for a in amplitudes], columns=SETS.columns)
  with gait_engine.BatchedEngine(nthread=2, steps=STEPS, skip=SKIP) as engine:
    power = engine.evaluate(sets).power_w.to_numpy().reshape(3, 3)
  assert (np.diff(power, axis=1) > 0).all()  # amplitude, per omega.
  assert (np.diff(power, axis=0) > 0).all()  # omega, per amplitude.
  assert power[0, 0] > 0.5  # W: the servos work even for the gentlest.


def test_results_do_not_depend_on_threads_or_chunks():
  kwargs = dict(steps=STEPS, skip=SKIP)
  with gait_engine.BatchedEngine(nthread=1, chunk_size=2, **kwargs) as single, \
      gait_engine.BatchedEngine(nthread=2, chunk_size=4, **kwargs) as double:
    pd.testing.assert_frame_equal(single.evaluate(SETS.iloc[::-1]),
                                  double.evaluate(SETS.iloc[::-1]))


def test_diverging_sets_are_flagged_not_fatal():
  # A stiff servo without force limit: Euler at 12.5 ms blows up for some
  # gaits but not for others.
  unstable = {'servo_kp': 2.5e3, 'force_limit': 1e9}
  sets = pd.DataFrame([(0.25, 0.1, 40.0, 40.0), (1.0, 0.2, 90.0, 60.0)],
                      columns=SETS.columns)
  with gait_engine.BatchedEngine(nthread=2, steps=40, skip=5,
                             task_kwargs=unstable) as engine:
    table = engine.evaluate(sets)
  assert table.diverged.tolist() == [True, False]
  assert np.isnan(table.loc[0, 'power_w'])
  assert np.isfinite(table.loc[1, 'power_w'])
  results = [evaluation.evaluate(GaitEquation(*row), steps=40, skip=5,
                                 task_kwargs=unstable)
             for row in sets.itertuples(index=False)]
  assert [r.diverged for r in results] == [True, False]  # as the env says.
  assert table.loc[1, 'power_w'] == pytest.approx(results[1].power_w,
                                                  rel=1e-9)


def test_engine_uses_the_environments_model_and_state():
  env = evaluation.make_environment(steps=STEPS)
  env.reset()
  with gait_engine.BatchedEngine(nthread=1, steps=STEPS, skip=SKIP) as engine:
    assert engine.n_substeps == 4
    assert engine.model.opt.timestep == env.physics.model.opt.timestep == (
        0.0125)
    nq = env.physics.model.nq
    np.testing.assert_array_equal(engine.initial_state[1:1 + nq],
                                  env.physics.data.qpos)


def test_bad_inputs_are_named():
  with gait_engine.BatchedEngine(nthread=1, steps=5, skip=0) as engine:
    with pytest.raises(ValueError, match='lambda_deg'):
      engine.evaluate({'omega': [1.0], 'y': [0.2], 'amplitude_deg': [90.0]})
    with pytest.raises(ValueError, match='amplitude_deg'):
      engine.evaluate(SETS.assign(amplitude_deg=250.0))
  with pytest.raises(ValueError, match='nthread'):
    gait_engine.BatchedEngine(nthread=0, steps=5, skip=0)
  with pytest.raises(ValueError, match='convention'):
    gait_engine.BatchedEngine(steps=5, skip=0, convention='printed')
  with gait_engine.BatchedEngine(nthread=1, steps=5, skip=0) as engine:
    pass
  with pytest.raises(RuntimeError, match='after close'):
    engine.simulate(gait.check_parameters(*[np.array([v]) for v in
                                            SETS.iloc[0]]))


@pytest.mark.parametrize('options', [
    {'mass_scale': (0.8, 1.2)}, {'floor_friction': (0.5, 1.0)},
    {'damaged_joints': [{'joint': 2, 'mode': 'locked', 'from_step': 5}]}])
def test_engine_refuses_options_it_would_get_wrong(options):
  with pytest.raises(ValueError, match='batched gait engine cannot run'):
    gait_engine.BatchedEngine(nthread=1, steps=20, skip=5,
                              task_kwargs=options)


def test_engine_takes_fixed_robot_variants():
  engine = gait_engine.BatchedEngine(
      nthread=1, steps=20, skip=5, task_kwargs={
          'floor_friction': 0.8,
          'damaged_joints': [{'joint': 2, 'mode': 'locked'}]})
  engine.close()
