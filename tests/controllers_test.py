"""One controller spec resolves everywhere (`agents.controllers`)."""

import sys
import textwrap

import numpy as np
import pytest

from snake_suite import cli, suite
from snake_suite.agents import controllers, gait, ppo


def _first_action(controller):
  env = suite.load('snake', 'track_velocity', task_kwargs={'random': 0})
  return np.asarray(controller.make()(env.reset()))


def test_gait_spec_is_the_gait_equation():
  controller = controllers.resolve('gait:1.0,0.2,80,120')
  expected = gait.GaitEquation(1.0, 0.2, 80, 120)
  env = suite.load('snake', 'track_velocity', task_kwargs={'random': 0})
  np.testing.assert_array_equal(controller.make()(env.reset()),
                                expected(env.reset()))
  assert controller.metadata['parameters']['lambda_deg'] == 120.0
  paper = controllers.resolve('gait:1.0,0.2,60,90:paper')
  assert paper.metadata['convention'] == 'paper'


def test_ppo_specs_load_the_policy(tmp_path):
  for spec in ('ppo:pretrained', 'pretrained'):
    policy = controllers.resolve(spec).make()
    assert isinstance(policy, ppo.PPOPolicy)
  with pytest.raises(FileNotFoundError, match='nowhere.pt'):
    controllers.resolve(f'ppo:{tmp_path / "nowhere.pt"}')


@pytest.fixture
def user_module(tmp_path, monkeypatch):
  (tmp_path / 'user_policies.py').write_text(textwrap.dedent('''
      import numpy as np

      def still(timestep):
        return np.zeros(8)

      class Wave:
        def __init__(self):
          self.k = 0
        def __call__(self, timestep):
          self.k += 1
          return np.full(8, 0.1 * self.k)

      def make_constant():
        return lambda timestep: np.full(8, 0.3)

      NOT_CALLABLE = 3
      '''))
  monkeypatch.syspath_prepend(str(tmp_path))
  yield 'user_policies'
  sys.modules.pop('user_policies', None)


def test_module_specs_take_policies_classes_and_factories(user_module):
  np.testing.assert_array_equal(
      _first_action(controllers.resolve(f'{user_module}:still')), 0.0)
  wave = controllers.resolve(f'{user_module}:Wave')
  np.testing.assert_allclose(_first_action(wave), 0.1)
  np.testing.assert_allclose(_first_action(wave), 0.1)  # fresh per make().
  np.testing.assert_allclose(
      _first_action(controllers.resolve(f'{user_module}:make_constant')), 0.3)
  with pytest.raises(ValueError, match='not a policy'):
    controllers.resolve(f'{user_module}:NOT_CALLABLE')
  with pytest.raises(controllers.ControllerUnavailableError, match='has no'):
    controllers.resolve(f'{user_module}:missing')


@pytest.mark.parametrize('spec,match', [
    ('', 'empty controller spec'), ('gait', 'KIND:VALUE'),
    ('gait:1,2,3', 'four numbers'), ('gait:1,0.2,80,nan', 'four numbers'),
    ('gait:1,9,80,120', 'y'), ('no_such_module_xyz:f', 'cannot import')])
def test_bad_specs_name_the_problem(spec, match):
  with pytest.raises(ValueError, match=match):
    controllers.resolve(spec)


def test_evaluate_takes_any_controller(user_module, tmp_path, capsys):
  out = tmp_path / 'eval'
  assert cli.main(['evaluate', f'{user_module}:still', '--out', str(out),
                   '--targets', '0.1']) == 0
  table = (out / 'ppo_results.csv').read_text()
  assert f'{user_module}:still' in table
  assert 'power_over_envelope' in capsys.readouterr().out
