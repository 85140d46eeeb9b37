"""Where researchers already work: dm_control's signature, TensorBoard,
Optuna's dashboard, Rerun's server, and the recipes in examples/ (issue 23).

The recipes run with tiny budgets, each skipped with the reason where its
library is not installed.
"""

import importlib.util
import inspect
import pathlib
import sys

import numpy as np
import pytest

from snake_suite import suite

ROOT = pathlib.Path(__file__).resolve().parent.parent


def test_load_takes_dm_control_s_arguments():
  from dm_control import suite as dm_suite
  ours = list(inspect.signature(suite.load).parameters)
  theirs = list(inspect.signature(dm_suite.load).parameters)
  assert ours[:len(theirs)] == theirs
  plain = suite.load('snake', 'track_velocity', {'random': 0})
  tinted = suite.load('snake', 'track_velocity', {'random': 0},
                      visualize_reward=True)
  a, b = plain.reset(), tinted.reset()
  np.testing.assert_array_equal(a.observation['snake/joints_pos'],
                                b.observation['snake/joints_pos'])
  with pytest.raises(ValueError, match='visualize_reward'):
    suite.load('snake', 'track_velocity', visualize_reward='yes')


def _tiny_ppo(**overrides):
  from snake_suite.agents import ppo
  values = dict(seed=3, num_workers=0, envs_per_worker=2, num_steps=16,
                total_timesteps=96, update_epochs=1, num_minibatches=2,
                episode_steps=20, warmup_episodes=1, checkpoint_every=1)
  return ppo.PPOConfig(**{**values, **overrides})


def test_tensorboard_log_with_cleanrl_tags(tmp_path):
  pytest.importorskip('tensorboard', reason='TensorBoard logging is '
                      'optional: pip install tensorboard')
  from tensorboard.backend.event_processing import event_accumulator

  from snake_suite.agents import ppo
  ppo.train.run(_tiny_ppo(), tmp_path, progress=False, tensorboard=True)
  events = event_accumulator.EventAccumulator(
      str(tmp_path / ppo.train.TENSORBOARD_DIR))
  events.Reload()
  tags = set(events.Tags()['scalars'])
  assert {'charts/episodic_return', 'losses/value_loss', 'charts/SPS',
          'losses/approx_kl', 'charts/power'} <= tags
  steps = [e.step for e in events.Scalars('losses/value_loss')]
  assert steps == [32, 64, 96]


def test_tensorboard_missing_is_one_clear_error(tmp_path, monkeypatch):
  from snake_suite.agents import ppo
  real = importlib.util.find_spec
  monkeypatch.setattr(importlib.util, 'find_spec', lambda name, *a: None
                      if name == 'tensorboard' else real(name, *a))
  with pytest.raises(ImportError, match='pip install tensorboard'):
    ppo.train.run(_tiny_ppo(), tmp_path / 'run', progress=False,
                  tensorboard=True)
  assert not (tmp_path / 'run').exists()  # refused before any work.


def test_summary_windows_never_overlap():
  from snake_suite.agents import ppo
  row = lambda i: {'global_step': 32 * i, 'time_s': i, 'episode_return': i,
                   'velocity_error': 0.1, 'power': 1.0}
  short = ppo.train.log_summary([row(i) for i in range(1, 7)])
  assert short['window_updates'] == 3
  assert (short['first_episode_return'], short['last_episode_return']) == (
      2.0, 5.0)
  one = ppo.train.log_summary([row(1)])
  assert one['first_episode_return'] is None
  assert one['last_episode_return'] == 1.0
  long = ppo.train.log_summary([row(i) for i in range(1, 101)])
  assert long['window_updates'] == 20
  assert long['first_episode_return'] == np.mean(range(1, 21))


def test_train_cli_tensorboard_flag(tmp_path, monkeypatch, capsys):
  from snake_suite import cli
  from snake_suite.agents import ppo
  monkeypatch.setattr(ppo.train, 'tensorboard_problem',
                      lambda: "needs 'pip install tensorboard'")
  assert cli.main(['train', '--out', str(tmp_path / 'run'), '--tensorboard',
                   '--quiet']) == 2
  assert 'pip install tensorboard' in capsys.readouterr().err


def test_bayesopt_studies_carry_band_bounds_and_objective(tmp_path):
  import optuna

  from snake_suite.agents import bayesopt
  bayesopt.bayesopt(str(tmp_path), bands=(4,), n_startup=1, n_guided=0,
                    steps=12, skip=2, progress=False)
  study = optuna.load_study(
      study_name=bayesopt.study_name(4),
      storage=f'sqlite:///{tmp_path / bayesopt.DATABASE}')
  attrs = study.user_attrs
  assert attrs['band'] == 4 and attrs['objective'] == 'appv'
  assert attrs['omega_band_pi_rad_s'] == [1.0, 1.25]
  assert set(bayesopt.OPTIMISED) <= set(attrs['bounds'])
  assert attrs['protocol']['steps'] == 12
  assert study.metric_names == ['log10(appv_j_per_m)']


def test_replay_serve_prints_its_urls(monkeypatch, capsys):
  import rerun as rr

  from snake_suite import cli
  served = {}
  monkeypatch.setattr(rr.RecordingStream, 'serve_grpc',
                      lambda self, **kwargs: 'rerun+http://127.0.0.1:9876/proxy')
  monkeypatch.setattr(rr, 'serve_web_viewer',
                      lambda **kwargs: served.update(kwargs))
  monkeypatch.setattr(rr, 'script_teardown', lambda args: None)  # no wait.
  assert cli.main(['replay', '--gait', '1.0,0.3,110,100', '--steps', '2',
                   '--serve']) == 0
  out = capsys.readouterr().out
  port = served['web_port']
  assert f'http://localhost:{port}/?url=rerun%2Bhttp' in out
  assert 'rerun --connect rerun+http://127.0.0.1:9876/proxy' in out
  assert served['connect_to'] == 'rerun+http://127.0.0.1:9876/proxy'


def _block_after(page: str, heading: str) -> str:
  import re
  text = (ROOT / page).read_text()
  match = re.compile(r'```python\n(.*?)```', re.S).search(
      text, text.index(heading))
  return match.group(1)


@pytest.mark.parametrize('page, heading', [
    ('README.md', '## Quick start'),
    ('docs/architecture.md', '<!-- adding-a-task:')])
def test_doc_blocks_run_standalone(page, heading, tmp_path):
  """Each block as its own script in a fresh interpreter, outside the
  repository: no earlier import may set anything up for it."""
  import subprocess
  script = tmp_path / 'block.py'
  script.write_text(_block_after(page, heading))
  result = subprocess.run([sys.executable, str(script)], cwd=tmp_path,
                          capture_output=True, text=True, timeout=300)
  assert result.returncode == 0, result.stderr
  if heading == '## Quick start':
    velocity = float(result.stdout.split()[0])
    assert velocity > 0.02  # the gait slithers, not the 6 mm/s crawl.


def _example(name: str):
  spec = importlib.util.spec_from_file_location(
      f'example_{name}', ROOT / 'examples' / f'{name}.py')
  module = importlib.util.module_from_spec(spec)
  spec.loader.exec_module(module)
  return module


def test_example_sb3_ppo_tiny_budget():
  pytest.importorskip('stable_baselines3', reason='the SB3 recipe needs '
                      'stable-baselines3: pip install stable-baselines3')
  mean = _example('sb3_ppo').main(['--timesteps', '64', '--envs', '2',
                                   '--n-steps', '32', '--episode-steps', '16'])
  assert np.isfinite(mean)


def test_example_cleanrl_loop_tiny_budget():
  pytest.importorskip('gymnasium', reason='pip install gymnasium')
  returns = _example('cleanrl_ppo').main([
      '--total-timesteps', '64', '--num-envs', '2', '--num-steps', '16',
      '--episode-steps', '8', '--update-epochs', '1', '--num-minibatches',
      '2'])
  # 32 steps per copy; an episode takes 8 and its NEXT_STEP reset one.
  assert len(returns) == 2 * 3 and np.isfinite(returns).all()


def test_example_rllib_env_creator():
  pytest.importorskip('gymnasium', reason='pip install gymnasium')
  # Training (--iterations N) needs ray[rllib] and minutes; the creator is
  # what RLlib calls, and it is the same code path.
  assert _example('rllib_env').main(['--iterations', '0',
                                     '--episode-steps', '5']) is None
