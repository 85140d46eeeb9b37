"""`snake-suite reproduce`: the comparison's arithmetic and a small full run."""

import dataclasses
import json

import numpy as np
import pandas as pd
import pytest

from snake_suite import cli, suite
from snake_suite.agents import controllers
from snake_suite.experiments import claims, frontier, reproduce
from snake_suite.protocol import evaluation
from snake_suite.visualisation import recording, replay


def test_comparison_interpolates_the_envelope_at_the_ppo_speed():
  ppo = pd.DataFrame({'target_velocity_mps': [0.15, 0.30],
                      'velocity_mps': [0.14, 0.31], 'power_w': [1.0, 1.0],
                      'p_over_floor': [3.0, 2.0]})
  envelope = pd.DataFrame({'velocity_mps': [0.10, 0.20],
                           'power_w': [2.0, 4.0]})
  table = reproduce.comparison_table(ppo, envelope)
  assert table['gait_power_w'][0] == pytest.approx(2.8)  # 2 + 0.4 * (4 - 2)
  assert table['saving_pct'][0] == pytest.approx(100 * (1 - 1 / 2.8))
  assert table['ppo_velocity_error_mps'][0] == pytest.approx(0.01)
  assert np.isnan(table['gait_power_w'][1])  # No extrapolation past 0.2.
  summary = reproduce.headline(table)
  assert summary['target_velocity_mps'] == 0.15
  assert summary['targets_compared'] == 1
  assert summary['targets_where_ppo_saves'] == 1


def _old_gait_type(policy, target_velocity, steps, skip, seed):
  """`claims.gait_type` as it was before it read a trajectory: its own
  loop over a fresh episode, the reference the reuse must match."""
  env = evaluation.make_environment(target_velocity, steps, seed)
  timestep = env.reset()
  still, waves = [], []
  for k in range(steps):
    timestep = env.step(policy(timestep))
    if k < skip:
      continue
    phi = np.asarray(timestep.observation['snake/joints_pos'])
    dphi = np.asarray(timestep.observation['snake/joints_vel'])
    still.append(np.mean(np.abs(dphi) < claims.STANDSTILL_RAD_S))
    signs = np.sign(phi[np.abs(phi) > 1e-3])
    waves.append(np.count_nonzero(np.diff(signs)) / 2.0)
  return {'standstill_fraction': float(np.mean(still)),
          'body_waves': float(np.mean(waves))}


def _assert_same_episode(reused, simulated):
  for field in dataclasses.fields(recording.Episode):
    a, b = getattr(reused, field.name), getattr(simulated, field.name)
    if isinstance(a, np.ndarray):
      np.testing.assert_array_equal(a, b, err_msg=field.name, strict=True)
    else:
      assert a == b, field.name


@pytest.mark.parametrize('steps, record_steps, episode_steps', [
    (60, 20, None),  # the small budget: the first 20 of a 60-step episode.
    (30, None, 30)])  # the paper's: the whole episode, its LAST step too.
def test_a_reused_evaluation_records_and_measures_as_simulated(
    steps, record_steps, episode_steps):
  """The episode `write_report` reuses is the one it simulated again: the
  recording of the evaluated trajectory equals `replay.record`'s array by
  array, and its gait type equals a fresh episode's bit for bit."""
  learned = controllers.resolve('ppo:pretrained')
  policy = learned.make()
  kwargs = {} if episode_steps is None else {'episode_steps': episode_steps}
  task = suite.TaskSpec(task_kwargs=kwargs)
  seed, skip = 1, 10
  for v in (0.05, 0.25):
    _, trajectory = evaluation.evaluate(policy, v, steps, skip, seed, kwargs,
                                        trajectory=True)
    _, reused = replay.record(learned, v, seed, record_steps, task,
                              trajectory=trajectory)
    _, simulated = replay.record(learned, v, seed, record_steps, task)
    assert reused.steps == (record_steps or steps)
    _assert_same_episode(reused, simulated)
    measured = claims.gait_measures(trajectory.joint_angle,
                                    trajectory.joint_velocity, skip)
    if not kwargs:
      assert measured == _old_gait_type(policy, v, steps, skip, seed)
      assert claims.gait_type(policy, v, steps, skip, seed) == measured


def test_small_full_run_writes_the_report_and_resumes(tmp_path, capsys,
                                                      monkeypatch):
  # Each PPO episode is simulated once, by the evaluation: neither the
  # recording nor the gait-type claim runs it again.
  recorded = []
  record_episode = recording.record_episode
  monkeypatch.setattr(recording, 'record_episode', lambda env, policy, *a: (
      recorded.append(a[1]['controller']) or record_episode(env, policy, *a)))
  monkeypatch.setattr(claims, 'gait_type', None)
  out = tmp_path / 'report'
  argv = ['reproduce', '--full', '--budget', 'small', '--out', str(out),
          '--quiet']
  assert cli.main(argv) == 0
  printed = capsys.readouterr().out
  assert 'Estimated time' in printed and 'report.md' in printed
  for name in ('report.md', 'comparison.csv', 'summary.json',
               'ppo_results.csv', 'envelope_results.csv', 'episodes.rrd'):
    assert (out / name).is_file(), name
  for stem in ('figure3', 'figure4', 'figure5', 'figure3_replicated',
               'frontier'):
    for suffix in ('.png', '.svg'):
      assert (out / (stem + suffix)).stat().st_size > 0
  comparison = pd.read_csv(out / 'comparison.csv')
  assert list(comparison['target_velocity_mps']) == list(
      reproduce.SMALL.targets)
  assert '## Beyond the paper: how far from the power floor' in (
      out / 'report.md').read_text()
  assert set(pd.read_csv(out / 'frontier.csv')['target_velocity_mps']) == set(
      frontier.TARGETS)
  summary = json.loads((out / 'summary.json').read_text())
  assert summary['envelope_drift'] < 1e-9  # Re-simulation matches the table.
  assert summary['recorded'] == ['ppo_0.05', 'gait_0.05', 'ppo_0.25',
                                 'gait_0.25']
  contents = recording.read_rrd(out / 'episodes.rrd')
  assert len(contents.steps('summary/ppo_0.05/reward')) == (
      reproduce.SMALL.record_steps)
  assert recorded == ['gait_equation'] * 2
  # A second run finds every stage finished and rebuilds the same report.
  assert cli.main(argv) == 0
  pd.testing.assert_frame_equal(pd.read_csv(out / 'comparison.csv'),
                                comparison)


def test_shipped_artefacts_belong_to_the_default_robot(monkeypatch):
  from snake_suite.agents import ppo
  from snake_suite.experiments import reproduce
  current = reproduce.check_shipped_model()
  assert current == evaluation.model_fingerprint(
      evaluation.make_environment())
  monkeypatch.setattr(ppo, 'pretrained_metadata',
                      lambda: {'model_sha256': 'f00'})
  with pytest.raises(ValueError, match='shipped PPO policy was made on '
                     'another robot'):
    reproduce.check_shipped_model()


def test_shipped_variants_are_listed_side_by_side():
  from snake_suite.agents import ppo
  from snake_suite.protocol.envelope import default_envelope
  variants = reproduce.variant_table(default_envelope())
  assert set(variants['variant']) == set(reproduce.velocity_variants(
      ppo.shipped_variants())) >= {'paper_schedule', 'ten_targets'}
  assert (variants['targets'] == 46).all()
  row = variants.set_index('variant').loc['paper_schedule']
  # The shipped default is the paper-schedule policy: its table is the one
  # `evaluate pretrained` writes.
  assert ppo.shipped_variants()['paper_schedule']['policy'] == (
      ppo.PRETRAINED_POLICY)
  assert 0 <= row['below_envelope'] <= 46
  text = reproduce.format_variants(variants)
  assert '`ten_targets`' in text and '`paper_schedule`' in text
  for name in ppo.shipped_variants():
    assert callable(ppo.load_variant(name))
  with pytest.raises(ValueError, match='no shipped PPO variant'):
    ppo.load_variant('nope')


# A single episode of the PPO policy at 0.15 m/s, on another machine or
# release: three replicates from starts perturbed by 1e-3 rad gave
# 0.1464-0.1483 m/s and 46.8-47.0 W, and the 46-target tables re-evaluated
# on 2026-12-17 moved by at most 1.7 % (velocity) and 2.2 % (power).
OTHER_ENVIRONMENT_REL = 0.05


def test_shipped_variant_tables_match_a_fresh_evaluation():
  """Spot check: the shipped tables are what `evaluate` measures now:
  bit for bit where they were made under the running versions and SIMD
  level (`versions.compare`), within a single episode's spread elsewhere."""
  from snake_suite.agents import ppo
  from snake_suite.experiments import ppo_report
  from snake_suite.protocol import tables
  from snake_suite.utils import versions
  for name, entry in reproduce.velocity_variants(
      ppo.shipped_variants()).items():
    shipped = tables.read_shipped_table(entry['results'])
    row = shipped.loc[(shipped['target_velocity_mps'] - 0.15).abs().idxmin()]
    fresh = ppo_report.evaluate_policy(ppo.load_variant(name), name, [0.15],
                                       workers=1)
    same, _ = versions.compare(entry.get('results_versions'))
    rel = 1e-9 if same == versions.SAME else OTHER_ENVIRONMENT_REL
    for column in ('velocity_mps', 'power_w'):
      assert fresh[column].iloc[0] == pytest.approx(row[column], rel=rel)
