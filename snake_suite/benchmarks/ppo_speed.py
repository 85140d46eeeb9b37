"""`snake-suite bench-ppo`: PPO training throughput, in-house against SB3.

Two measurements, each side by side in one process so that a background
load slows both alike:

1. Collection throughput of `RolloutWorkers` for several worker counts
   (the learner's policy acting on every copy), in interleaved rounds; the
   median per layout.
2. Training throughput and return of the in-house PPO and of
   Stable-Baselines3's PPO on `gym_env.SnakeGymEnv`, with the same copies,
   schedule, networks and hyperparameters. The two trainings alternate in
   chunks of `--chunk` steps until both reach `--steps`, and the returns
   are compared at the same step count.

Results go to DIR/bench_ppo.json and DIR/bench_ppo.md.
"""

from __future__ import annotations

import dataclasses
import importlib.util
import multiprocessing as mp
import os
import pathlib
import statistics
import time
from typing import Any

import numpy as np
import torch

from snake_suite.agents import ppo
from snake_suite.agents.ppo import ray_rollouts

# (num_workers, envs_per_worker, env_threads) layouts of the worker
# measurement; each has 16 copies, the default batch of 16 x 128 steps.
LAYOUTS = ((0, 16, 1), (0, 16, 2), (2, 8, 1), (4, 4, 1))
# The Ray collection measurement: 16 copies on 1 actor, then on 2.
RAY_LAYOUTS = ((1, 16, 1), (2, 8, 1))


def measure_collection(layouts=LAYOUTS, rounds: int = 3,
                       steps_per_round: int = 128, seed: int = 0,
                       executor: str = 'local') -> list[dict[str, Any]]:
  """Environment steps/s of a rollout for each layout, median of rounds.

  All layouts are started first and then measured round-robin, so that a
  load that comes and goes affects each layout alike. With
  executor='ray' the workers are Ray actors on a local Ray instance (or
  the one already initialised).
  """
  layouts = [tuple(layout) + (1,) * (3 - len(layout)) for layout in layouts]
  results = {layout: [] for layout in layouts}
  trainers, pools = {}, {}
  # Every layout's actors live through the whole measurement, though only
  # one layout steps at a time: the local instance counts a CPU for each.
  ray = (_local_ray(sum(w * t for w, _, t in layouts))
         if executor == 'ray' else None)
  try:
    for workers, per_worker, threads in layouts:
      config = ppo.PPOConfig(num_workers=workers, envs_per_worker=per_worker,
                             env_threads=threads, num_steps=steps_per_round,
                             seed=seed, executor=executor)
      trainer = ppo.train.Trainer(config)
      pool = trainer.make_workers()
      trainer.attach(pool)
      trainers[(workers, per_worker, threads)] = trainer
      pools[(workers, per_worker, threads)] = pool
    for _ in range(rounds):
      for layout in layouts:
        trainer = trainers[layout]
        start = time.perf_counter()
        trainer.collect()
        elapsed = time.perf_counter() - start
        results[layout].append(trainer.config.batch_size / elapsed)
  finally:
    for pool in pools.values():
      pool.close()
    if ray is not None:
      ray.shutdown()
  return [{'executor': executor, 'num_workers': w, 'envs_per_worker': k,
           'env_threads': t, 'steps_per_s': statistics.median(results[(w, k, t)]),
           'rounds': results[(w, k, t)]} for w, k, t in layouts]


def _local_ray(num_cpus: int):
  """A local Ray instance with `num_cpus` CPUs, for the actor layouts."""
  ray, _ = ray_rollouts.init_ray(num_cpus=num_cpus)
  return ray


# --- Memory -------------------------------------------------------------------

def _status_kb(pid: int | str, field: str) -> float:
  """A /proc/PID/status field in kB (VmRSS, VmHWM); NaN off Linux."""
  try:
    for line in pathlib.Path(f'/proc/{pid}/status').read_text().splitlines():
      if line.startswith(field + ':'):
        return float(line.split()[1])
  except OSError:
    pass
  return float('nan')


def _memory_child(config: dict[str, Any], steps: int, queue) -> None:
  config = ppo.PPOConfig.from_dict({**config, 'total_timesteps': steps})
  trainer = ppo.train.Trainer(config)
  workers = trainer.make_workers()
  pids = ['self', *workers.pids]

  def rss_mb(field: str) -> float:
    return sum(_status_kb(p, field) for p in pids) / 1024

  try:
    half = max(1, config.num_updates // 2)
    trainer.train(progress=False, workers=workers, until_update=half)
    middle = rss_mb('VmRSS')
    trainer.train(progress=False, workers=workers)
    queue.put({'steps': trainer.global_step, 'processes': len(pids),
               'copies': config.num_envs,
               'rss_mb_half_way': middle, 'rss_mb_end': rss_mb('VmRSS'),
               'peak_rss_mb': rss_mb('VmHWM')})
  finally:
    workers.close()


def measure_memory(config: ppo.PPOConfig, steps: int) -> dict[str, Any]:
  """Peak RSS of a training of `steps` steps, learner and workers summed.

  It runs in a fresh process, so that nothing else this benchmark built
  counts; the RSS half way and at the end show whether memory grows with
  the run (it should not: rollouts reuse their arrays, and nothing is
  recorded).
  """
  context = mp.get_context('spawn')
  queue = context.Queue()
  process = context.Process(target=_memory_child,
                            args=(config.to_dict(), steps, queue))
  process.start()
  try:
    result = queue.get(timeout=3600)
  finally:
    process.join(timeout=60)
  return result


# --- SB3 side ---------------------------------------------------------------

def check_sb3() -> None:
  """Raises ValueError with the install line if SB3 or gymnasium is missing."""
  for name in ('gymnasium', 'stable_baselines3'):
    if importlib.util.find_spec(name) is None:
      raise ValueError(f'the SB3 comparison needs {name}: pip install '
                       '"snake-suite[gym]" stable-baselines3 (or run with '
                       '--steps 0 for the worker measurement only).')


def _make_sb3(config: ppo.PPOConfig, total_steps: int):
  """SB3 PPO configured like `config`: same copies, schedule, nets, losses."""
  # Local: Stable-Baselines3 and gymnasium are optional (the `bench` extra;
  # `check_sb3` says what to install).
  from stable_baselines3 import PPO
  from stable_baselines3.common import (
    monitor,
    vec_env,
  )

  from snake_suite.wrappers import gym_env

  schedule = ppo.train.target_schedule(config)
  n = config.num_envs

  def make(i):
    # Copy i runs global episodes i, i + n, ... like RolloutWorkers.
    def thunk():
      env = gym_env.SnakeGymEnv(
          task_kwargs={'episode_steps': config.episode_steps,
                       **schedule.task_kwargs(i, n)})
      return monitor.Monitor(env)
    return thunk

  venv = vec_env.VecNormalize(
      vec_env.DummyVecEnv([make(i) for i in range(n)]),
      norm_obs=config.norm_obs, norm_reward=config.norm_reward,
      clip_obs=config.clip_obs, clip_reward=config.clip_reward,
      gamma=config.gamma)
  holder = {}

  def learning_rate(_):
    # The in-house schedule: 1 - update / num_updates, from the step count.
    if not config.anneal_lr or 'model' not in holder:
      return config.learning_rate
    done = max(holder['model'].num_timesteps - config.batch_size, 0)
    return config.learning_rate * (1.0 - done / max(total_steps, 1))

  model = PPO(
      'MlpPolicy', venv, learning_rate=learning_rate,
      n_steps=config.num_steps, batch_size=config.minibatch_size,
      n_epochs=config.update_epochs, gamma=config.gamma,
      gae_lambda=config.gae_lambda, clip_range=config.clip_coef,
      normalize_advantage=config.norm_adv, ent_coef=config.ent_coef,
      vf_coef=config.vf_coef, max_grad_norm=config.max_grad_norm,
      target_kl=config.target_kl, seed=config.seed, device='cpu', verbose=0,
      policy_kwargs={'net_arch': {'pi': list(config.policy_hidden),
                                  'vf': list(config.value_hidden)},
                     'activation_fn': torch.nn.ReLU,
                     'log_std_init': config.init_log_std})
  holder['model'] = model
  return model


def _sb3_returns(model) -> list[float]:
  return [float(info['r']) for info in model.ep_info_buffer]



# The SB3 anchor: one copy, n_steps 2048, minibatch 64, 10 epochs.
SB3_ANCHOR = {'num_workers': 0, 'envs_per_worker': 1, 'num_steps': 2048,
              'num_minibatches': 32}


def _cpu_seconds(pids) -> float:
  """User + system CPU time of processes (Linux /proc; NaN elsewhere)."""
  total = 0.0
  for pid in pids:
    try:
      fields = pathlib.Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1]
    except OSError:
      return float('nan')
    utime, stime = fields.split()[11:13]
    total += (int(utime) + int(stime)) / os.sysconf('SC_CLK_TCK')
  return total


class _Clock:
  """Wall and CPU time of one contender, summed over its pieces."""

  def __init__(self, worker_pids=()):
    self.wall = self.learner_cpu = self.worker_cpu = 0.0
    self._pids = list(worker_pids)

  def __enter__(self):
    self._start = (time.perf_counter(), time.process_time(),
                   _cpu_seconds(self._pids))
    return self

  def __exit__(self, *exc):
    wall, cpu, workers = self._start
    self.wall += time.perf_counter() - wall
    self.learner_cpu += time.process_time() - cpu
    self.worker_cpu += _cpu_seconds(self._pids) - workers

  def summary(self, steps: int, num_workers: int, final_return) -> dict:
    """Measured steps/s and, from CPU time, steps/s on free cores.

    On free cores the learner's serial work (policy, update) adds to the
    workers' stepping, which the workers share: wall = learner CPU + worker
    CPU / workers.
    """
    free_wall = self.learner_cpu + self.worker_cpu / max(num_workers, 1)
    return {'steps': steps, 'seconds': self.wall,
            'steps_per_s': steps / self.wall,
            'cpu_ms_per_step': 1e3 * (self.learner_cpu + self.worker_cpu)
                               / steps,
            'free_cores_steps_per_s': steps / free_wall,
            'final_return': final_return}


def compare_training(config: ppo.PPOConfig, steps: int, chunk: int,
                     anchor: bool = False) -> dict[str, Any]:
  """Trains the PPOs for `steps` each, alternating `chunk`-step pieces.

  Args:
    config: The in-house configuration; SB3 gets the same copies, schedule,
      networks and hyperparameters.
    steps: Environment steps of each training.
    chunk: Steps per piece (a multiple of both batch sizes).
    anchor: Also train SB3 with the issue's anchor layout (`SB3_ANCHOR`).

  Returns:
    Per contender: wall time, steps/s, CPU ms per step, projected steps/s
    on free cores and the last round's mean return; the in-house / SB3
    ratios; after each piece the returns of all, at the same step count.
  """
  config = dataclasses.replace(config, total_timesteps=steps)
  trainer = ppo.train.Trainer(config)
  sb3 = {'sb3': (_make_sb3(config, steps), config)}
  if anchor:
    anchor_config = dataclasses.replace(config, **SB3_ANCHOR)
    sb3['sb3_anchor'] = (_make_sb3(anchor_config, steps), anchor_config)
  curve = []
  workers = trainer.make_workers()
  clocks = {'ours': _Clock(workers.pids), **{k: _Clock() for k in sb3}}
  try:
    target = 0
    while target < steps:
      target = min(target + chunk, steps)
      with clocks['ours']:
        trainer.train(progress=False, workers=workers,
                      until_update=-(-target // config.batch_size))
      point = {'steps': target, 'ours_return': _none_if_nan(
          ppo.train.last_episode_return(trainer.log))}
      for name, (model, model_config) in sb3.items():
        with clocks[name]:
          model.learn(total_timesteps=target - model.num_timesteps,
                      reset_num_timesteps=False)
        point[f'{name}_return'] = _last_round(_sb3_returns(model),
                                              model_config)
      curve.append(point)
      print(f'bench-ppo: {point}', flush=True)
  finally:
    workers.close()
  result = {'steps': steps, 'curve': curve,
            'ours': clocks['ours'].summary(trainer.global_step,
                                           config.num_workers,
                                           curve[-1]['ours_return'])}
  for name, (model, _) in sb3.items():
    result[name] = clocks[name].summary(int(model.num_timesteps), 1,
                                        curve[-1][f'{name}_return'])
    for key in ('steps_per_s', 'free_cores_steps_per_s'):
      result[f'ratio_{key}_vs_{name}'] = (result['ours'][key]
                                          / result[name][key])
  return result


def _none_if_nan(value: float) -> float | None:
  return None if np.isnan(value) else float(value)


def _last_round(returns: list[float], config: ppo.PPOConfig) -> float | None:
  """Mean return of the last episode of every copy (None before any)."""
  return float(np.mean(returns[-config.num_envs:])) if returns else None


def markdown(collection, training, config, memory=None) -> str:
  lines = []
  if collection:
    lines += ['## Rollout workers (collection only, untrained policy)', '',
              '| executor | workers | copies/worker | env threads | steps/s '
              '(median) | rounds |', '|---|---|---|---|---|---|']
  for r in collection:
    rounds = ', '.join(f'{v:.0f}' for v in r['rounds'])
    lines.append(f"| {r.get('executor', 'local')} | {r['num_workers']} | "
                 f"{r['envs_per_worker']} | {r.get('env_threads', 1)} | "
                 f"{r['steps_per_s']:.0f} | {rounds} |")
  ray_rows = [r for r in collection if r.get('executor') == 'ray']
  if len(ray_rows) == 2:
    lines += ['', f"Ray, 2 actors over 1: "
              f"{ray_rows[1]['steps_per_s'] / ray_rows[0]['steps_per_s']:.2f}x"]
  if memory:
    lines += ([''] if lines else []) + [f"## Memory: {memory['copies']} copies, "
              f"{memory['steps']} training steps, {memory['processes']} "
              'processes', '',
              f"peak RSS {memory['peak_rss_mb']:.0f} MB; RSS half way "
              f"{memory['rss_mb_half_way']:.0f} MB, at the end "
              f"{memory['rss_mb_end']:.0f} MB"]
  if training:
    lines += ['', f"## Training, {training['steps']} steps each "
              f"(in-house and SB3: {config.num_envs} copies x "
              f"{config.num_steps} steps, {config.update_epochs} epochs, "
              f"minibatch {config.minibatch_size})", '',
              '| | steps/s (measured) | CPU ms / step | steps/s on free '
              'cores (from CPU) | seconds | return, last round |',
              '|---|---|---|---|---|---|']
    names = [n for n in ('ours', 'sb3', 'sb3_anchor') if n in training]
    for name in names:
      r = training[name]
      lines.append(f"| {name} | {r['steps_per_s']:.0f} | "
                   f"{r['cpu_ms_per_step']:.3f} | "
                   f"{r['free_cores_steps_per_s']:.0f} | {r['seconds']:.0f} "
                   f"| {r['final_return']} |")
    lines.append('')
    for name in names[1:]:
      lines.append(
          f"ours / {name}: {training[f'ratio_steps_per_s_vs_{name}']:.2f}x "
          f"measured, {training[f'ratio_free_cores_steps_per_s_vs_{name}']:.2f}"
          'x on free cores')
  return '\n'.join(lines) + '\n'

