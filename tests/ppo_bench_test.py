"""Tests of `snake-suite bench-ppo` at toy sizes (the numbers are not tested)."""

import pytest

from snake_suite.agents import ppo
from snake_suite.benchmarks import ppo_speed


def test_measure_collection_reports_every_layout():
  results = ppo_speed.measure_collection(layouts=((0, 2), (1, 2)), rounds=2,
                                         steps_per_round=4)
  assert [(r['num_workers'], r['envs_per_worker']) for r in results] == [
      (0, 2), (1, 2)]
  for r in results:
    assert len(r['rounds']) == 2 and r['steps_per_s'] > 0


def test_compare_training_runs_all_to_the_same_step_count():
  pytest.importorskip('stable_baselines3',
                      reason='the SB3 side needs stable-baselines3')
  config = ppo.PPOConfig(num_workers=1, envs_per_worker=2, num_steps=8,
                         update_epochs=1, num_minibatches=2, episode_steps=8)
  result = ppo_speed.compare_training(config, steps=32, chunk=16)
  assert result['ours']['steps'] == result['sb3']['steps'] == 32
  assert [point['steps'] for point in result['curve']] == [16, 32]
  # Episodes of 8 steps: both sides have finished episodes to compare.
  assert result['ours']['final_return'] is not None
  assert result['sb3']['final_return'] is not None
  for name in ('ours', 'sb3'):
    assert result[name]['cpu_ms_per_step'] > 0
  assert result['ratio_steps_per_s_vs_sb3'] > 0
  table = ppo_speed.markdown([], result, config)
  assert '| sb3 |' in table and 'ours / sb3:' in table


def test_cpu_seconds_reads_this_process():
  import os
  assert ppo_speed._cpu_seconds([os.getpid()]) > 0
