"""A controller against the shipped envelope (`experiments.shipped_envelope`).

The oracle: a gait of the shipped envelope, run as an ordinary controller
on the shipped protocol, is that envelope's own vertex, so its paired
difference with the envelope must vanish on every resample. That holds
only if the controller ran on the envelope's replicate seeds, episode
length and velocity readings.
"""

import numpy as np
import pandas as pd
import pytest

from snake_suite import cli
from snake_suite.experiments import replicated, shipped_envelope
from snake_suite.protocol import tables
from snake_suite.utils import versions


def _slow_envelope_gait() -> str:
  """The slowest moving gait of the shipped true-scale envelope, as a
  full-precision controller spec (slow gaits are not chaotic)."""
  gaits = pd.read_csv(tables.shipped('replicated_envelope_true.csv'))
  gait = gaits[gaits['velocity_mps'] > 0.01].sort_values(
      'velocity_mps').iloc[0]
  return 'gait:' + ','.join(repr(float(gait[k])) for k in (
      'omega', 'y', 'amplitude_deg', 'lambda_deg'))


def test_an_envelope_gait_is_its_own_envelope(tmp_path):
  spec = _slow_envelope_gait()
  summary = shipped_envelope.run(tmp_path, {'vertex': spec}, targets=[0.1],
                                 workers=1, progress=False)
  table = pd.read_csv(tmp_path / 'comparison.csv')
  true = table[table['scale'] == 'true'].iloc[0]
  assert true['replicates'] == shipped_envelope.protocol()['replicates'].k
  same, _ = versions.compare(summary['envelope_versions'])
  # Under the same versions, exact but for the interpolation's rounding at
  # the vertex (a few ulp); elsewhere within a replicate's spread.
  tolerance = (1e-12 if same == versions.SAME else 1e-3) * true['power']
  assert abs(true['difference']) <= tolerance
  assert abs(true['difference_ci_low']) <= tolerance
  assert abs(true['difference_ci_high']) <= tolerance
  assert set(table['scale']) == set(replicated.SCALES)
  claims = pd.read_csv(tmp_path / 'claims.csv')
  assert set(claims['policy']) == {'vertex'}


def test_a_rerun_reuses_the_policy_rows(tmp_path, monkeypatch):
  spec = _slow_envelope_gait()
  first = shipped_envelope.run(tmp_path, {'vertex': spec}, targets=[0.1],
                               workers=1, progress=False)

  def no_simulation(*args, **kwargs):
    raise AssertionError('the policy was simulated again')

  monkeypatch.setattr(replicated, 'evaluate_policy', no_simulation)
  again = shipped_envelope.run(tmp_path, {'vertex': spec}, targets=[0.1],
                               workers=1, progress=False)
  assert again['claims'] == first['claims']


def test_bad_scale_is_refused():
  with pytest.raises(ValueError, match='tracked_scale must be one of'):
    shipped_envelope.run('unused', {'a': 'ppo:pretrained'}, 'authors')
  with pytest.raises(ValueError, match='scale must be one of'):
    shipped_envelope.envelope_rows('fast')


@pytest.mark.parametrize('extra, message', [
    (['--replicates', '4'], '--replicates'),
    (['--top', '3'], '--top'),
    (['--variant', 'b=ppo:pretrained'], '--variant'),
])
def test_cli_refuses_protocol_options_against_shipped(tmp_path, capsys,
                                                      extra, message):
  code = cli.main(['replicates', '--out', str(tmp_path / 'r'),
                        '--against-shipped', '--policy', 'ppo:pretrained',
                        *extra])
  assert code != 0
  err = capsys.readouterr().err
  assert "shipped run's protocol" in err and message in err


def test_cli_tracked_scale_needs_against_shipped(tmp_path, capsys):
  code = cli.main(['replicates', '--out', str(tmp_path / 'r'),
                        '--tracked-scale', 'paper'])
  assert code != 0
  assert '--against-shipped' in capsys.readouterr().err


def test_the_tracked_scale_is_the_one_a_policy_was_trained_in():
  from snake_suite.agents import controllers
  make = lambda spec: controllers.resolve(spec).make()
  true, paper = make('ppo:pretrained'), make('ppo:authors_seed1')
  gait = make(_slow_envelope_gait())
  assert shipped_envelope.trained_scale(true) == 'true'
  assert shipped_envelope.trained_scale(paper) == 'paper'
  assert shipped_envelope.trained_scale(gait) is None
  resolve = shipped_envelope.resolve_tracked_scale
  assert resolve({'a': paper, 'g': gait}, None) == 'paper'
  assert resolve({'g': gait}, None) == 'true'
  assert resolve({'g': gait}, 'paper') == 'paper'
  with pytest.raises(ValueError, match="a was trained to track v_t on the "
                                       "paper scale, not 'true'"):
    resolve({'a': paper}, 'true')
  with pytest.raises(ValueError, match='trained in different scales'):
    resolve({'a': paper, 'b': true}, None)


def test_cli_refuses_a_tracked_scale_the_policy_was_not_trained_in(
    tmp_path, capsys):
  code = cli.main(['replicates', '--out', str(tmp_path / 'r'),
                   '--against-shipped', '--policy', 'a=ppo:authors_seed1',
                   '--tracked-scale', 'true'])
  assert code != 0
  assert 'trained to track v_t on the paper scale' in capsys.readouterr().err
  assert not (tmp_path / 'r').exists()
  # The full run decides tracking on true velocity, so it refuses it too.
  code = cli.main(['replicates', '--out', str(tmp_path / 'r'),
                   '--policy', 'a=ppo:authors_seed1'])
  assert code != 0
  assert 'trained to track v_t on the paper scale' in capsys.readouterr().err
  assert not (tmp_path / 'r').exists()


def test_envelope_rows_are_the_shipped_seeds():
  rows = shipped_envelope.envelope_rows('paper')
  k = shipped_envelope.protocol()['replicates'].k
  assert sorted(np.unique(rows['replicate'])) == list(range(k))


def test_ship_and_read_back(tmp_path, monkeypatch):
  run_dir, package = tmp_path / 'run', tmp_path / 'pretrained'
  package.mkdir()
  spec = _slow_envelope_gait()
  shipped_envelope.run(run_dir, {'vertex': spec}, targets=[0.1], workers=1,
                       progress=False)
  written = shipped_envelope.ship(run_dir, package, 'probe')
  assert 'replicated_policy_vertex.csv' in written
  real = tables.shipped
  monkeypatch.setattr(tables, 'shipped', lambda name: (
      package / name if (package / name).exists() else real(name)))
  assert shipped_envelope.shipped('probe')['policies'] == {'vertex': spec}
  assert shipped_envelope.shipped('absent') is None
  # What reproduce reports for a shipped run: its claims per policy, with
  # the scale it was trained on, and nothing for a run not shipped.
  text = shipped_envelope.format_shipped('probe')
  assert '`vertex`' in text and 'true scale' in text
  assert text.count('| PPO saves 35-65 %') == len(replicated.SCALES)
  assert shipped_envelope.format_shipped('absent') is None
  with pytest.raises(ValueError, match='label must be'):
    shipped_envelope.ship(run_dir, package, '../x')


def test_every_run_reproduce_reports_is_shipped():
  """`reproduce` reports the SHIPPED_RUNS from the package's files; each
  must be there, with a claims table per policy it names."""
  for label in shipped_envelope.SHIPPED_RUNS:
    summary = shipped_envelope.shipped(label)
    assert summary is not None, label
    text = shipped_envelope.format_shipped(label)
    for name in summary['policies']:
      assert f'`{name}`:' in text
    assert f"on the {summary['tracked_scale']} scale" in text
