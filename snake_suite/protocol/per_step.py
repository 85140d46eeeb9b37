"""How steady a controller's velocity is from one control step to the next.

The protocol's figures are episode means. The reward, though, is paid per
step on that step's velocity reading, and the suite's r_v = max(0, 1 -
|v_t - v| / a1) ** (1 / a2) is clipped at zero. A reading that a controller
can make jump from step to step is therefore open to gaming: steps read
close to v_t earn nearly the whole r_v, steps that read far off cost
nothing below zero, so a policy can collect reward while its mean progress
stays far from v_t. The authors' reading (the head's approach to a point
2 m ahead, its end one substep stale) is such a reading: the head is the
lightest part of the body and the policy moves it directly. The centre of
mass's progress is not. The authors' own r_v has no floor
(`velocity_reward_shape='authors'`), so far-off steps cost them reward; both
shapes are reported.

`per_step_readings` measures this on the protocol's replicate episodes:
per episode the mean of each reading, its per-step standard deviation, the
fraction of steps whose reading lies within `band` of v_t, and the mean
r_v the reading would pay, clipped and unclipped. `docs/comparison.md`
("A PPO trained on the paper's scale") reports it for the policies trained
on either reading.
"""

from __future__ import annotations

from typing import Callable, Iterable, Mapping

import dm_env
import numpy as np
import pandas as pd

from snake_suite.protocol import evaluation, replicates
from snake_suite.tasks import snake

__all__ = ['READINGS', 'BAND_MPS', 'per_step_readings', 'summarise']

# Trajectory series of each velocity reading (`snake.VELOCITY_READINGS`).
READINGS = {'com_progress': 'velocity', 'head_progress': 'head_progress',
            'authors': 'authors_velocity'}
# Half-width of the band counted as "on target": a tenth of a1, where r_v
# still pays (1 - 0.1) ** 5 = 0.59 of its maximum; chosen, not published.
BAND_MPS = 0.1 * snake.A1


def _check(targets: list[float], band: float) -> None:
  if not targets:
    raise ValueError('targets must name at least one target velocity.')
  for t in targets:
    if not np.isfinite(t) or t <= 0:
      raise ValueError(f'every target velocity must be finite and > 0, '
                       f'got {t!r}.')
  if not np.isfinite(band) or band <= 0:
    raise ValueError(f'band must be finite and > 0 (m/s), got {band!r}.')


def per_step_readings(policy: Callable[[dm_env.TimeStep], np.ndarray],
                      targets: Iterable[float],
                      protocol: replicates.Replicates = replicates.REPORT,
                      steps: int = evaluation.EPISODE_STEPS,
                      skip: int = evaluation.SKIP_STEPS,
                      band: float = BAND_MPS,
                      task_kwargs: Mapping | None = None) -> pd.DataFrame:
  """Per-step statistics of every reading on the protocol's replicates.

  Args:
    policy: The controller, `policy(timestep) -> action`.
    targets: Target velocities v_t, m/s.
    protocol: The replicate episodes (seeds and initial joint noise).
    steps, skip: Episode length and the leading steps left out.
    band: Half-width of the on-target band, m/s.
    task_kwargs: Further task options (e.g. the reward's reading).

  Returns:
    One row per target, replicate and reading: its mean, per-step sd,
    fraction of steps within `band` of v_t, and mean r_v (clipped, and
    unclipped as the authors' code pays it), over the steps after
    `skip`. The means equal the protocol's `EvalResult` figures.
  """
  targets = [float(t) for t in targets]
  _check(targets, band)
  evaluation.check_protocol(steps, skip)
  kwargs = protocol.task_kwargs(task_kwargs)
  rows = []
  for target in targets:
    for r, seed in enumerate(protocol.seeds):
      _, trajectory = evaluation.evaluate(policy, target, steps, skip, seed,
                                          kwargs, trajectory=True)
      for reading, field in READINGS.items():
        v = np.asarray(getattr(trajectory, field))[skip:]
        rows.append({
            'target_velocity_mps': target, 'replicate': r, 'seed': seed,
            'reading': reading, 'mean_mps': float(v.mean()),
            'step_sd_mps': float(v.std()),
            'on_target_fraction': float(np.mean(np.abs(v - target) <= band)),
            'mean_velocity_reward': float(np.mean(
                [snake.velocity_reward(target, x) for x in v])),
            'mean_velocity_reward_unclipped': float(np.mean(
                [snake.velocity_reward(target, x, clipped=False)
                 for x in v]))})
  return pd.DataFrame(rows)


def summarise(table: pd.DataFrame) -> pd.DataFrame:
  """Means over the replicates per target and reading, with the range of
  the replicates' means (min, max)."""
  grouped = table.groupby(['target_velocity_mps', 'reading'], sort=True)
  out = grouped[['mean_mps', 'step_sd_mps', 'on_target_fraction',
                 'mean_velocity_reward',
                 'mean_velocity_reward_unclipped']].mean()
  out['mean_min_mps'] = grouped['mean_mps'].min()
  out['mean_max_mps'] = grouped['mean_mps'].max()
  out['replicates'] = grouped.size()
  return out.reset_index()
