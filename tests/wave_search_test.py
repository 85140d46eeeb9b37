"""CMA-ES over the shaped wave (`agents.wave_search`): figures, penalty,
resume after a kill, and bad input."""

import dataclasses
import json
import os

import numpy as np
import pytest

from snake_suite.agents import gait, wave_gait, wave_search
from snake_suite.protocol import replicates

TINY = dict(target_velocity=0.05, harmonics=1, population=3, generations=2,
            replicates=1, steps=30, skip=5)


def test_candidate_figures_are_the_protocols():
  config = wave_search.WaveSearchConfig(**{**TINY, 'replicates': 2,
                                           'harmonics': 2})
  vectors = np.stack([
      wave_gait.from_gait_equation(*gait.REFERENCE_GAIT, harmonics=2),
      wave_search.start_vector(config)])
  figures = wave_search.evaluate_candidates(vectors, config)
  for j, vector in enumerate(vectors):
    episodes = replicates.evaluate(wave_gait.WaveGait(vector, 2), 0.05,
                                   config.selection(), 30, 5)
    assert figures['velocity'][j] == pytest.approx(
        np.mean([e.velocity_mps for e in episodes]), rel=1e-12)
    assert figures['power'][j] == pytest.approx(
        np.mean([e.power_w for e in episodes]), rel=1e-12)


def test_the_penalty_is_exact_outside_the_tolerance_only():
  f = wave_search.penalised([0.15, 0.159, 0.162, 0.1], [40.0] * 4, 0.15,
                            0.01, [False, False, False, True])
  assert f[0] == f[1] == 40.0
  assert f[2] == pytest.approx(40.0 + wave_search.PENALTY_W_PER_MPS * 0.002)
  assert f[3] == wave_search.DIVERGED


@pytest.fixture(scope='module')
def uninterrupted(tmp_path_factory):
  out = str(tmp_path_factory.mktemp('wave_full'))
  return out, wave_search.run(out, wave_search.WaveSearchConfig(**TINY),
                              progress=False)


def test_a_run_reports_its_best_on_fresh_replicates(uninterrupted):
  out, result = uninterrupted
  assert result['search']['evaluations'] == 2 * 3
  assert result['report_replicates'] == replicates.REPORT.as_dict()
  assert result['report']['power_w']['n'] == replicates.REPORT.k
  assert result['spec'].startswith('wave:1:')
  assert os.path.isfile(os.path.join(out, wave_search.REPORT_ROWS))


def test_killed_mid_generation_resumes_to_the_same_result(uninterrupted,
                                                          tmp_path,
                                                          monkeypatch):
  full_dir, full = uninterrupted
  config = wave_search.WaveSearchConfig(**TINY)
  out = str(tmp_path / 'w')
  assert wave_search.run(out, config, progress=False,
                         max_generations=1) is None
  real = wave_search.evaluate_candidates

  def killed(*args, **kwargs):
    raise KeyboardInterrupt

  monkeypatch.setattr(wave_search, 'evaluate_candidates', killed)
  with pytest.raises(KeyboardInterrupt):
    wave_search.run(out, config, progress=False)
  monkeypatch.setattr(wave_search, 'evaluate_candidates', real)
  resumed = wave_search.run(out, config, progress=False)
  assert resumed == full
  with open(os.path.join(out, wave_search.LOG)) as a, open(
      os.path.join(full_dir, wave_search.LOG)) as b:
    assert json.load(a) == json.load(b)


def test_the_report_confirms_the_best_candidates_on_fresh_episodes(
    tmp_path):
  # A wide tolerance: every candidate is feasible, the best 4 confirmed.
  config = wave_search.WaveSearchConfig(**{**TINY, 'tolerance_mps': 1.0,
                                           'confirm': 4})
  result = wave_search.run(str(tmp_path / 'c'), config, progress=False)
  confirmation = result['confirmation']
  assert confirmation['replicates']['first_seed'] == (
      wave_search.CONFIRMATION_SEED)
  assert set(config.confirmation().seeds).isdisjoint(
      config.selection().seeds + replicates.REPORT.seeds)
  # The 4 least-power candidates of the search, in that order.
  with open(tmp_path / 'c' / wave_search.LOG) as f:
    power = np.concatenate([g['power'] for g in json.load(f)])
  assert confirmation['candidates'] == np.argsort(power, kind='stable')[
      :4].tolist()
  # The pick: the least power on the confirmation episodes (all feasible).
  picked = confirmation['picked']
  assert confirmation['power_w'][picked] == min(confirmation['power_w'])
  unconfirmed = wave_search.run(str(tmp_path / 'u'), dataclasses.replace(
      config, confirm=0), progress=False)
  assert unconfirmed['confirmation'] is None
  assert unconfirmed['search']['power_w'] == power.min()


def test_candidates_in_chunks_have_the_figures_of_one_batch():
  # What the Ray executor relies on: a candidate's copies are its own.
  config = wave_search.WaveSearchConfig(**TINY)
  rng = np.random.default_rng(0)
  low, high = wave_gait.bounds(1)
  vectors = low + rng.uniform(0.3, 0.7, (3, len(low))) * (high - low)
  whole = wave_search.evaluate_candidates(vectors, config)
  parts = [wave_search.evaluate_chunk(vectors[a:b], dataclasses.asdict(
      config) | {'nthread': 1}) for a, b in ((0, 1), (1, 3))]
  for key, values in whole.items():
    np.testing.assert_array_equal(
        values, np.concatenate([p[key] for p in parts]), key)


def test_a_local_run_resumed_on_ray_ends_the_same(uninterrupted, tmp_path):
  pytest.importorskip('ray', reason='Ray is optional: pip install '
                                    "'snake-suite[ray]' to test its executor")
  full_dir, full = uninterrupted
  config = wave_search.WaveSearchConfig(**TINY)
  out = str(tmp_path / 'w')
  assert wave_search.run(out, config, progress=False,
                         max_generations=1) is None
  assert wave_search.run(out, config, progress=False, executor='ray') == full
  with open(os.path.join(out, wave_search.LOG)) as a, open(
      os.path.join(full_dir, wave_search.LOG)) as b:
    assert json.load(a) == json.load(b)


def test_an_address_without_ray_is_refused(tmp_path):
  with pytest.raises(ValueError, match='--address 1.2.3.4:6379 is for '
                                       '--executor ray'):
    wave_search.run(str(tmp_path / 'w'), wave_search.WaveSearchConfig(**TINY),
                    address='1.2.3.4:6379')
  assert not (tmp_path / 'w').exists()  # refused before claiming a folder.


def test_an_edited_log_does_not_replay(tmp_path):
  config = wave_search.WaveSearchConfig(**TINY)
  out = str(tmp_path / 'w')
  wave_search.run(out, config, progress=False, max_generations=1)
  path = os.path.join(out, wave_search.LOG)
  log = json.load(open(path))
  log[0]['unit_candidates'][0][0] += 0.01
  json.dump(log, open(path, 'w'))
  with pytest.raises(ValueError, match='does not replay'):
    wave_search.run(out, config, progress=False)


def test_other_settings_are_refused(tmp_path):
  out = str(tmp_path / 'w')
  wave_search.run(out, wave_search.WaveSearchConfig(**TINY), progress=False,
                  max_generations=1)
  with pytest.raises(ValueError, match='population'):
    wave_search.run(out, wave_search.WaveSearchConfig(
        **{**TINY, 'population': 4}), progress=False)


@pytest.mark.parametrize('field, value, message', [
    ('harmonics', 0, 'harmonics must be an integer >= 1'),
    ('population', 1, 'population must be an integer >= 2'),
    ('generations', 0, 'generations must be an integer >= 1'),
    ('replicates', 0, 'replicates must be an integer >= 1'),
    ('tolerance_mps', 0.0, 'tolerance_mps must be a finite number > 0'),
    ('tolerance_mps', float('nan'), 'tolerance_mps must be a finite'),
    ('target_velocity', -0.1, 'target_velocity must be a finite number'),
    ('sigma0', float('inf'), 'sigma0 must be a finite number'),
    ('confirm', -1, 'confirm must be an integer >= 0'),
])
def test_bad_config_is_named(field, value, message):
  with pytest.raises(ValueError, match=message):
    wave_search.WaveSearchConfig(**{**TINY, field: value})


def test_the_command_runs_and_resumes(tmp_path, capsys, monkeypatch):
  from snake_suite import cli
  argv = ['wave-search', '--out', str(tmp_path / 'w'), '--target', '0.05',
          '--harmonics', '1', '--population', '3', '--generations', '1',
          '--replicates', '1', '--steps', '30', '--skip', '5', '--quiet']
  assert cli.main(argv) == 0
  out = capsys.readouterr().out
  assert 'best wave gait: wave:1:' in out and 'fresh replicates' in out
  def no_simulation(*args, **kwargs):
    raise AssertionError('a finished run simulated again')

  with monkeypatch.context() as patch:
    patch.setattr(wave_search, 'evaluate_candidates', no_simulation)
    patch.setattr(wave_search.replicates, 'evaluate', no_simulation)
    assert cli.main(argv) == 0
  assert capsys.readouterr().out == out
  assert cli.main([*argv[:-1], '--population', '4']) != 0
  assert 'population' in capsys.readouterr().err
