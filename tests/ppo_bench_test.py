"""Tests of `snake-suite bench-ppo` at toy sizes: bounds every measurement
meets (the speeds themselves are not tested)."""

import math
import os
import subprocess
import sys
import time

import pytest

from snake_suite.agents import ppo
from snake_suite.benchmarks import ppo_speed


def test_measure_collection_reports_every_layout():
  results = ppo_speed.measure_collection(layouts=((0, 2), (1, 2), (0, 2, 2)),
                                         rounds=2, steps_per_round=4)
  assert [(r['num_workers'], r['envs_per_worker'], r['env_threads'])
          for r in results] == [(0, 2, 1), (1, 2, 1), (0, 2, 2)]
  for r in results:
    assert len(r['rounds']) == 2 and r['steps_per_s'] > 0
  assert '| local | 0 | 2 | 2 |' in ppo_speed.markdown(results, None, None)


def test_measure_memory_reports_peak_rss_of_learner_and_workers():
  config = ppo.PPOConfig(num_workers=1, envs_per_worker=2, num_steps=8,
                         update_epochs=1, num_minibatches=2, episode_steps=8)
  memory = ppo_speed.measure_memory(config, steps=32)
  assert memory['steps'] == 32 and memory['processes'] == 2
  # A learner with torch and a worker with MuJoCo: well over 100 MB, and
  # the peak is at least the last reading.
  assert 100 < memory['rss_mb_end'] <= memory['peak_rss_mb'] < 4096
  text = ppo_speed.markdown([], None, config, memory)
  assert 'peak RSS' in text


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
  cores = os.cpu_count() or 1
  for name in ('ours', 'sb3'):
    r = result[name]
    cpu_s = r['cpu_ms_per_step'] * r['steps'] / 1e3
    # CPU time is real and cannot exceed wall time on every core (a unit
    # slip or an absolute instead of a differential reading breaks this).
    assert 0 < cpu_s <= r['seconds'] * cores + 0.05, (name, cpu_s)
  # Both ran 32 steps: the speed ratio is the inverse ratio of the times.
  assert result['ratio_steps_per_s_vs_sb3'] == pytest.approx(
      result['sb3']['seconds'] / result['ours']['seconds'])
  table = ppo_speed.markdown([], result, config)
  assert '| sb3 |' in table and 'ours / sb3:' in table


def _cpu_delta(pid: int, seconds: float) -> float:
  before = ppo_speed._cpu_seconds([pid])
  time.sleep(seconds)
  return ppo_speed._cpu_seconds([pid]) - before


def _burn(seconds: float) -> None:
  end = time.process_time() + seconds
  while time.process_time() < end:
    pass


def test_cpu_seconds_agrees_with_the_kernel_and_counts_only_its_pids():
  tick = 2.0 / os.sysconf('SC_CLK_TCK')
  _burn(0.2)  # some CPU time to read.
  times = os.times()
  mine = ppo_speed._cpu_seconds([os.getpid()])
  assert mine == pytest.approx(times.user + times.system, abs=tick)
  busy = subprocess.Popen([sys.executable, '-c', 'while True: pass'])
  idle = subprocess.Popen(['sleep', '60'])
  try:
    time.sleep(0.3)  # past the interpreter's start-up.
    # Even on a loaded machine: a niced CI run at load 8 once gave the busy
    # child 0.03 s of CPU in 0.5 s, so it gets 2 s.
    assert _cpu_delta(busy.pid, 2.0) > 0.05
    assert _cpu_delta(idle.pid, 0.5) <= tick
    both = ppo_speed._cpu_seconds([busy.pid, idle.pid])
    assert both >= ppo_speed._cpu_seconds([idle.pid])
  finally:
    for child in (busy, idle):
      child.kill()
      child.wait()
  # A process that has gone: no reading, not 0.
  assert math.isnan(ppo_speed._cpu_seconds([busy.pid]))


def test_clock_counts_worker_cpu_apart_from_the_learner():
  busy = subprocess.Popen([sys.executable, '-c', 'while True: pass'])
  try:
    time.sleep(0.3)
    clock = ppo_speed._Clock([busy.pid])
    with clock:
      time.sleep(0.4)  # the learner waits while its worker works.
    with clock:  # pieces add up.
      _burn(0.1)
  finally:
    busy.kill()
    busy.wait()
  assert clock.wall >= 0.5
  # The single-threaded worker's CPU, and not the learner's: the learner
  # has only its own 0.1 s of work, the worker up to a core the whole time.
  assert 0.05 < clock.worker_cpu <= clock.wall + 0.05
  assert 0.1 <= clock.learner_cpu < 0.3
