"""The floor-to-controller table (`experiments.frontier`) on made-up rows
whose answers are known, and its bad input."""

import argparse
import dataclasses
import json
import pathlib
import shutil

import numpy as np
import pandas as pd
import pytest

from snake_suite import cli
from snake_suite.experiments import frontier, shipped_envelope
from snake_suite.protocol import intervals, tables

K = 8
NOISE = np.linspace(-1.0, 1.0, K)  # the same spread in every column.


def floor(v):
  return 100.0 * np.asarray(v, float)  # W: a made-up floor, 100 W per m/s.


def envelope_rows():
  """Two gaits: 0.10 m/s at 30 W and 0.20 m/s at 80 W (55 W at 0.15)."""
  rows = []
  for omega, v, p in ((1.0, 0.10, 30.0), (2.0, 0.20, 80.0)):
    for r in range(K):
      rows.append({'omega': omega, 'y': 0.3, 'amplitude_deg': 60.0,
                   'lambda_deg': 100.0, 'replicate': r,
                   'velocity_mps': v + 1e-4 * NOISE[r],
                   'power_w': p + 0.1 * NOISE[r]})
  return pd.DataFrame(rows)


def controller(name, family, v, p, target=0.15, noise=NOISE):
  return frontier.Controller(name, family, pd.DataFrame({
      'replicate': range(K), 'target_velocity_mps': target,
      'velocity_mps': v + 1e-4 * noise, 'power_w': p + 0.1 * noise}))


def test_each_row_against_the_envelope_floor_and_wave():
  cs = [controller('wave', 'wave', 0.15, 50.0),
        controller('ppo_a', 'ppo', 0.15, 45.0),
        controller('lagr', 'lagrangian', 0.18, 40.0)]  # off the tolerance.
  table = frontier.frontier_table(cs, envelope_rows(), floor, [0.15])
  by = table.set_index('controller')
  assert by.loc['envelope', 'power'] == pytest.approx(55.0, abs=1e-9)
  assert by.loc['envelope', 'p_over_floor'] == pytest.approx(55.0 / 15.0)
  assert by.loc['ppo_a', 'p_over_floor'] == pytest.approx(45.0 / 15.0)
  # The saving is taken at the speed run: 40 W at 0.18 m/s against 70 W.
  assert by.loc['lagr', 'saving_pct_vs_envelope'] == pytest.approx(
      100 * (1 - 40.0 / 70.0), abs=0.1)
  assert by.loc['lagr', 'tracking'] == intervals.FAILS
  assert by.loc['ppo_a', 'tracking'] == intervals.HOLDS
  assert by.loc['ppo_a', 'difference_vs_wave'] == pytest.approx(-5.0)
  assert by.loc['ppo_a', 'verdict_vs_wave'] == intervals.HOLDS
  assert by.loc['ppo_a', 'verdict_vs_envelope'] == intervals.HOLDS
  assert np.isnan(by.loc['wave'].get('difference_vs_wave', np.nan))


def test_the_best_tracks_and_is_decided_only_when_its_interval_says_so():
  cs = [controller('wave', 'wave', 0.15, 50.0),
        controller('ppo_a', 'ppo', 0.15, 45.0),
        controller('lagr', 'lagrangian', 0.18, 40.0)]
  table = frontier.frontier_table(cs, envelope_rows(), floor, [0.15])
  winner = frontier.best(table, cs).iloc[0]
  # lagr uses less power but misses the tolerance: it does not take part.
  assert winner['best'] == 'ppo_a' and winner['decided']
  assert winner['excluded_for_tracking'] == 'lagr'
  # A rival within the noise leaves the question open, and says who (its
  # replicates vary the other way, so the paired difference is noisy).
  close = [controller('ppo_a', 'ppo', 0.15, 45.0),
           controller('ppo_b', 'ppo', 0.15, 45.01, noise=NOISE[::-1])]
  table = frontier.frontier_table(close, envelope_rows(), floor, [0.15])
  winner = frontier.best(table, close).iloc[0]
  assert winner['best'] == 'ppo_a' and not winner['decided']
  assert winner['not_excluded'] == 'ppo_b'


def test_a_controller_missing_a_target_is_left_out_there_only():
  cs = [controller('wave', 'wave', 0.15, 50.0),
        controller('ppo_a', 'ppo', 0.10, 25.0, target=0.10)]
  table = frontier.frontier_table(cs, envelope_rows(), floor, [0.10, 0.15])
  assert set(table[table['target_velocity_mps'] == 0.15]['controller']) == {
      'envelope', 'wave'}
  assert set(table[table['target_velocity_mps'] == 0.10]['controller']) == {
      'envelope', 'ppo_a'}
  winners = frontier.best(table, cs)
  markdown = frontier.format_table(table, winners)
  assert '| 0.10 | ppo_a |' in markdown
  summary = frontier.format_summary(table, winners).splitlines()
  assert summary[0] == ('| v_t (m/s) | P_floor (W) | envelope | wave | ppo_a '
                        '| best |')
  assert summary[2] == '| 0.10 | 10.00 | 3.00 | — | 2.50 | ppo_a, 25.00 W |'


def test_bad_input_is_named():
  with pytest.raises(ValueError, match="family must be one of"):
    controller('x', 'envelope', 0.15, 1.0)
  with pytest.raises(ValueError, match=r"lack the columns \['power_w'\]"):
    frontier.Controller('x', 'ppo', pd.DataFrame(
        {'replicate': [0], 'target_velocity_mps': [0.15],
         'velocity_mps': [0.15]}))
  short = frontier.Controller('short', 'ppo', pd.DataFrame(
      {'replicate': range(3), 'target_velocity_mps': 0.15,
       'velocity_mps': 0.15, 'power_w': 40.0}))
  with pytest.raises(ValueError, match="'short' has 3 replicates"):
    frontier.frontier_table([short], envelope_rows(), floor, [0.15])
  with pytest.raises(argparse.ArgumentTypeError, match='FAMILY:NAME=FILE'):
    cli.command_module('frontier').rows_argument('lagrangian=rows.csv')
  assert cli.command_module('frontier').rows_argument('lagrangian:l1=a=b.csv') == (
      'lagrangian', 'l1', 'a=b.csv')


def test_a_wave_run_reported_on_other_seeds_is_refused(tmp_path):
  run = tmp_path / 'wave'
  run.mkdir()
  (run / 'result.json').write_text(
      '{"report_replicates": {"k": 4, "joint_noise_rad": 0.001, '
      '"first_seed": 0}, "config": {"target_velocity": 0.15}}')
  with pytest.raises(ValueError, match='reported on Replicates'):
    frontier.ship_wave([run], tmp_path / 'out')
  with pytest.raises(FileNotFoundError, match='no finished wave search'):
    frontier.wave_controller([run])


def test_shipping_a_wave_target_keeps_the_others(tmp_path):
  shipped = tmp_path / 'pretrained'
  shipped.mkdir()
  for name in (frontier.WAVE_ROWS, frontier.WAVE_RUNS):
    shutil.copy(tables.shipped(name), shipped / name)
  before = tables.read_table(shipped / frontier.WAVE_ROWS)
  before_runs = json.loads((shipped / frontier.WAVE_RUNS).read_text())['runs']
  assert '0.15' in before_runs and len(before_runs) > 1
  # A new 0.15 run: the shipped 0.15 rows with another power.
  run = tmp_path / 'wave_015'
  run.mkdir()
  new_rows = before[before['target_velocity_mps'] == 0.15].copy()
  new_rows['power_w'] = 1.0
  tables.write_table(new_rows, run / 'report_rows.csv')
  protocol = shipped_envelope.protocol()['replicates']
  result = {**before_runs['0.15'],
            'report_replicates': dataclasses.asdict(protocol)}
  (run / 'result.json').write_text(json.dumps(result))
  (run / 'runs.json').write_text(json.dumps([{'wall_s': 5.0}]))
  frontier.ship_wave([run], shipped)
  after = tables.read_table(shipped / frontier.WAVE_ROWS)
  after_runs = json.loads((shipped / frontier.WAVE_RUNS).read_text())['runs']
  assert sorted(after_runs) == sorted(before_runs)
  assert after_runs['0.15']['wall_s'] == 5.0
  for target, run_entry in before_runs.items():
    if target != '0.15':
      assert after_runs[target] == run_entry
  at = after['target_velocity_mps'] == 0.15
  assert (after.loc[at, 'power_w'] == 1.0).all() and at.sum() == len(new_rows)
  kept = before[before['target_velocity_mps'] != 0.15]
  pd.testing.assert_frame_equal(after[~at].reset_index(drop=True),
                                kept.reset_index(drop=True))


def test_the_shipped_rows_pair_with_the_shipped_envelope():
  controllers, _ = frontier.shipped_controllers()
  k = int(shipped_envelope.envelope_rows('true')['replicate'].nunique())
  for c in controllers:
    # The policies are evaluated at all 46 targets; a wave search runs at
    # one, and one is shipped for each of the five.
    targets = frontier.TARGETS
    if c.family == 'wave':
      assert tuple(sorted(set(c.rows['target_velocity_mps']))) == targets
    for target in targets:
      rows = c.at(target)
      assert rows is not None and len(rows) == k, (c.name, target)
      assert rows['replicate'].tolist() == list(range(k))


def _comparison(name, ratio_true, ratio_paper, below_true=46, tracking=0.005):
  rows = []
  for scale, ratio in (('true', ratio_true), ('paper', ratio_paper)):
    for i, target in enumerate(np.round(np.arange(0.025, 0.2501, 0.005), 3)):
      saving = 100 * (1 - ratio)
      rows.append({'scale': scale, 'policy': name, 'replicates': K,
                   'target_velocity_mps': target, 'velocity': target,
                   'saving_pct': saving, 'saving_pct_ci_low': saving - 1,
                   'saving_pct_ci_high': saving + 1,
                   'tracking_error': tracking,
                   'tracking_error_ci_low': tracking - 1e-3,
                   'tracking_error_ci_high': tracking + 1e-3,
                   'verdict': 'holds' if scale == 'paper' or i < below_true
                   else 'fails'})
  return pd.DataFrame(rows)


def test_goals_need_the_ratio_every_target_and_tracking():
  met = frontier.goals(_comparison('a', 0.60, 0.62), 'a')
  assert met['meets_goals'] and met['below_true'] == met['targets'] == 46
  assert met['ratio_true'] == pytest.approx(0.60)
  assert met['ratio_true_ci_high'] == pytest.approx(0.61)
  # The ratio's upper bound above 0.65 on one scale; one target above the
  # envelope; one tracking interval over the tolerance: each one fails.
  assert not frontier.goals(_comparison('b', 0.60, 0.645), 'b')['meets_goals']
  assert not frontier.goals(_comparison('c', 0.60, 0.60, below_true=45),
                            'c')['meets_goals']
  off = frontier.goals(_comparison('d', 0.60, 0.60, tracking=0.0105), 'd')
  assert not off['meets_goals'] and off['tracks'] == 0
  assert '| a | 0.600 [0.590, 0.610] |' in frontier.format_goals(
      pd.DataFrame([met]))


def test_the_docs_tables_are_the_shipped_rows_own(tmp_path):
  # docs/frontier.md pastes `snake-suite frontier`'s two summary tables;
  # shipping a run without pasting them again would leave the docs stale.
  controllers, _ = frontier.shipped_controllers()
  frontier.write_report(tmp_path, controllers)
  blocks = [b.strip() for b in
            (tmp_path / 'frontier.md').read_text().split('\n\n') if b.strip()]
  doc = (pathlib.Path(__file__).parents[1] / 'docs' / 'frontier.md'
         ).read_text()
  between = doc[doc.index('<!-- frontier:start'):
                doc.index('<!-- frontier:end -->')]
  for table in (blocks[0], blocks[-1]):
    assert table.startswith('|') and table in between, table.splitlines()[0]
