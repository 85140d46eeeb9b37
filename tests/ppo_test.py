"""Tests of the in-house PPO: GAE, bootstrapping, checkpoints, determinism, CLI."""

import dataclasses
import importlib.resources
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import torch

from snake_suite import cli
from snake_suite.agents import ppo
from snake_suite.agents.ppo import workers
from snake_suite.cli.train import field_docs

GAMMA, LAMBDA = 0.9, 0.8
REWARDS = np.array([[1.0], [2.0], [3.0]])
VALUES = np.array([[0.5], [1.0], [1.5]])
NEXT_VALUE = np.array([2.0])


def _tiny_config(**overrides) -> ppo.PPOConfig:
  values = dict(seed=3, num_workers=0, envs_per_worker=2, num_steps=16,
                total_timesteps=32, update_epochs=2, num_minibatches=2,
                episode_steps=20, warmup_episodes=1, checkpoint_every=1)
  values.update(overrides)
  return ppo.PPOConfig(**values)


def _gae(ends=(0, 0, 0), discounts=(1, 1, 1), final_values=(0, 0, 0)):
  column = lambda x: np.array(x, dtype=float)[:, None]
  return ppo.compute_gae(REWARDS, VALUES, column(ends), column(discounts),
                         column(final_values), NEXT_VALUE, GAMMA, LAMBDA)


def test_gae_matches_hand_computed_values():
  advantages, returns = _gae()
  # delta_2 = 3 + 0.9 * 2.0 - 1.5; delta_1 = 2 + 0.9 * 1.5 - 1.0; ...
  a2 = 3.3
  a1 = 2.35 + GAMMA * LAMBDA * a2
  a0 = 1.4 + GAMMA * LAMBDA * a1
  np.testing.assert_allclose(advantages[:, 0], [a0, a1, a2])
  np.testing.assert_allclose(returns, advantages + VALUES)


def test_gae_bootstraps_a_time_limit_end_from_the_final_observation():
  # Step 1 ends the episode at the time limit (discount 1), V(final) = 10.
  advantages, _ = _gae(ends=(0, 1, 0), final_values=(0, 10, 0))
  a2 = 3.3  # the next episode's step, unaffected.
  a1 = 2 + GAMMA * 10 - 1.0  # bootstraps, but no advantage flows back.
  a0 = 1.4 + GAMMA * LAMBDA * a1
  np.testing.assert_allclose(advantages[:, 0], [a0, a1, a2])


def test_gae_does_not_bootstrap_a_true_termination():
  advantages, _ = _gae(ends=(0, 1, 0), discounts=(1, 0, 1),
                       final_values=(0, 10, 0))
  np.testing.assert_allclose(advantages[1, 0], 2 - 1.0)


def test_workers_report_time_limit_last_with_discount_one():
  schedule = workers.TargetSchedule((0.05, 0.2), warmup_episodes=2,
                                    warmup_velocity=0.1)
  spec = workers.EnvSpec(task_kwargs=(('episode_steps', 3),))
  with workers.RolloutWorkers(spec, 0, 2, seed=0,
                              target_schedule=schedule) as pool:
    obs = pool.reset()
    np.testing.assert_allclose(obs[:, -1], [0.1, 0.1])  # warm-up episodes
    action = np.full((2, ppo.ACT_DIM), 0.5)
    for _ in range(2):
      out = pool.step(action)
      assert not out.last.any()
      np.testing.assert_array_equal(out.final_obs, out.obs)
    out = pool.step(action)
  assert out.last.all()
  np.testing.assert_array_equal(out.discount, [1.0, 1.0])
  np.testing.assert_allclose(out.target, [0.1, 0.1])
  # The final observation is the bent snake; the next is a fresh, straight
  # one whose target follows the schedule: episodes 2 and 3 globally.
  assert np.abs(out.final_obs[:, :8]).max() > 1e-3
  np.testing.assert_allclose(out.obs[:, :8], 0.0)
  np.testing.assert_allclose(out.obs[:, -1], [0.05, 0.2])


def test_running_mean_std_matches_numpy():
  rms = ppo.RunningMeanStd((3,), epsilon=0.0)
  data = np.random.default_rng(0).normal(2.0, 3.0, size=(300, 3))
  for chunk in np.split(data, 3):
    rms.update(chunk)
  np.testing.assert_allclose(rms.mean, data.mean(0))
  np.testing.assert_allclose(rms.var, data.var(0))


def _first_update(num_workers: int, seed: int) -> dict:
  config = _tiny_config(num_workers=num_workers, envs_per_worker=1,
                        total_timesteps=32, seed=seed)
  trainer = ppo.train.Trainer(config)
  trainer.train(progress=False)
  assert trainer.update == 1
  return trainer.agent.state_dict()


def test_same_seed_and_workers_give_the_same_first_update():
  first, again = _first_update(2, seed=5), _first_update(2, seed=5)
  other = _first_update(2, seed=6)
  for key in first:
    torch.testing.assert_close(first[key], again[key], rtol=0, atol=0)
  assert not torch.equal(first['actor_mean.0.weight'],
                         other['actor_mean.0.weight'])


def test_checkpoint_round_trip_and_resume(tmp_path):
  config = _tiny_config()
  trainer = ppo.train.run(config, tmp_path, progress=False)
  path = tmp_path / ppo.train.CHECKPOINT
  raw = torch.load(path, weights_only=True)
  assert raw['format'] == ppo.CHECKPOINT_FORMAT
  assert raw['global_step'] == 32 and raw['update'] == 1
  state = ppo.load_checkpoint(path)
  assert state['config'] == config
  # The restored policy acts like the trainer's.
  policy = ppo.load_policy(path)
  exported = ppo.load_policy(tmp_path / ppo.PRETRAINED_POLICY)
  obs = np.random.default_rng(1).normal(size=(4, ppo.OBS_DIM))
  nobs = torch.from_numpy(ppo.normalize_obs(obs, trainer.obs_rms, config))
  with torch.no_grad():
    expected = trainer.agent.actor_mean(nobs).numpy()
  for p in (policy, exported):
    np.testing.assert_allclose(p.mean_action(obs), expected, rtol=1e-4,
                               atol=1e-6)
  # Rerun with a larger budget: resumes at update 1, keeps the optimizer.
  resumed = ppo.train.run(config, tmp_path, {'total_timesteps': 64},
                          progress=False)
  assert resumed.update == 2 and resumed.global_step == 64
  assert [row['update'] for row in resumed.log] == [1, 2]
  assert resumed.episodes == 2 * 2  # two rollouts of 16 of 20 steps each
  assert len((tmp_path / ppo.train.LOG_CSV).read_text().splitlines()) == 3
  assert (tmp_path / ppo.train.CURVE_PNG).stat().st_size > 0
  adam_steps = [s['step'] for s in resumed.optimizer.state_dict()['state']
                .values()]
  assert all(int(s) == 2 * 2 * 2 for s in adam_steps)  # epochs*minibatches


def test_resume_refuses_contradicting_flags(tmp_path):
  ppo.train.run(_tiny_config(), tmp_path, progress=False)
  with pytest.raises(ppo.CheckpointError, match='learning_rate'):
    ppo.train.run(_tiny_config(), tmp_path, {'learning_rate': 1e-3},
                  progress=False)


@pytest.mark.parametrize('content', [b'not a checkpoint', b''])
def test_corrupt_checkpoint_error_names_the_file(tmp_path, content):
  path = tmp_path / ppo.train.CHECKPOINT
  path.write_bytes(content)
  with pytest.raises(ppo.CheckpointError, match=str(path)):
    ppo.train.run(_tiny_config(), tmp_path, progress=False)
  with pytest.raises(ppo.CheckpointError, match=str(path)):
    ppo.load_policy(path)


def test_incompatible_checkpoint_error_names_the_file(tmp_path):
  path = tmp_path / 'other.pt'
  torch.save({'format': 'someone-else/3', 'weights': torch.zeros(2)}, path)
  with pytest.raises(ppo.CheckpointError, match=f'{path}.*format'):
    ppo.load_policy(path)
  state = ppo.train.Trainer(_tiny_config()).state_dict()
  state['config']['policy_hidden'] = (7,)
  ppo.save_checkpoint(path, state)
  with pytest.raises(ppo.CheckpointError, match=f'{path}.*weights'):
    ppo.load_policy(path)


def test_killed_run_resumes_from_last_checkpoint(tmp_path):
  args = ['--out', str(tmp_path), '--quiet', '--num-workers', '0',
          '--envs-per-worker', '2', '--num-steps', '16', '--update-epochs',
          '1', '--num-minibatches', '1', '--episode-steps', '20',
          '--checkpoint-every', '1']
  command = [sys.executable, '-m', 'snake_suite.cli', 'train', *args]
  process = subprocess.Popen(command + ['--total-timesteps', '100000'],
                             stdout=subprocess.DEVNULL,
                             stderr=subprocess.DEVNULL)
  checkpoint = tmp_path / ppo.train.CHECKPOINT
  deadline = time.time() + 60
  while time.time() < deadline and not (
      checkpoint.exists() and
      torch.load(checkpoint, weights_only=True)['update'] >= 2):
    time.sleep(0.2)
  process.send_signal(signal.SIGKILL)
  process.wait()
  saved = torch.load(checkpoint, weights_only=True)['update']
  assert saved >= 2
  total = (saved + 1) * 32
  done = subprocess.run(command + ['--total-timesteps', str(total)],
                        capture_output=True, text=True, timeout=120)
  assert done.returncode == 0, done.stderr
  assert f'resuming {checkpoint} at update {saved}' in done.stderr
  final = torch.load(checkpoint, weights_only=True)
  assert final['update'] == saved + 1
  assert [row['update'] for row in final['log']] == list(
      range(1, saved + 2))
  assert not list(tmp_path.glob('*.tmp'))


def test_train_cli_smoke(tmp_path):
  parser = cli.build_parser('train')
  args = parser.parse_args([
      'train', '--out', str(tmp_path), '--quiet', '--total-timesteps', '256',
      '--num-workers', '2', '--envs-per-worker', '2', '--num-steps', '32',
      '--update-epochs', '2', '--num-minibatches', '2',
      '--policy-hidden', '200,200', '--target-kl', 'none'])
  assert args.func(args) == 0
  for name in (ppo.train.CHECKPOINT, ppo.train.LOG_CSV, ppo.train.CURVE_PNG,
               ppo.train.CONFIG_JSON, ppo.PRETRAINED_POLICY,
               ppo.PRETRAINED_CONFIG):
    assert (tmp_path / name).is_file(), name
  rows = (tmp_path / ppo.train.LOG_CSV).read_text().splitlines()
  assert len(rows) == 1 + 2  # header + 256 / (4 envs * 32 steps)
  policy = ppo.load_policy(tmp_path / ppo.PRETRAINED_POLICY)
  assert policy.config.num_workers == 2 and policy.config.target_kl is None


def test_policy_is_deterministic_and_in_range(tmp_path):
  from snake_suite import suite
  ppo.train.run(_tiny_config(), tmp_path, progress=False)
  policy = ppo.load_policy(tmp_path / ppo.train.CHECKPOINT)
  env = suite.load('snake', 'track_velocity',
                   task_kwargs={'target_velocity': 0.15, 'random': 0})
  timestep = env.reset()
  for _ in range(5):
    action = policy(timestep)
    np.testing.assert_array_equal(action, policy(timestep))
    assert action.shape == (ppo.ACT_DIM,) and np.abs(action).max() <= 1.5
    timestep = env.step(action)


def test_load_pretrained_missing_file_is_a_clear_error(monkeypatch):
  monkeypatch.setattr(ppo.checkpoints, 'PRETRAINED_POLICY', 'no_such_policy.pt')
  with pytest.raises(FileNotFoundError, match='no_such_policy.pt'):
    ppo.load_pretrained()


_SHIPPED = importlib.resources.files('snake_suite') / 'pretrained' / (
    ppo.PRETRAINED_POLICY)


@pytest.mark.skipif(not _SHIPPED.is_file(),
                    reason=f'no shipped policy at {_SHIPPED} yet')
def test_load_pretrained_returns_the_shipped_policy():
  policy = ppo.load_pretrained()
  assert isinstance(policy, ppo.PPOPolicy)
  assert policy.config.policy_hidden == (200, 200)


def test_config_field_docs_cover_every_field():
  docs = field_docs(ppo.PPOConfig)
  names = [f.name for f in dataclasses.fields(ppo.PPOConfig)]
  assert set(docs) == set(names) and all(docs.values())
