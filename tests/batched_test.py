"""The batched engine agrees with the dm_env engine, and flags divergence."""

import numpy as np
import pandas as pd
import pytest

from snake_suite import batched
from snake_suite import evaluation
from snake_suite.agents import GaitEquation
from snake_suite.agents import gait

STEPS, SKIP = 60, 10
SETS = pd.DataFrame(
    [(1.0, 0.2, 90.0, 60.0), (3.0, 0.4, 180.0, 120.0),
     (0.25, 0.1, 40.0, 40.0), (2.25, 0.3, 130.0, 80.0)],
    columns=list(gait.PARAMETER_COLUMNS.values()))
UNSTABLE = {'physics_timestep': 0.05}  # one 50 ms substep per step.
COMPARED = evaluation.METRIC_COLUMNS


@pytest.fixture(scope='module')
def engine():
  with batched.BatchedEngine(nthread=2, steps=STEPS, skip=SKIP,
                             chunk_size=3) as e:
    yield e


def _dm_env_rows(sets, **kwargs):
  rows = []
  for params in sets.to_dict('records'):
    policy = GaitEquation(*params.values(), allow_out_of_range=True)
    result = evaluation.evaluate(policy, steps=STEPS, skip=SKIP, **kwargs)
    rows.append(result.as_row(batched.CONTROLLER, **params))
  return evaluation.results_table(rows, tuple(gait.PARAMETER_COLUMNS.values()))


def test_engines_agree_on_every_figure(engine):
  batch = engine.evaluate(SETS)
  reference = _dm_env_rows(SETS)
  assert list(batch.columns) == list(reference.columns)
  np.testing.assert_allclose(batch[list(COMPARED)].to_numpy(float),
                             reference[list(COMPARED)].to_numpy(float),
                             rtol=1e-6)
  assert (batch.velocity_mps > 0).all()  # real gaits, not all zeros.
  assert not batch.diverged.any()
  pd.testing.assert_frame_equal(batch.drop(columns=list(COMPARED)),
                                reference.drop(columns=list(COMPARED)),
                                check_dtype=False)


def test_engines_agree_step_by_step(engine):
  params = dict(omega=2.0, y=0.3, amplitude_deg=120.0, lambda_deg=80.0)
  actions = gait.control_sequence(**params, steps=STEPS)[None]
  velocity, joint_power, diverged = engine.simulate(actions)
  env = evaluation.make_environment(steps=STEPS)
  policy, timestep = GaitEquation(**params), env.reset()
  for k in range(STEPS):
    timestep = env.step(policy(timestep))
    assert velocity[0, k] == pytest.approx(env.task.last_velocity,
                                           rel=1e-6, abs=1e-12)
    np.testing.assert_allclose(joint_power[0, k], env.task.last_joint_power,
                               rtol=1e-6, atol=1e-12)
  assert not diverged[0]


def test_results_do_not_depend_on_threads_or_chunks(engine):
  with batched.BatchedEngine(nthread=1, steps=STEPS, skip=SKIP,
                             chunk_size=2) as single:
    pd.testing.assert_frame_equal(single.evaluate(SETS.iloc[::-1]),
                                  engine.evaluate(SETS.iloc[::-1]))


def test_diverging_sets_are_flagged_not_fatal():
  sets = pd.DataFrame([(3.0, 0.4, 180.0, 120.0), (1.0, 0.2, 60.0, 60.0)],
                      columns=SETS.columns)
  with batched.BatchedEngine(nthread=2, steps=40, skip=5,
                             task_kwargs=UNSTABLE) as unstable:
    table = unstable.evaluate(sets)
  assert table.diverged.tolist() == [False, True]
  assert np.isnan(table.loc[1, 'power_w'])
  dm_env = evaluation.evaluate(GaitEquation(1.0, 0.2, 60.0, 60.0), steps=40,
                               skip=5, task_kwargs=UNSTABLE)
  assert dm_env.diverged  # both engines call it the same way.
  assert table.loc[0, 'velocity_mps'] == pytest.approx(
      evaluation.evaluate(GaitEquation(3.0, 0.4, 180.0, 120.0), steps=40,
                          skip=5, task_kwargs=UNSTABLE).velocity_mps,
      rel=1e-6)


def test_engine_uses_the_environments_model_and_state(engine):
  env = evaluation.make_environment(steps=STEPS)
  env.reset()
  assert engine.n_substeps == 5
  assert engine.model.opt.timestep == env.physics.model.opt.timestep
  np.testing.assert_array_equal(engine.initial_state[1:34],
                                env.physics.data.qpos)


def test_helpers_by_hand():
  head = np.array([[1.0, 1.0, 0.0], [0.0, 0.0, 0.0]])
  tail = np.array([[0.0, 0.0, 0.5], [0.0, 0.0, 0.0]])
  np.testing.assert_allclose(batched.headings(head, tail),
                             [[2 ** -0.5, 2 ** -0.5], [1.0, 0.0]])
  com = np.array([[0.0, 0.0, 0.0], [0.01, 0.02, 0.5], [0.01, 0.0, 0.0]])
  v = batched.step_velocity(com, head, tail, 0.05)
  np.testing.assert_allclose(v, [0.03 / 2 ** 0.5 / 0.05, 0.0], atol=1e-15)
  torque = np.array([[[1.0], [-2.0], [3.0], [4.0]]])
  speed = np.array([[[1.0], [1.0], [-1.0], [0.5]]])
  np.testing.assert_allclose(batched.step_joint_power(torque, speed, 2),
                             [[[1.5], [2.5]]])
  ctrl = np.arange(6.0).reshape(1, 3, 2)
  held = batched.substep_controls(ctrl, 2)
  assert held.shape == (1, 7, 2)
  np.testing.assert_array_equal(held[0, :, 0], [0, 0, 2, 2, 4, 4, 4])
  np.testing.assert_array_equal(batched.action_to_ctrl(np.array([2.0])),
                                [np.pi / 2])


def test_bad_inputs_are_named(engine):
  with pytest.raises(ValueError, match='lambda_deg'):
    engine.evaluate({'omega_rad_s': [1.0], 'y': [0.2],
                     'amplitude_deg': [90.0]})
  with pytest.raises(ValueError, match='amplitude_deg'):
    engine.evaluate(SETS.assign(amplitude_deg=250.0))
  with pytest.raises(ValueError, match='actions must have shape'):
    engine.simulate(np.zeros((1, STEPS + 1, 8)))
  with pytest.raises(ValueError, match='nthread'):
    batched.BatchedEngine(nthread=0, steps=5, skip=0)


def test_benchmark_reports_its_ratios():
  result = batched.benchmark(n_sets=2, steps=10, repeats=1, chunk_size=2)
  assert result['sets_per_s_engine_2_threads'] > 0
  assert result['speedup_2_vs_1_thread'] == pytest.approx(
      result['sets_per_s_engine_2_threads'] /
      result['sets_per_s_engine_1_thread'])
  assert 0 < result['engine_vs_bare_rollout'] < 10
