"""PPO collection on Ray actors: deterministic, resumable, refused when wrong."""

import pathlib

import numpy as np
import pytest
import torch

from snake_suite.agents.ppo import checkpoints, ray_rollouts, train
from snake_suite.agents.ppo.config import PPOConfig

ray = pytest.importorskip('ray')

TINY = dict(executor='ray', num_workers=2, envs_per_worker=2, num_steps=16,
            num_minibatches=2, update_epochs=1, episode_steps=20,
            warmup_episodes=2, checkpoint_every=1, total_timesteps=3 * 64)


@pytest.fixture(scope='module', autouse=True)
def local_cluster():
  """One local Ray instance for the module (starting one takes seconds)."""
  ray_rollouts.init_ray(num_cpus=2)
  yield
  ray.shutdown()


def _train(tmp: pathlib.Path, **overrides) -> train.Trainer:
  trainer = train.Trainer(PPOConfig(**{**TINY, **overrides}))
  tmp.mkdir(parents=True)
  trainer.train(tmp, progress=False)
  return trainer


def _equal(a: train.Trainer, b: train.Trainer) -> bool:
  sa, sb = a.agent.state_dict(), b.agent.state_dict()
  return all(torch.equal(sa[k], sb[k]) for k in sa)


def test_same_seed_and_actors_give_the_same_weights(tmp_path):
  first = _train(tmp_path / 'a')
  second = _train(tmp_path / 'b')
  assert first.global_step == second.global_step == 192
  assert _equal(first, second)
  assert [r['episode_return'] for r in first.log] == [
      r['episode_return'] for r in second.log]
  # The actors really collected: episodes ended and the statistics moved.
  assert first.episodes > 4 and not np.allclose(first.obs_rms.mean, 0.0)
  other_seed = _train(tmp_path / 'c', seed=2)
  assert not _equal(first, other_seed)


def test_resume_from_a_checkpoint_continues_exactly(tmp_path):
  whole = _train(tmp_path / 'whole')
  part = train.Trainer(PPOConfig(**TINY))
  (tmp_path / 'part').mkdir()
  part.train(tmp_path / 'part', progress=False, until_update=1)
  state = checkpoints.load_checkpoint(tmp_path / 'part' / train.CHECKPOINT)
  resumed = train.Trainer(PPOConfig(**TINY), state=state)
  resumed.train(tmp_path / 'part', progress=False)
  assert _equal(whole, resumed)


def test_a_ray_checkpoint_resumed_locally_is_refused(tmp_path):
  part = train.Trainer(PPOConfig(**TINY))
  (tmp_path / 'part').mkdir()
  part.train(tmp_path / 'part', progress=False, until_update=1)
  state = checkpoints.load_checkpoint(tmp_path / 'part' / train.CHECKPOINT)
  local = train.Trainer(PPOConfig(**{**TINY, 'executor': 'local'}),
                        state=state)
  with pytest.raises(ValueError, match='resume this run with executor ray'):
    local.train(tmp_path / 'part', progress=False)


def test_more_actors_than_cpus_is_refused_not_hung():
  trainer = train.Trainer(PPOConfig(**{**TINY, 'num_workers': 3}))
  with pytest.raises(ValueError, match='has 2 CPUs; 3 rollout actors'):
    trainer.make_workers()


def test_ray_needs_actors():
  with pytest.raises(ValueError, match='num_workers >= 1'):
    PPOConfig(**{**TINY, 'num_workers': 0})
  with pytest.raises(ValueError, match='executor'):
    PPOConfig(**{**TINY, 'executor': 'slurm'})
