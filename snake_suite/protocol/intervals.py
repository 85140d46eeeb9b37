"""Confidence intervals for the protocol's replicated figures.

Single episodes of this robot are chaotic (a 1e-6 rad nudge of the initial
joint angles moves a fast gait's velocity by 4-28 %), so every figure the
suite reports is a mean over replicate episodes with a 95 % interval, and a
difference is called real only when its interval excludes zero.

The intervals are scipy's bootstrap (`scipy.stats.bootstrap`, BCa, 9999
resamples) with a fixed generator, so the same replicates always give the
same interval, bit for bit, which is what lets `reproduce` check them.
Where every replicate is equal (slow gaits are not chaotic: their K
episodes agree to the last digit) the bootstrap is degenerate; the
interval is then the value itself, which is what the data say.
"""

from __future__ import annotations

import dataclasses
import warnings
from typing import Callable, Sequence

import numpy as np
from scipy import stats

__all__ = ['CONFIDENCE', 'N_RESAMPLES', 'BOOTSTRAP_SEED', 'Interval',
    'bootstrap', 'mean_interval', 'verdict', 'HOLDS', 'FAILS', 'UNDECIDED']

CONFIDENCE = 0.95
N_RESAMPLES = 9999  # scipy's default; enough for the 2.5 % tails.
BOOTSTRAP_SEED = 0  # fixed: an interval is a deterministic function of data.
HOLDS, FAILS, UNDECIDED = 'holds', 'fails', 'undecided'


@dataclasses.dataclass(frozen=True)
class Interval:
  """A point estimate with its confidence interval."""

  estimate: float
  low: float
  high: float
  n: int

  def contains(self, value: float) -> bool:
    """Whether `value` lies in [low, high]."""
    return bool(self.low <= value <= self.high)

  def format(self, digits: int = 4, unit: str = '') -> str:
    """'0.1470 [0.1465, 0.1476]' (NaN estimates read 'n/a')."""
    if not np.isfinite(self.estimate):
      return 'n/a'
    suffix = f' {unit}' if unit else ''
    if not (np.isfinite(self.low) and np.isfinite(self.high)):
      return f'{self.estimate:.{digits}f}{suffix} (no interval: n={self.n})'
    return (f'{self.estimate:.{digits}f} [{self.low:.{digits}f}, '
            f'{self.high:.{digits}f}]{suffix}')


def bootstrap(statistic: Callable[[np.ndarray], np.ndarray], n: int,
              confidence: float = CONFIDENCE) -> Interval:
  """The bootstrap interval of `statistic(indices)` over `n` replicates.

  The statistic reads its data through the replicate indices it is given,
  so several arrays (a policy's power and velocity, an envelope's gaits)
  are resampled together, replicate r with replicate r: a paired
  bootstrap over the replicate seeds.

  Args:
    statistic: Vectorised: f(indices) for an int array of shape (..., n)
      (one resample per row) returns an array of shape (...); 9999
      resamples are evaluated in one call.
    n: Number of replicates.
    confidence: Two-sided level.

  Returns:
    The statistic on all replicates with its BCa interval; NaN bounds for
    n < 2 or a NaN statistic, the estimate itself as both bounds where the
    resamples do not vary.
  """
  if not isinstance(n, (int, np.integer)) or n < 1:
    raise ValueError(f'n must be an integer >= 1, got {n!r}.')
  if not 0 < confidence < 1:
    raise ValueError(f'confidence must be in (0, 1), got {confidence!r}.')
  index = np.arange(n)
  estimate = float(statistic(index))
  if n < 2 or not np.isfinite(estimate):
    return Interval(estimate, np.nan, np.nan, int(n))
  leave_one_out = np.array([np.delete(index, i) for i in range(n)])
  jackknife = np.asarray(statistic(leave_one_out), dtype=np.float64)
  if np.ptp(jackknife) <= 1e-12 * max(abs(estimate), 1e-300):
    return Interval(estimate, estimate, estimate, int(n))  # no spread.
  with warnings.catch_warnings():
    # A statistic that varies in only a few resamples makes BCa warn of a
    # degenerate distribution; its interval is then still the best there is.
    warnings.simplefilter('ignore', stats.DegenerateDataWarning)
    warnings.simplefilter('ignore', RuntimeWarning)  # all-NaN resamples.
    result = stats.bootstrap(
        (index,), lambda i, axis=-1: statistic(np.asarray(i, dtype=np.intp)),
        vectorized=True, paired=True, confidence_level=confidence,
        n_resamples=N_RESAMPLES, method='BCa',
        rng=np.random.default_rng(BOOTSTRAP_SEED))
  low, high = result.confidence_interval
  if not (np.isfinite(low) and np.isfinite(high)):  # BCa undefined: fall back.
    low, high = np.nanpercentile(result.bootstrap_distribution,
                                 [50 * (1 - confidence),
                                  50 * (1 + confidence)])
  return Interval(estimate, float(low), float(high), int(n))


def mean_interval(values: Sequence[float],
                  confidence: float = CONFIDENCE) -> Interval:
  """The mean of replicate values with its bootstrap interval.

  Non-finite values (diverged episodes) are left out and the count says
  how many remained.
  """
  x = np.asarray(values, dtype=np.float64).ravel()
  x = x[np.isfinite(x)]
  if not len(x):
    return Interval(np.nan, np.nan, np.nan, 0)
  estimate = float(x.mean())
  if len(x) < 2:
    return Interval(estimate, np.nan, np.nan, 1)
  if np.ptp(x) == 0:
    return Interval(estimate, estimate, estimate, len(x))  # no spread.
  with warnings.catch_warnings():
    warnings.simplefilter('ignore', stats.DegenerateDataWarning)
    result = stats.bootstrap(
        (x,), np.mean, confidence_level=confidence, n_resamples=N_RESAMPLES,
        method='BCa', rng=np.random.default_rng(BOOTSTRAP_SEED))
  low, high = result.confidence_interval
  if not (np.isfinite(low) and np.isfinite(high)):
    low, high = np.percentile(result.bootstrap_distribution,
                              [50 * (1 - confidence), 50 * (1 + confidence)])
  return Interval(estimate, float(low), float(high), len(x))


def verdict(difference: Interval) -> str:
  """'holds' where the interval of (ours - theirs) lies below 0, 'fails'
  where it lies above, 'undecided' where it contains 0 or is missing."""
  if np.isfinite(difference.high) and difference.high < 0:
    return HOLDS
  if np.isfinite(difference.low) and difference.low > 0:
    return FAILS
  return UNDECIDED
