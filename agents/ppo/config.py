"""Every hyperparameter of a PPO run: `PPOConfig`, checked when it is made.

A bad flag or API argument fails before any work, naming the field; a
config is saved with its checkpoints (`ppo.checkpoints`) as a plain dict.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Callable

import numpy as np

from snake_suite.tasks import snake

EXECUTORS = ('local', 'ray')
# What a run optimises (`PPOConfig.objective`): the task's reward, or least
# power under the tracking constraint (docs/ppo.md, "Constrained PPO
# (PPO-Lagrangian)").
OBJECTIVES = ('reward', 'lagrangian')
# The tasks whose constraint |v̄ - v_t| <= tolerance is their objective: the
# velocity-tracking ones (the follow_* tasks track a position instead).
LAGRANGIAN_TASKS = ('track_velocity', 'track_velocity_torque',
                    'track_velocity_wheelless')


@dataclasses.dataclass
class PPOConfig:
  """Every hyperparameter of a training run; saved with its checkpoints."""

  seed: int = 1
  """Seeds torch (weights, action noise, minibatches) and the environments."""
  domain: str = 'snake'
  """Suite domain of the training environment."""
  task: str = 'track_velocity'
  """Task of the domain (`snake-suite list`)."""
  task_kwargs: dict = dataclasses.field(default_factory=dict)
  """Task or snake constants, e.g. {"n_modules": 12} (JSON on the CLI)."""
  total_timesteps: int = 3_000_000
  """Environment steps of the whole run (the paper's 3 M)."""
  num_workers: int = 2
  """Worker processes stepping environment copies (0: in the learner)."""
  envs_per_worker: int = 8
  """Environment copies per worker; the policy acts on all in one batch."""
  executor: str = 'local'
  """Where the copies step: 'local' (worker processes on this machine) or
  'ray' (num_workers rollout actors on a Ray cluster, each holding a copy
  of the policy; `ray_rollouts`)."""
  ray_address: str | None = None
  """The Ray cluster (HOST:PORT of `ray start --head`, or 'auto'); None
  starts a local Ray instance, or uses RAY_ADDRESS if set."""
  env_threads: int = 1
  """Threads stepping the physics of each worker's copies (the vector
  env's nthread). With num_workers=0, 2 runs all copies' physics on two
  cores in one process."""
  num_steps: int = 128
  """Steps per copy per rollout; batch = num_steps * number of copies."""
  learning_rate: float = 3e-4
  """Adam step size."""
  anneal_lr: bool = True
  """Decay the learning rate linearly to 0 over the run."""
  gamma: float = 0.99
  """Discount factor."""
  gae_lambda: float = 0.95
  """lambda of generalised advantage estimation."""
  num_minibatches: int = 4
  """Minibatches per epoch; minibatch = batch / num_minibatches."""
  update_epochs: int = 10
  """Passes over each batch."""
  norm_adv: bool = True
  """Normalise advantages per minibatch."""
  clip_coef: float = 0.2
  """Surrogate clipping epsilon."""
  clip_vloss: bool = False
  """Clip value updates too (SB3 leaves this off: it depends on reward scale)."""
  ent_coef: float = 0.0
  """Entropy bonus coefficient."""
  vf_coef: float = 0.5
  """Value loss coefficient."""
  max_grad_norm: float = 0.5
  """Global gradient norm clip."""
  target_kl: float | None = None
  """Stop an update's epochs once approx_kl exceeds this (None: never)."""
  policy_hidden: tuple[int, ...] = (200, 200)
  """Hidden ReLU layers of the policy (the paper's 26-200-200-8)."""
  value_hidden: tuple[int, ...] = (200, 200)
  """Hidden ReLU layers of the separate value network."""
  init_log_std: float = -1.6
  """Initial log std of the action noise (std 0.2 of the +-1.5 range). In
  200 k-step pilots, -0.5 (std 0.6) stayed at 21 W, the noise jerking the
  servos, and its mean action did not move the snake; -1.6 was at 6.6 W
  after 100 k steps."""
  norm_obs: bool = True
  """Running mean/std normalisation of observations."""
  norm_reward: bool = True
  """Scale rewards by the running std of the discounted return (SB3)."""
  clip_obs: float = 10.0
  """Clip normalised observations to +-clip_obs."""
  clip_reward: float = 10.0
  """Clip scaled rewards to +-clip_reward."""
  schedule: tuple[float, ...] = snake.TRAINING_SCHEDULE
  """Target velocities, m/s, iterated one per episode (the paper's)."""
  warmup_episodes: int = 100
  """The first episodes all use warmup_velocity (the paper: 100)."""
  warmup_velocity: float = 0.10
  """Target velocity of the warm-up episodes, m/s."""
  episode_steps: int = snake.EPISODE_STEPS
  """Control steps per episode."""
  checkpoint_every: int = 10
  """Write a checkpoint every this many updates (and at the end)."""
  torch_threads: int = 1
  """Torch threads of the update phase. 2 is 1.6x faster on an idle 2-core
  machine but 20x slower when another process holds a core (OpenMP threads
  wait for each other), so 1 by default."""
  objective: str = 'reward'
  """What the policy optimises: 'reward' (the task's reward: the paper's)
  or 'lagrangian' (PPO-Lagrangian: least joint power subject to
  |v̄ - v_t| <= lagrangian_tolerance for every target, one Lagrange
  multiplier per target learned by dual ascent; local executor, velocity
  tasks only)."""
  lagrangian_tolerance: float = 0.01
  """Objective lagrangian: the constraint |v̄ - v_t| <= this, m/s (the
  paper's claim: tracking within 0.01 m/s)."""
  lagrangian_init: float = 1.0
  """Objective lagrangian: initial multiplier of every target, >= 0 (1:
  power and tracking advantages weigh equally at the start)."""
  lagrangian_lr: float = 10.0
  """Objective lagrangian: dual ascent step per m/s of violation, lambda +=
  lr * clip(J - tolerance, -tolerance, tolerance) per update in which the
  target's episodes ended (10: at most 0.1 per step at 0.01 m/s)."""
  lagrangian_power_scale: float = 50.0
  """Objective lagrangian: the reward is -P / this, W (50: the shipped
  policy's mean training power was 46 W)."""
  lagrangian_start_step: int = 0
  """Objective lagrangian: environment steps trained on the task's reward
  (the paper's) before the Lagrangian objective takes over, a curriculum
  within the same budget. Meanwhile the cost critic learns and the
  multipliers hold lagrangian_init; at the switch the reward's running
  scale restarts. 0: Lagrangian from the first step (from a standing
  start, runs stood still: docs/ppo.md)."""

  def __post_init__(self):
    self.policy_hidden = tuple(int(h) for h in self.policy_hidden)
    self.value_hidden = tuple(int(h) for h in self.value_hidden)
    self.schedule = tuple(float(v) for v in self.schedule)
    for name, (check, wanted) in _FIELD_RULES.items():
      value = getattr(self, name)
      if not check(value):
        raise ValueError(f'PPOConfig.{name} (--{name.replace("_", "-")}) '
                         f'must be {wanted}, got {value!r}.')
    if self.objective == 'lagrangian':
      if self.executor != 'local':
        raise ValueError(
            "PPOConfig.objective lagrangian runs with executor 'local' only "
            '(--executor local): the Ray rollout actors do not return the '
            'cost critic\'s values or the signed tracking error it needs.')
      if self.domain != 'snake' or self.task not in LAGRANGIAN_TASKS:
        raise ValueError(
            f'PPOConfig.objective lagrangian constrains velocity tracking: '
            f'task must be one of {LAGRANGIAN_TASKS} of domain snake, got '
            f'{self.domain}/{self.task}.')
    else:
      changed = [f.name for f in dataclasses.fields(self)
                 if f.name.startswith('lagrangian_')
                 and getattr(self, f.name) != f.default]
      if changed:
        flags = ', '.join('--' + n.replace('_', '-') for n in changed)
        raise ValueError(f'PPOConfig.{changed[0]} ({flags}) applies only '
                         "with objective 'lagrangian' (--objective "
                         f'lagrangian); objective is {self.objective!r}.')
    if (self.lagrangian_start_step and
        self.lagrangian_start_step >= self.total_timesteps):
      raise ValueError(
          f'PPOConfig.lagrangian_start_step (--lagrangian-start-step) must '
          f'be below total_timesteps {self.total_timesteps}, got '
          f'{self.lagrangian_start_step}: the Lagrangian phase would never '
          'start.')
    if self.executor == 'ray' and self.num_workers < 1:
      raise ValueError('PPOConfig.executor ray needs num_workers >= 1 '
                       '(--num-workers: the rollout actors).')
    if self.batch_size % self.num_minibatches:
      raise ValueError(f'batch_size {self.batch_size} (num_steps * num_envs) '
                       f'must be divisible by num_minibatches '
                       f'{self.num_minibatches}.')

  @property
  def num_envs(self) -> int:
    return max(self.num_workers, 1) * self.envs_per_worker

  @property
  def batch_size(self) -> int:
    return self.num_steps * self.num_envs

  @property
  def minibatch_size(self) -> int:
    return self.batch_size // self.num_minibatches

  @property
  def num_updates(self) -> int:
    return max(1, -(-self.total_timesteps // self.batch_size))

  def to_dict(self) -> dict[str, Any]:
    return dataclasses.asdict(self)

  @classmethod
  def from_dict(cls, values: dict[str, Any]) -> 'PPOConfig':
    fields = {f.name for f in dataclasses.fields(cls)}
    unknown = set(values) - fields
    if unknown:
      raise ValueError(f'unknown PPOConfig fields {sorted(unknown)}.')
    return cls(**values)


def _is_int(minimum: int, maximum: float = math.inf):
  return lambda v: isinstance(v, (int, np.integer)) and not isinstance(
      v, bool) and minimum <= v <= maximum


# The longest run a config accepts: 3,000 times the paper's 3 M steps,
# about two months at 2,000 vector steps/s (docs/benchmarks.md, "Speed"); beyond it a typo
# (10**30) would only be found out as a run that never ends.
MAX_TOTAL_TIMESTEPS = 10**10


def _is_float(low: float, high: float = math.inf, low_open: bool = True):
  def check(v) -> bool:
    if isinstance(v, bool) or not isinstance(v, (int, float, np.number)):
      return False
    v = float(v)
    return (math.isfinite(v) and (v > low if low_open else v >= low)
            and v <= high)
  return check


# Valid values of the fields, checked when a config is made, so that a bad
# flag or API argument fails before any work (and names the field).
_FIELD_RULES: dict[str, tuple[Callable[[Any], bool], str]] = {
    'total_timesteps': (_is_int(1, MAX_TOTAL_TIMESTEPS),
                        f'an integer in [1, {MAX_TOTAL_TIMESTEPS:.0e}] '
                        '(MAX_TOTAL_TIMESTEPS)'),
    **{name: (_is_int(1), 'an integer >= 1') for name in (
        'envs_per_worker', 'num_steps', 'num_minibatches',
        'update_epochs', 'episode_steps', 'checkpoint_every',
        'torch_threads', 'env_threads')},
    **{name: (_is_int(0), 'an integer >= 0') for name in (
        'num_workers', 'warmup_episodes', 'seed')},
    **{name: (_is_float(0.0, 1.0), 'in (0, 1]') for name in (
        'gamma', 'gae_lambda')},
    **{name: (_is_float(0.0), 'a finite number > 0') for name in (
        'learning_rate', 'clip_coef', 'max_grad_norm', 'clip_obs',
        'clip_reward', 'warmup_velocity')},
    **{name: (_is_float(0.0, low_open=False), 'a finite number >= 0')
       for name in ('ent_coef', 'vf_coef')},
    'init_log_std': (_is_float(-math.inf), 'a finite number'),
    'target_kl': (lambda v: v is None or _is_float(0.0)(v),
                  'None or a finite number > 0'),
    'schedule': (lambda v: len(v) > 0 and all(map(_is_float(0.0), v)),
                 'a non-empty list of target velocities > 0'),
    'policy_hidden': (lambda v: all(h >= 1 for h in v), 'layer sizes >= 1'),
    'executor': (lambda v: v in EXECUTORS, f'one of {EXECUTORS}'),
    'objective': (lambda v: v in OBJECTIVES, f'one of {OBJECTIVES}'),
    **{name: (_is_float(0.0), 'a finite number > 0') for name in (
        'lagrangian_tolerance', 'lagrangian_lr', 'lagrangian_power_scale')},
    'lagrangian_init': (_is_float(0.0, low_open=False),
                        'a finite number >= 0'),
    'lagrangian_start_step': (_is_int(0, MAX_TOTAL_TIMESTEPS),
                              'an integer >= 0'),
    'ray_address': (lambda v: v is None or (isinstance(v, str) and v.strip()),
                    'None or a Ray address HOST:PORT'),
    'value_hidden': (lambda v: all(h >= 1 for h in v), 'layer sizes >= 1'),
}
