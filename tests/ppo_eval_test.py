"""Tests of `snake-suite evaluate` and the PPO figures (3 and 5)."""

import json

import numpy as np
import pandas as pd
import pytest

from snake_suite import cli
from snake_suite.agents import ppo
from snake_suite.experiments import ppo_report
from snake_suite.protocol import evaluation, tables
from snake_suite.visualisation import ppo_figures


def _table(velocities, powers, controller='grid'):
  rows = []
  for v, p in zip(velocities, powers):
    row = {'controller': controller, 'velocity_mps': v, 'power_w': p,
           'diverged': False}
    row.update({c: p / 8 for c in evaluation.PROFILE_COLUMNS})
    rows.append(row)
  return pd.DataFrame(rows)


@pytest.fixture(scope='module')
def policy_path(tmp_path_factory):
  out = tmp_path_factory.mktemp('run')
  ppo.train.run(ppo.PPOConfig(num_workers=0, envs_per_worker=2, num_steps=16,
                              total_timesteps=32, update_epochs=1,
                              num_minibatches=1, episode_steps=20),
                out, progress=False)
  return out / ppo.PRETRAINED_POLICY


def test_target_velocities_are_the_papers_range():
  targets = np.array(ppo_report.TARGET_VELOCITIES)
  assert targets[0] == 0.025 and targets[-1] == 0.25
  np.testing.assert_allclose(np.diff(targets), 0.005)


def test_most_efficient_at_picks_least_power_near_the_speed():
  grid = _table([0.10, 0.245, 0.25, 0.255, 0.30], [1.0, 5.0, 4.0, 3.0, 0.5])
  assert ppo_figures.most_efficient_at(grid, 0.25)['power_w'] == 3.0
  assert ppo_figures.most_efficient_at(grid, 0.5) is None


def test_evaluate_policy_adds_tracking_and_envelope_columns(policy_path):
  policy = ppo.load_policy(policy_path)
  envelope = _table([0.0001, 1.0], [1.0, 2.0])
  table = ppo_report.evaluate_policy(policy, 'ppo', (0.05, 0.2), envelope)
  assert list(table['target_velocity_mps']) == [0.05, 0.2]
  np.testing.assert_allclose(
      table['velocity_error_mps'],
      (table['velocity_mps'] - table['target_velocity_mps']).abs())
  expected = np.interp(table['velocity_mps'], [0.0001, 1.0], [1.0, 2.0])
  inside = table['velocity_mps'] >= 0.0001
  np.testing.assert_allclose(table['envelope_power_w'][inside],
                             expected[inside])
  summary = ppo_report.summarise(table)
  assert summary['targets'] == 2
  assert summary['max_velocity_error_mps'] == pytest.approx(
      table['velocity_error_mps'].max())


def test_evaluate_command_writes_table_figures_and_summary(policy_path,
                                                           tmp_path,
                                                           monkeypatch):
  grid = _table(np.linspace(0.02, 0.3, 30), np.linspace(0.5, 6.0, 30))
  bayesopt = _table([0.1, 0.12, 0.25], [0.9, 1.1, 2.0], 'bayesopt')
  bayesopt['study'] = ['omega_1', 'omega_1', 'omega_2']
  bayesopt['objective_value'] = [9.0, 9.5, 8.0]
  monkeypatch.setattr(ppo_report, 'baseline_tables',
                      lambda *paths: (grid, bayesopt))
  assert cli.main(['evaluate', str(policy_path), '--out', str(tmp_path),
                   '--targets', '0.15,0.25']) == 0
  table = tables.read_table(tmp_path / ppo_report.RESULTS_CSV)
  assert len(table) == 2 and table['controller'].iloc[0].startswith('ppo:')
  for name in ('figure3.png', 'figure3.svg', 'figure5.png', 'figure5.svg'):
    assert (tmp_path / name).stat().st_size > 0
  summary = json.loads((tmp_path / 'summary.json').read_text())
  assert summary['baselines'] == ['grid', 'bayesopt']


def test_evaluate_unknown_policy_file_is_a_clear_error(tmp_path, capsys):
  missing = tmp_path / 'missing.pt'
  assert cli.main(['evaluate', str(missing), '--out', str(tmp_path)]) == 2
  err = capsys.readouterr().err
  assert f'No PPO policy file at {missing}' in err and 'Traceback' not in err


def test_evaluation_workers_give_the_same_rows(policy_path):
  policy = ppo.load_policy(policy_path)
  kwargs = dict(targets=(0.05, 0.1, 0.15), steps=30, skip=5)
  one = ppo_report.evaluate_policy(policy, 'p', workers=1, **kwargs)
  two = ppo_report.evaluate_policy(policy, 'p', workers=2, **kwargs)
  pd.testing.assert_frame_equal(one, two)
  assert one.target_velocity_mps.tolist() == [0.05, 0.1, 0.15]
  with pytest.raises(ValueError, match='workers'):
    ppo_report.evaluate_policy(policy, 'p', workers=0, **kwargs)
