"""PPO-Lagrangian for the velocity tasks: least power, tracking constrained.

`PPOConfig(objective='lagrangian')` trains for the objective the paper's
reward only approximates (docs/ppo.md, "Constrained PPO (PPO-Lagrangian)"):

    minimise E[P]   subject to   |v̄ - v_t| <= tolerance   for every target,

v̄ the episode's mean progress velocity after the protocol's first fifth
(`skip_steps`: 200 of 1000 steps), as `snake-suite evaluate` measures it.
It is PPO-Lagrangian (Ray et al. 2019, "Benchmarking Safe Exploration in
Deep RL"; Stooke et al. 2020) with one multiplier per target velocity:

* reward r = -P / lagrangian_power_scale, P the step's total joint power
  (W), scaled by the return's running std as the task's reward is;
* cost c = |v - v_t|, the step's tracking error (m/s), unscaled, with its
  own critic (`Agent.cost_critic`) and its own GAE (same gamma, lambda
  and time-limit bootstrap);
* policy advantage (A_r - lambda * A_c) / (1 + lambda), lambda that of the
  sample's target (`ppo_update`);
* dual ascent, per target k whose episodes ended in the rollout:
  lambda_k <- max(0, lambda_k + lr * clip(J_k - tol, -tol, tol)), J_k
  the mean |v̄ - v_t| of those episodes (`dual_step`).

The per-step cost is a surrogate: v̄ is an episode mean, and
E|v - v_t| >= |v̄ - v_t| (the gait's oscillation within a cycle adds to
the first). That is why the multipliers follow the episodes' own
|v̄ - v_t|: the shipped policy's rollouts had a per-step error of 0.013
m/s at the end of training, its evaluated |v̄ - v_t| at most 0.0073 m/s,
so a dual step on the per-step mean would call a policy that meets the
constraint infeasible and raise lambda for ever.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from snake_suite.protocol import evaluation

__all__ = ['targets', 'skip_steps', 'rewards', 'EpisodeErrors',
           'target_errors', 'target_index', 'dual_step']


def targets(config) -> np.ndarray:
  """The run's distinct target velocities, ascending: one multiplier each.

  The schedule's values and, with a warm-up, its velocity: every target an
  episode can have (`workers.TargetSchedule`; task_kwargs may not set one).
  """
  values = set(config.schedule)
  if config.warmup_episodes > 0:
    values.add(float(config.warmup_velocity))
  return np.array(sorted(values), np.float64)


def skip_steps(episode_steps: int) -> int:
  """Steps at an episode's start left out of its v̄: the protocol's share
  (`evaluation.SKIP_STEPS` of `evaluation.EPISODE_STEPS`, the start-up)."""
  return episode_steps * evaluation.SKIP_STEPS // evaluation.EPISODE_STEPS


def rewards(power: np.ndarray, config) -> np.ndarray:
  """r = -P / lagrangian_power_scale for total joint powers P (W)."""
  return -np.asarray(power, np.float64) / config.lagrangian_power_scale


class EpisodeErrors:
  """Each copy's running v̄ - v_t, for the episodes' |v̄ - v_t| at their end.

  Args:
    num_envs: Environment copies.
    skip: Steps at an episode's start that do not count (`skip_steps`).
  """

  def __init__(self, num_envs: int, skip: int):
    self.skip = int(skip)
    self.steps = np.zeros(num_envs, np.int64)  # steps of the episode so far.
    self.error_sum = np.zeros(num_envs)  # sum of v - v_t past the skip.

  def add(self, signed_error: np.ndarray, last: np.ndarray) -> np.ndarray:
    """One step of every copy; returns |v̄ - v_t| of the episodes it ended.

    Args:
      signed_error: v - v_t of the step, (n,).
      last: Whether the step ended its copy's episode, (n,) bool.
    """
    counted = self.steps >= self.skip
    self.error_sum[counted] += signed_error[counted]
    self.steps += 1
    # NaN for an episode of no counted step (only one shorter than the skip).
    count = self.steps[last] - self.skip
    ended = np.full(len(count), np.nan)
    np.divide(np.abs(self.error_sum[last]), count, out=ended, where=count > 0)
    self.steps[last], self.error_sum[last] = 0, 0.0
    return ended

  def state_dict(self) -> dict[str, Any]:
    return {'steps': self.steps.copy(), 'error_sum': self.error_sum.copy()}

  def load_state_dict(self, state: dict[str, Any]) -> None:
    steps, error_sum = np.asarray(state['steps']), np.asarray(
        state['error_sum'])
    if steps.shape != self.steps.shape or error_sum.shape != self.steps.shape:
      raise ValueError(f'saved episode errors of shape {steps.shape}, the '
                       f'run has {self.steps.shape} copies')
    self.steps = steps.astype(np.int64)
    self.error_sum = error_sum.astype(np.float64)


def target_index(run_targets: np.ndarray, values: np.ndarray) -> np.ndarray:
  """Index into `run_targets` of each target velocity in `values`.

  Raises:
    ValueError: A value that is none of the run's targets.
  """
  values = np.asarray(values, np.float64)
  index = np.clip(np.searchsorted(run_targets, values), 0,
                  len(run_targets) - 1)
  unknown = run_targets[index] != values
  if unknown.any():
    raise ValueError(f'target velocity {float(values[unknown].flat[0])!r} '
                     f"is none of the run's targets {run_targets.tolist()}.")
  return index


def target_errors(errors: np.ndarray, episode_targets: np.ndarray,
                  run_targets: np.ndarray) -> np.ndarray:
  """J_k: the mean |v̄ - v_t| of the ended episodes of each target (NaN for
  a target none of whose episodes ended; NaN errors do not count)."""
  errors = np.asarray(errors, np.float64)
  keep = ~np.isnan(errors)
  index = target_index(run_targets, np.asarray(episode_targets)[keep])
  total = np.bincount(index, errors[keep], len(run_targets))
  count = np.bincount(index, minlength=len(run_targets))
  out = np.full(len(run_targets), np.nan)
  np.divide(total, count, out=out, where=count > 0)
  return out


def dual_step(multipliers: np.ndarray, errors: np.ndarray,
              config) -> np.ndarray:
  """lambda_k <- max(0, lambda_k + lr * clip(J_k - tol, -tol, tol)).

  Projected gradient ascent on the dual of each target's constraint, its
  step clipped to +-lr * tol: J_k - tol lies in [-tol, v_t] (up to 25 tol
  at 0.25 m/s while the snake does not move yet), so unclipped the
  multipliers would climb far faster than they can fall (at most lr * tol
  per step) and lag for most of the run once the constraint holds. Targets
  with no ended episode (J_k NaN) keep theirs.
  """
  tol = config.lagrangian_tolerance
  violation = np.clip(np.nan_to_num(np.asarray(errors) - tol, nan=0.0),
                      -tol, tol)
  return np.maximum(0.0, multipliers + config.lagrangian_lr * violation)
