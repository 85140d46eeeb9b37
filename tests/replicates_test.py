"""Replicates, intervals, the envelope without the winner's curse, claims."""

import json

import numpy as np
import pandas as pd
import pytest

from snake_suite.agents import gait_engine, robust_envelope
from snake_suite.agents.gait import GaitEquation
from snake_suite.cli import main
from snake_suite.experiments import replicated
from snake_suite.protocol import evaluation, intervals, replicates, tables

FAST = dict(omega=2.0, y=0.4, amplitude_deg=120.0, lambda_deg=120.0)


@pytest.mark.parametrize('kwargs,name', [
    ({'k': 0}, 'replicates k'), ({'k': 2.5}, 'replicates k'),
    ({'k': True}, 'replicates k'), ({'joint_noise_rad': -1e-3}, 'joint_noise'),
    ({'joint_noise_rad': float('nan')}, 'joint_noise'),
    ({'joint_noise_rad': float('inf')}, 'joint_noise'),
    ({'first_seed': -1}, 'first_seed')])
def test_bad_replicates_are_named(kwargs, name):
  with pytest.raises(ValueError, match=name):
    replicates.Replicates(**kwargs)


def test_seeds_and_perturbation():
  reps = replicates.Replicates(k=3, joint_noise_rad=1e-3, first_seed=5)
  assert reps.seeds == (5, 6, 7)
  assert reps.task_kwargs({'episode_steps': 9}) == {
      'episode_steps': 9, 'initial_joint_noise': 1e-3}
  assert replicates.Replicates(joint_noise_rad=0).task_kwargs() == {}
  with pytest.raises(ValueError, match='initial_joint_noise'):
    reps.task_kwargs({'initial_joint_noise': 0.1})
  assert not set(replicates.REPORT.seeds) & set(
      robust_envelope.SELECTION.seeds)


def test_engine_replicates_equal_single_episodes(tmp_path):
  """Row (set, seed) is `evaluate` of that set with that seed's start, and
  the replicates differ: the chaotic gait samples its spread."""
  reps = replicates.Replicates(k=2, first_seed=3)
  rows = gait_engine.evaluate_replicates(
      {k: [v] for k, v in FAST.items()}, reps, steps=80, skip=10,
      nthread=1, out_dir=tmp_path / 'r')
  assert list(rows['seed']) == [3, 4] and list(rows['replicate']) == [0, 1]
  for _, row in rows.iterrows():
    single = evaluation.evaluate(
        GaitEquation(**FAST), steps=80, skip=10, seed=int(row['seed']),
        task_kwargs=reps.task_kwargs())
    for column, value in (('velocity_mps', single.velocity_mps),
                          ('power_w', single.power_w),
                          ('authors_velocity_mps',
                           single.authors_velocity_mps)):
      assert row[column] == pytest.approx(value, rel=1e-9)
  assert rows['power_w'].iloc[0] != rows['power_w'].iloc[1]
  # A rerun reuses the seeds' files; other settings are refused.
  files = sorted(p.name for p in (tmp_path / 'r').iterdir())
  again = gait_engine.evaluate_replicates(
      {k: [v] for k, v in FAST.items()}, reps, steps=80, skip=10,
      nthread=1, out_dir=tmp_path / 'r')
  pd.testing.assert_frame_equal(again, rows)
  assert sorted(p.name for p in (tmp_path / 'r').iterdir()) == files
  with pytest.raises(ValueError, match='steps'):
    gait_engine.evaluate_replicates(
        {k: [v] for k, v in FAST.items()}, reps, steps=90, skip=10,
        nthread=1, out_dir=tmp_path / 'r')


def test_mean_interval_is_scipys_bootstrap_and_deterministic():
  x = np.array([0.10, 0.12, 0.09, 0.15, 0.11, 0.10, 0.13, 0.12])
  a, b = intervals.mean_interval(x), intervals.mean_interval(x)
  assert a == b
  assert a.estimate == pytest.approx(x.mean())
  assert a.low < x.mean() < a.high
  assert a.high - a.low < 0.05
  assert intervals.mean_interval([2.0] * 8) == intervals.Interval(
      2.0, 2.0, 2.0, 8)
  one = intervals.mean_interval([2.0])
  assert one.estimate == 2.0 and np.isnan(one.low) and np.isnan(one.high)
  assert intervals.mean_interval([np.nan, 1.0, 3.0]).n == 2
  # The generic (paired) bootstrap agrees with the mean's.
  assert intervals.bootstrap(lambda i: x[i].mean(axis=-1), len(x)) == a


def test_verdicts():
  assert intervals.verdict(intervals.Interval(-2, -3, -1, 8)) == 'holds'
  assert intervals.verdict(intervals.Interval(2, 1, 3, 8)) == 'fails'
  assert intervals.verdict(intervals.Interval(0, -1, 1, 8)) == 'undecided'
  assert intervals.verdict(intervals.Interval(
      np.nan, np.nan, np.nan, 0)) == 'undecided'


def _envelope_rows(k):
  """Two gaits at 0.1 and 0.2 m/s, 10 and 20 W, the same on every seed."""
  rows = []
  for r in range(k):
    for omega, v, p in ((1.0, 0.1, 10.0), (2.0, 0.2, 20.0)):
      rows.append({'replicate': r, 'omega': omega, 'y': 0.2,
                   'amplitude_deg': 60.0, 'lambda_deg': 60.0,
                   'velocity_mps': v, 'authors_velocity_mps': 0.75 * v,
                   'power_w': p})
  return pd.DataFrame(rows)


def _policy_rows(power, velocity=0.15, target=0.15):
  return pd.DataFrame({'replicate': range(len(power)),
                       'target_velocity_mps': target,
                       'velocity_mps': velocity,
                       'authors_velocity_mps': 0.75 * velocity,
                       'power_w': power})


def test_compare_decides_on_the_interval():
  k = 6
  env = _envelope_rows(k)
  below = replicated.compare(_policy_rows(
      [12.0, 12.5, 11.8, 12.2, 12.1, 11.9]), env).iloc[0]
  assert below['envelope_power'] == pytest.approx(15.0)
  assert below['difference_ci_high'] < 0 and below['verdict'] == 'holds'
  assert below['saving_pct'] == pytest.approx(100 * (1 - 12.0833 / 15),
                                              rel=1e-3)
  above = replicated.compare(_policy_rows([16.0, 17.0, 16.5, 16.2, 16.8,
                                           16.1]), env).iloc[0]
  assert above['verdict'] == 'fails'
  straddle = replicated.compare(_policy_rows([10.0, 20.0, 12.0, 18.0, 14.0,
                                              16.0]), env).iloc[0]
  assert straddle['verdict'] == 'undecided'
  outside = replicated.compare(_policy_rows([1.0] * k, velocity=0.3),
                               env).iloc[0]
  assert np.isnan(outside['envelope_power'])
  assert outside['verdict'] == 'undecided'
  paper = replicated.compare(_policy_rows([12.0] * k), env, 'paper').iloc[0]
  assert paper['velocity'] == pytest.approx(0.1125)
  with pytest.raises(ValueError, match='scale'):
    replicated.compare(_policy_rows([1.0] * k), env, 'metric')
  with pytest.raises(ValueError, match='replicate seeds'):
    replicated.compare(_policy_rows([1.0] * (k - 1)), env)


def test_candidates_take_the_least_power_per_bin():
  table = pd.DataFrame({
      'omega': [1.0, 1.5, 2.0, 2.5], 'y': 0.2, 'amplitude_deg': 60.0,
      'lambda_deg': [60.0, 60.0, 60.0, 70.0],
      'velocity_mps': [0.1, 0.11, 0.2, 0.19], 'power_w': [5.0, 4.0, 9.0, 8.0],
      'diverged': False})
  found = robust_envelope.candidates(table, bins=[0, 0.15, 0.2], top=1)
  assert list(found['omega']) == [1.5, 2.5]
  with pytest.raises(ValueError, match='top'):
    robust_envelope.candidates(table, top=0)
  with pytest.raises(ValueError, match='overlap'):
    robust_envelope.select(table, selection=replicates.Replicates(k=2),
                           report=replicates.Replicates(k=2, first_seed=1))


def test_replicates_command_runs_and_resumes(tmp_path, capsys):
  out = tmp_path / 'run'
  argv = ['replicates', '--out', str(out), '--replicates', '2',
          '--selection-replicates', '1', '--top', '1', '--bins', '3',
          '--targets', '0.1', '--steps', '40', '--skip', '5', '--quiet',
          '--workers', '1']
  assert main(argv) == 0
  assert 'PPO saves' in capsys.readouterr().out
  summary = json.loads((out / 'summary.json').read_text())
  assert summary['replicates']['k'] == 2
  assert summary['versions']['mujoco']
  comparison = tables.read_table(out / 'comparison.csv')
  assert set(comparison['scale']) == {'true', 'paper'}
  assert (comparison['replicates'] == 2).all()
  before = (out / 'policies' / 'ppo_pretrained.csv').stat().st_mtime_ns
  assert main(argv) == 0  # resumes: nothing is simulated again.
  assert (out / 'policies' / 'ppo_pretrained.csv').stat().st_mtime_ns == (
      before)
  with pytest.raises(SystemExit) as refused:  # argparse: K >= 1.
    main(argv + ['--replicates', '0'])
  assert refused.value.code == 2


@pytest.fixture(scope='module')
def shipped_run(tmp_path_factory):
  """A tiny replicated run, shipped into a folder of its own."""
  root = tmp_path_factory.mktemp('replicated')
  assert main(['replicates', '--out', str(root / 'run'), '--replicates', '3',
               '--selection-replicates', '1', '--top', '1', '--bins', '3',
               '--targets', '0.1,0.2', '--steps', '60', '--skip', '5',
               '--quiet', '--workers', '1']) == 0
  folder = root / 'pretrained'
  folder.mkdir()
  written = replicated.ship(root / 'run', folder)
  assert 'replicated_policy_ppo_pretrained.csv' in written
  return folder


def _use_shipped(monkeypatch, folder):
  monkeypatch.setattr(tables, 'shipped', lambda name: folder / name)


def test_reproduce_check_is_bit_exact_under_the_same_versions(
    shipped_run, monkeypatch):
  _use_shipped(monkeypatch, shipped_run)
  checks, info = replicated.check_shipped(workers=1, progress=False)
  assert info['versions'] == 'same'
  assert set(checks['status']) == {replicated.REPRODUCED}
  assert len(checks) == 2 * 2 * len(replicated.CHECKED)  # scales x targets.


def test_reproduce_check_names_what_differs(shipped_run, monkeypatch,
                                            tmp_path):
  """A changed shipped figure 'differs'; other versions are judged within
  the CI; an artefact without versions says so."""
  import shutil
  folder = tmp_path / 'pretrained'
  shutil.copytree(shipped_run, folder)
  table = pd.read_csv(folder / 'replicated_comparison.csv')
  table.loc[0, 'power'] += 1.0
  table.to_csv(folder / 'replicated_comparison.csv', index=False)
  _use_shipped(monkeypatch, folder)
  checks, _ = replicated.check_shipped(workers=1, progress=False)
  differs = checks[checks['status'] == replicated.DIFFERS]
  assert list(differs['figure']) == ['power']
  summary = json.loads((folder / replicated.SHIPPED_SUMMARY).read_text())
  summary['versions']['mujoco'] = '0.0.1'
  (folder / replicated.SHIPPED_SUMMARY).write_text(json.dumps(summary))
  checks, info = replicated.check_shipped(workers=1, progress=False)
  assert info['versions'] == 'different'
  assert info['changed'][0].startswith('mujoco 0.0.1 -> ')
  assert replicated.WITHIN_CI in set(checks['status'])
  del summary['versions']
  (folder / replicated.SHIPPED_SUMMARY).write_text(json.dumps(summary))
  _, info = replicated.check_shipped(workers=1, progress=False)
  assert info['versions'] == 'versions unknown'


def test_scale_mapping_summarises_the_ratio_per_point():
  rows = pd.DataFrame({'target_velocity_mps': [0.1, 0.1, 0.2, 0.2],
                       'velocity_mps': [0.1, 0.1, 0.2, 0.2],
                       'authors_velocity_mps': [0.07, 0.08, 0.16, 0.14]})
  mapping = replicated.scale_mapping({'p': rows}).iloc[0]
  assert mapping['points'] == 2
  assert mapping['min'] == pytest.approx(0.75)
  assert mapping['max'] == pytest.approx(0.75)
