"""The shared evaluation protocol and its result tables."""

import numpy as np
import pandas as pd
import pytest

from snake_suite.agents import GaitEquation
from snake_suite.physics import energy
from snake_suite.protocol import evaluation, tables

STEPS, SKIP = 30, 8
# A stiff servo without force limit: Euler at 12.5 ms blows up.
UNSTABLE = {'servo_kp': 1e7, 'force_limit': 1e9}


def _constants(**overrides):
  fields = dict(mass_kg=10.0, n_joints=2, n_wheels=4, wheel_damping=0.001,
                wheel_radius_m=0.05, friction=1.0, torque_limit_nm=3.5,
                phi_dot_max=2.0, control_timestep_s=0.05)
  fields.update(overrides)
  return evaluation.ProtocolConstants(**fields)


def test_summarise_by_hand():
  velocity = np.array([9.0, 0.1, 0.3])  # the first step is skipped.
  power = np.array([[9.0, 9.0], [1.0, 2.0], [3.0, 2.0]])
  c = _constants()
  figures = evaluation.summarise(velocity, power, skip=1, constants=c)
  assert figures['velocity_mps'] == pytest.approx(0.2)
  assert figures['power_j1_w'] == pytest.approx(2.0)
  assert figures['power_j2_w'] == pytest.approx(2.0)
  assert figures['power_w'] == pytest.approx(4.0)
  assert figures['appv_j_per_m'] == pytest.approx(20.0)
  assert figures['cot'] == pytest.approx(4.0 / (10.0 * 9.81 * 0.2))
  assert figures['normalised_power'] == pytest.approx(4.0 / (2 * 3.5 * 2.0))
  floor = energy.power_floor(0.2, 4, 0.001, 0.05, 10.0 * 9.81 / 4, 1.0)
  assert figures['p_over_floor'] == pytest.approx(4.0 / floor)
  assert 'power_j3_w' not in figures


def test_summarise_gives_inf_ratios_without_progress():
  figures = evaluation.summarise(np.array([-0.1, -0.1]), np.ones((2, 2)), 0,
                                 _constants())
  assert figures['appv_j_per_m'] == np.inf
  assert figures['cot'] == np.inf
  assert figures['p_over_floor'] == np.inf


def test_evaluate_aggregates_the_tasks_per_step_figures():
  policy = GaitEquation(1.25, 0.1, 120.0, 100.0)
  result = evaluation.evaluate(policy, target_velocity=0.1, steps=STEPS,
                               skip=SKIP)
  env = evaluation.make_environment(0.1, STEPS)
  timestep = env.reset()
  velocity, power, progress = [], [], []
  for _ in range(STEPS):
    timestep = env.step(policy(timestep))
    velocity.append(env.task.last_velocity)
    progress.append(env.task.last_head_progress)
    power.append(env.task.last_power)
  assert timestep.last()  # the episode is exactly `steps` long.
  assert result.velocity_mps == pytest.approx(np.mean(velocity[SKIP:]),
                                              rel=1e-12)
  assert result.head_progress_mps == pytest.approx(
      np.mean(progress[SKIP:]), rel=1e-12)
  assert result.power_w == pytest.approx(np.mean(power[SKIP:]), rel=1e-12)
  assert sum(result.power_profile_w) == pytest.approx(result.power_w)
  assert result.velocity_mps > 0.005  # this gait starts to slither forward.
  assert result.appv_j_per_m == pytest.approx(
      result.power_w / result.velocity_mps)
  assert result.target_velocity_mps == 0.1
  assert not result.diverged


def test_evaluate_flags_a_diverged_simulation():
  result = evaluation.evaluate(GaitEquation(1.0, 0.2, 60.0, 60.0),
                               steps=STEPS, skip=SKIP, task_kwargs=UNSTABLE)
  assert result.diverged
  assert np.isnan(result.velocity_mps) and np.isnan(result.power_w)
  # Its trajectory stops where it diverged.
  result, trajectory = evaluation.evaluate(
      GaitEquation(1.0, 0.2, 60.0, 60.0), steps=STEPS, skip=SKIP,
      task_kwargs=UNSTABLE, trajectory=True)
  assert result.diverged and trajectory.steps < STEPS
  assert len(trajectory.qpos) == trajectory.steps + 1


def test_evaluate_keeps_the_episode_it_measured():
  """The trajectory is the measured episode: the same figures, and its
  series summarise to them; the opt-in changes nothing else."""
  plain = evaluation.evaluate(GaitEquation(1.25, 0.1, 120.0, 100.0), 0.1,
                              STEPS, SKIP)
  result, trajectory = evaluation.evaluate(
      GaitEquation(1.25, 0.1, 120.0, 100.0), 0.1, STEPS, SKIP,
      trajectory=True)
  assert result == plain
  assert trajectory.steps == STEPS and trajectory.qpos.shape[0] == STEPS + 1
  assert trajectory.body_pos.shape == (STEPS + 1, 9 * 3, 3)  # 9 modules, 18 wheels.
  assert (trajectory.target_velocity == 0.1).all()
  figures = evaluation.summarise(trajectory.velocity, trajectory.joint_power,
                                 SKIP, trajectory.constants)
  assert figures['velocity_mps'] == result.velocity_mps
  assert figures['power_w'] == result.power_w
  short = trajectory.prefix(5)
  assert short.steps == 5 and len(short.qpos) == len(short.body_quat) == 6
  np.testing.assert_array_equal(short.head_pos, trajectory.head_pos[:6])
  np.testing.assert_array_equal(short.joint_velocity,
                                trajectory.joint_velocity[:5])


def test_protocol_arguments_are_checked():
  policy = GaitEquation(1.0, 0.2, 60.0, 60.0)
  with pytest.raises(ValueError, match='skip'):
    evaluation.evaluate(policy, steps=10, skip=10)
  with pytest.raises(ValueError, match='steps'):
    evaluation.evaluate(policy, steps=0)
  with pytest.raises(ValueError, match='episode_steps'):
    evaluation.evaluate(policy, steps=20, skip=1,
                        task_kwargs={'episode_steps': 10})


def test_rows_and_tables_round_trip_exactly(tmp_path):
  result = evaluation.EvalResult(
      velocity_mps=0.1 + 1e-17, head_progress_mps=0.2 / 3,
      authors_velocity_mps=0.05, power_w=1 / 3,
      power_profile_w=(0.1,) * 8,
      normalised_power=2.0 ** -40, appv_j_per_m=np.inf, cot=np.nan,
      p_over_floor=12.5, diverged=False, target_velocity_mps=0.15, steps=10,
      skip=2, seed=0)
  row = result.as_row('gait_equation', omega=1.0)
  table = tables.results_table([row, row], leading=('omega',))
  assert list(table.columns) == (['omega'] +
                                 list(evaluation.RESULT_COLUMNS))
  for name in ('t.csv', 't.csv.gz'):
    tables.write_table(table, tmp_path / name)
    back = tables.read_table(tmp_path / name)
    pd.testing.assert_frame_equal(back, table)
    assert (tmp_path / name).stat().st_mode & 0o777 == 0o644
  # No temporary file is left behind.
  assert sorted(p.name for p in tmp_path.iterdir()) == ['t.csv', 't.csv.gz']


def test_model_fingerprint_follows_the_robot():
  base = evaluation.model_fingerprint(evaluation.make_environment(steps=5))
  again = evaluation.model_fingerprint(evaluation.make_environment(steps=9))
  stiffer = evaluation.model_fingerprint(evaluation.make_environment(
      steps=5, task_kwargs={'servo_kp': 40.0}))
  assert base == again != stiffer


def test_default_snake_columns_are_the_shipped_ones():
  profile = tuple(f'power_j{j}_w' for j in range(1, 9))
  assert evaluation.PROFILE_COLUMNS == profile
  assert evaluation.RESULT_COLUMNS == (
      'controller', 'velocity_mps', 'head_progress_mps',
      'authors_velocity_mps', 'power_w') + (
          profile) + ('normalised_power', 'appv_j_per_m', 'cot',
                      'p_over_floor', 'diverged', 'target_velocity_mps',
                      'steps', 'skip', 'seed')
  assert evaluation.result_columns(8) == evaluation.RESULT_COLUMNS
  assert evaluation.table_joints(evaluation.RESULT_COLUMNS) == 8
  assert evaluation.table_joints(['power_w', 'power_j10_w', 'omega']) == 10
  assert evaluation.table_joints(['power_w']) == 0


def test_evaluate_profiles_every_joint_of_a_larger_snake(tmp_path):
  """12 modules, 11 joints: the profile was once cut to the default's 8."""
  result = evaluation.evaluate(
      GaitEquation(1.25, 0.1, 120.0, 100.0, n_joints=11), steps=60,
      skip=10, task_kwargs={'n_modules': 12})
  assert len(result.power_profile_w) == 11
  assert np.all(np.isfinite(result.power_profile_w))
  assert min(result.power_profile_w) > 0  # every joint works.
  assert sum(result.power_profile_w) == pytest.approx(result.power_w)
  table = tables.results_table([result.as_row('gait_equation')])
  assert list(table.columns) == list(evaluation.result_columns(11))
  tables.write_table(table, tmp_path / 't.csv')
  back = tables.read_table(tmp_path / 't.csv')
  pd.testing.assert_frame_equal(back, table)
  assert evaluation.table_joints(back.columns) == 11


def test_summarise_refuses_power_of_another_snake():
  with pytest.raises(ValueError, match='3 joints, the snake 2'):
    evaluation.summarise(np.ones(4), np.ones((4, 3)), 0, _constants())
