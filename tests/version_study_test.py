"""`snake-suite bench versions`: arguments, the check and the table, on a
tiny budget (the study itself is a benchmark: docs/versions.md)."""

import json

import pandas as pd
import pytest

from snake_suite import cli
from snake_suite.benchmarks import version_study
from snake_suite.experiments import replicated
from snake_suite.protocol import tables
from snake_suite.utils import versions

TINY = ['--targets', '0.15', '--replicates', '1', '--steps', '20', '--skip',
        '5', '--workers', '1', '--quiet']


def test_tiny_run_writes_its_release_folder_and_the_table(tmp_path, capsys):
  assert cli.main(['bench', 'versions', '--out', str(tmp_path), *TINY]) == 0
  label = version_study.release_label(versions.environment())
  folder = tmp_path / label
  summary = json.loads((folder / 'summary.json').read_text())
  assert summary['protocol']['targets'] == [0.15]
  assert summary['protocol']['steps'] == 20
  assert summary['protocol']['replicates']['k'] == 1
  envelope = len(pd.read_csv(tables.shipped(
      'replicated_envelope_true.csv')))
  assert summary['episodes'] == {'policy': 1, 'envelope': envelope}
  comparison = pd.read_csv(folder / 'comparison.csv')
  assert comparison['target_velocity_mps'].tolist() == [0.15]
  assert set(pd.read_csv(folder / 'check.csv')['status']) == {
      version_study.NOT_CHECKED}  # another protocol than the shipped one.
  table = (tmp_path / 'table.md').read_text()
  assert table.startswith('| mujoco | dm-control |')
  assert f"| {versions.environment()['mujoco']} |" in table
  assert 'not checked (another protocol' in table
  assert '| 0.15 m/s |' in table
  assert table in capsys.readouterr().out


@pytest.mark.parametrize('argv, named', [
    (['--targets', '0'], '--targets'),
    (['--replicates', '0'], '--replicates'),
    (['--steps', '0'], '--steps'),
])
def test_bad_flags_exit_2_naming_the_flag(tmp_path, capsys, argv, named):
  with pytest.raises(SystemExit) as exit_info:
    cli.main(['bench', 'versions', '--out', str(tmp_path), *argv])
  assert exit_info.value.code == 2
  assert named in capsys.readouterr().err


def test_bad_protocol_is_refused_before_anything_is_recorded(tmp_path,
                                                             capsys):
  code = cli.main(['bench', 'versions', '--out', str(tmp_path), '--steps',
                   '10', '--skip', '10'])
  assert code == 2
  assert 'skip' in capsys.readouterr().err
  assert not list(tmp_path.iterdir())  # not a release's failure.


def test_table_only_without_results_is_an_error(tmp_path, capsys):
  assert cli.main(['bench', 'versions', '--out', str(tmp_path),
                   '--table-only']) == 2
  assert 'no release results' in capsys.readouterr().err


@pytest.mark.parametrize('targets', [(), (0.15, 0.15), (0.0,),
                                     (float('nan'),)])
def test_run_study_refuses_bad_targets(targets):
  with pytest.raises(ValueError, match='targets'):
    version_study.run_study(targets)


def _shipped_rows() -> pd.DataFrame:
  summary = replicated.shipped_summary()
  shipped = pd.read_csv(tables.shipped(version_study.SHIPPED_COMPARISON))
  rows = shipped[(shipped['policy'] == summary['shipped_policy'])
                 & (shipped['scale'] == version_study.STUDY_SCALE)
                 & shipped['target_velocity_mps'].isin(
                     version_study.PAPER_TARGETS)]
  return rows.drop(columns='policy').reset_index(drop=True)


def test_check_tells_bit_exact_within_and_outside_the_interval():
  summary = replicated.shipped_summary()
  rows = _shipped_rows()
  assert len(rows) == len(version_study.PAPER_TARGETS)
  check, identical = version_study._check(rows, summary, True)
  assert set(check['status']) == {version_study.EXACT}
  assert all(identical.values())

  moved = rows.copy()
  inside = (moved.loc[0, 'power_ci_low'] + moved.loc[0, 'power']) / 2
  moved.loc[0, 'power'] = inside
  moved.loc[1, 'velocity'] = moved.loc[1, 'velocity_ci_high'] + 0.01
  check, identical = version_study._check(moved, summary, True)
  status = check.set_index(['target_velocity_mps', 'figure'])['status']
  first, second = rows['target_velocity_mps'][:2]
  assert status[(first, 'power')] == version_study.WITHIN_CI
  assert status[(second, 'velocity')] == version_study.OUTSIDE_CI
  assert status[(first, 'velocity')] == version_study.EXACT
  assert not identical[first] and not identical[second]
  assert all(identical[t] for t in rows['target_velocity_mps'][2:])

  check, identical = version_study._check(rows, summary, False)
  assert set(check['status']) == {version_study.NOT_CHECKED}
  assert set(identical.values()) == {None}


def test_table_lists_a_release_that_does_not_run(tmp_path):
  environment = {**versions.environment(), 'mujoco': '1.2.3'}
  version_study.failure_record(
      tmp_path, ImportError('cannot import name rollout'), environment)
  records = version_study.read_records(tmp_path)
  table = version_study.table_markdown(records)
  assert ('| 1.2.3 |' in table and 'does not run: `ImportError: cannot '
          'import name rollout`' in table)


def test_a_release_that_fails_is_recorded_and_exits_2(tmp_path, capsys,
                                                      monkeypatch):
  def fails(*args, **kwargs):
    raise AttributeError("'MjModel' object has no attribute 'flex_vertedge'")
  monkeypatch.setattr(version_study, 'run_study', fails)
  assert cli.main(['bench', 'versions', '--out', str(tmp_path), *TINY]) == 2
  err = capsys.readouterr().err
  assert 'does not run under this release' in err and 'flex_vertedge' in err
  label = version_study.release_label(versions.environment())
  summary = json.loads((tmp_path / label / 'summary.json').read_text())
  assert summary['error'].startswith('AttributeError:')
  assert 'Traceback' in summary['traceback']
  assert 'does not run: `AttributeError:' in (tmp_path /
                                             'table.md').read_text()
