"""Exact PPO resume: killed, interrupted and resumed runs end where
uninterrupted ones do, bit for bit, and Ctrl-C exits with one line."""

import io
import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import torch

from snake_suite.agents import ppo
from snake_suite.agents.ppo import workers

UPDATES = 6
# Columns of log.csv that do not measure time.
_LOG_RESULTS = [k for k in ppo.train.LOG_FIELDS
                if k not in ('time_s', 'sps', 'collect_s', 'update_s')]


def _overrides(num_workers: int) -> dict:
  """A tiny run whose episodes (20 steps) straddle the 16-step rollouts and
  whose warm-up (5 episodes) ends mid-run."""
  num_envs = max(num_workers, 1) * 2
  return dict(seed=3, num_workers=num_workers, envs_per_worker=2,
              num_steps=16, total_timesteps=UPDATES * 16 * num_envs,
              update_epochs=1, num_minibatches=1, episode_steps=20,
              warmup_episodes=5, checkpoint_every=1)


def _assert_same_weights(state: dict, expected: dict) -> None:
  assert state.keys() == expected.keys()
  for key in expected:
    assert torch.equal(state[key], expected[key]), key


def _assert_same_log(log: list, expected: list) -> None:
  for key in _LOG_RESULTS:
    np.testing.assert_array_equal([row[key] for row in log],
                                  [row[key] for row in expected], key)


def _uninterrupted(overrides: dict) -> ppo.train.Trainer:
  trainer = ppo.train.Trainer(ppo.PPOConfig(**overrides))
  trainer.train(progress=False)
  return trainer


@pytest.mark.parametrize('num_workers', [0, 2])
def test_worker_state_round_trip_steps_on_bit_for_bit(num_workers):
  spec = workers.EnvSpec(task_kwargs=(('episode_steps', 5),))
  schedule = workers.TargetSchedule((0.05, 0.2, 0.15), warmup_episodes=3)
  n = max(num_workers, 1) * 2
  actions = np.random.default_rng(0).uniform(-1.5, 1.5, (20, n, ppo.ACT_DIM))
  with workers.RolloutWorkers(spec, num_workers, 2, seed=0,
                              target_schedule=schedule) as pool:
    pool.reset()
    for a in actions[:7]:  # mid-episode, after one episode end.
      pool.step(a)
    # Through a weights_only file, as in a checkpoint.
    buffer = io.BytesIO()
    torch.save(ppo.checkpoints.tensor_tree(pool.state_dict()), buffer)
    buffer.seek(0)
    state = ppo.checkpoints.numpy_tree(torch.load(buffer, weights_only=True))
    # Another seed and first episode: the state overrides both.
    with workers.RolloutWorkers(spec, num_workers, 2, seed=9,
                                first_episode=40,
                                target_schedule=schedule) as copy:
      copy.load_state_dict(state)
      for a in actions[7:]:  # over three more episode ends.
        expected, out = pool.step(a), copy.step(a)
        for field in out._fields:
          np.testing.assert_array_equal(getattr(out, field),
                                        getattr(expected, field), field)
      assert copy.episodes_started() == pool.episodes_started()


def test_worker_state_of_another_layout_is_refused():
  spec = workers.EnvSpec(task_kwargs=(('episode_steps', 5),))
  with workers.RolloutWorkers(spec, 0, 2, seed=0) as pool:
    pool.reset()
    state = pool.state_dict()
  with workers.RolloutWorkers(spec, 0, 3, seed=0) as other:
    with pytest.raises(ValueError, match='2 copies'):
      other.load_state_dict(state)


def test_trainer_resumed_from_a_checkpoint_matches_an_uninterrupted_one(
    tmp_path):
  overrides = _overrides(0)
  reference = _uninterrupted(overrides)
  trainer = ppo.train.Trainer(ppo.PPOConfig(**overrides))
  trainer.train(progress=False, until_update=2)
  path = tmp_path / 'checkpoint.pt'
  ppo.save_checkpoint(path, trainer.state_dict())
  state = ppo.load_checkpoint(path)  # weights_only
  resumed = ppo.train.Trainer(state['config'], state)
  # Twice: the trainer itself keeps its episodes between calls too.
  resumed.train(progress=False, until_update=4)
  resumed.train(progress=False)
  _assert_same_weights(resumed.agent.state_dict(),
                       reference.agent.state_dict())
  np.testing.assert_array_equal(resumed.obs_rms.mean, reference.obs_rms.mean)
  assert resumed.ret_rms.var == reference.ret_rms.var
  _assert_same_log(resumed.log, reference.log)


# `ppo.train.run` that SIGKILLs its own process `steps` environment steps
# after writing the checkpoint of update `after` (0 steps: at once).
_KILLED_RUN = """
import json, os, signal, sys
from snake_suite.agents import ppo
from snake_suite.agents.ppo import checkpoints, workers
out, overrides, after, steps = sys.argv[1:]
after, steps = int(after), int(steps)
save, step, armed = checkpoints.save_checkpoint, workers.RolloutWorkers.step, []

def die():
  os.kill(os.getpid(), signal.SIGKILL)

def save_and_arm(path, state):
  save(path, state)
  if state.get('update') == after:
    armed.append(steps)
    if not steps:
      die()

def step_or_die(self, actions):
  if armed:
    if not armed[0]:
      die()
    armed[0] -= 1
  return step(self, actions)

checkpoints.save_checkpoint = save_and_arm
workers.RolloutWorkers.step = step_or_die
ppo.train.run(ppo.PPOConfig(**json.loads(overrides)), out, progress=False)
"""


def test_killed_twice_and_resumed_run_ends_with_identical_weights(tmp_path):
  # Worker processes (the test above resumes num_workers=0 in process).
  overrides = _overrides(2)
  checkpoint = tmp_path / ppo.train.CHECKPOINT

  def run(after: int, steps: int) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, '-c', _KILLED_RUN, str(tmp_path),
         json.dumps(overrides), str(after), str(steps)],
        capture_output=True, text=True, timeout=120)

  # Killed right after the checkpoint of update 2, then 5 steps into
  # update 5 (its checkpoint is update 4's), then run to the end.
  for after, steps in ((2, 0), (4, 5)):
    killed = run(after, steps)
    assert killed.returncode == -signal.SIGKILL, killed.stderr
    assert torch.load(checkpoint, weights_only=True)['update'] == after
  done = run(-1, 0)
  assert done.returncode == 0, done.stderr
  assert f'resuming {checkpoint} at update 4' in done.stderr
  final = torch.load(checkpoint, weights_only=True)
  assert final['update'] == UPDATES
  reference = _uninterrupted(overrides)
  _assert_same_weights(final['agent'], reference.agent.state_dict())
  _assert_same_log(final['log'], reference.log)


def _log_rows(path) -> int:
  return max(len(path.read_text().splitlines()) - 1, 0) if path.exists() else 0


def _default_sigint() -> None:
  signal.signal(signal.SIGINT, signal.SIG_DFL)


def test_ctrl_c_checkpoints_the_last_update_and_exits_with_one_line(
    tmp_path):
  # No periodic checkpoint: the one on disk is the interrupt's. With a
  # constant learning rate the budget does not change the weights, so the
  # resumed run can be compared with a short uninterrupted one.
  overrides = dict(_overrides(2), anneal_lr=False)
  flags = []
  for key, value in overrides.items():
    if key not in ('total_timesteps', 'checkpoint_every'):
      flags += ['--' + key.replace('_', '-'), str(value)]
  command = [sys.executable, '-m', 'snake_suite.cli', 'train', '--out',
             str(tmp_path), '--quiet', '--checkpoint-every', '1000', *flags]
  # Its own process group, which a terminal's Ctrl-C signals as a whole:
  # the learner and its workers.
  # SIGINT as a terminal's foreground job has it: a test run started in the
  # background of a non-interactive shell inherits SIGINT ignored, and the
  # trainer (rightly) keeps an inherited SIG_IGN, as nohup expects.
  process = subprocess.Popen(command + ['--total-timesteps', '10000000'],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                             text=True, start_new_session=True,
                             preexec_fn=_default_sigint)
  log = tmp_path / ppo.train.LOG_CSV
  deadline = time.time() + 120
  while time.time() < deadline and _log_rows(log) < 2:
    time.sleep(0.1)
  os.killpg(process.pid, signal.SIGINT)
  _, stderr = process.communicate(timeout=60)
  assert process.returncode == 130, stderr
  assert 'Traceback' not in stderr
  assert stderr.strip().splitlines()[-1] == 'snake-suite train: interrupted.'
  checkpoint = tmp_path / ppo.train.CHECKPOINT
  saved = torch.load(checkpoint, weights_only=True)['update']
  # The last completed update: all in log.csv, perhaps one not yet logged.
  assert saved >= 2 and saved - _log_rows(log) in (0, 1)
  assert not list(tmp_path.glob('.*.tmp'))

  total = (saved + 1) * 64
  done = subprocess.run(command + ['--total-timesteps', str(total)],
                        capture_output=True, text=True, timeout=120)
  assert done.returncode == 0, done.stderr
  assert f'resuming {checkpoint} at update {saved}' in done.stderr
  final = torch.load(checkpoint, weights_only=True)
  assert final['update'] == saved + 1
  reference = _uninterrupted(dict(overrides, total_timesteps=total))
  _assert_same_weights(final['agent'], reference.agent.state_dict())
  _assert_same_log(final['log'], reference.log)
