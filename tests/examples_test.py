"""Smoke runs of examples/ with tiny budgets: each main() works."""

import importlib.util
import pathlib

import numpy as np

from snake_suite.visualisation import recording

EXAMPLES = pathlib.Path(__file__).resolve().parent.parent / 'examples'


def load(name):
  spec = importlib.util.spec_from_file_location(name, EXAMPLES / f'{name}.py')
  module = importlib.util.module_from_spec(spec)
  spec.loader.exec_module(module)
  return module


def test_load_and_step(capsys):
  total = load('load_and_step').main(['--steps', '10'])
  assert np.isfinite(total) and 0 <= total <= 10
  assert 'return over 10 steps' in capsys.readouterr().out


def test_run_gait(capsys):
  result = load('run_gait').main(['--steps', '30', '--skip', '10'])
  assert result.steps == 30 and not result.diverged
  assert result.velocity_mps > 0  # the default gait moves forward.
  assert 'p_over_floor' in capsys.readouterr().out


def test_record_and_replay(tmp_path, capsys):
  out = tmp_path / 'gait.rrd'
  path = load('record_and_replay').main(['--steps', '12', '--out', str(out)])
  assert path == out
  assert len(recording.read_rrd(out).steps('summary/gait/reward')) == 12
  assert f'rerun {out}' in capsys.readouterr().out


def test_per_step_readings(capsys):
  tables = load('per_step_readings').main(
      ['--policy', 'gait:1.0,0.2,80,120', '--targets', '0.1',
       '--replicates', '1', '--steps', '30', '--skip', '10'])
  table = tables['gait:1.0,0.2,80,120']
  assert set(table['reading']) == {'com_progress', 'head_progress', 'authors'}
  assert (table['replicates'] == 1).all()
  assert 'authors' in capsys.readouterr().out
