"""Per-step velocity readings on the protocol's replicates (protocol/per_step)."""

import numpy as np
import pytest

from snake_suite.agents import GaitEquation
from snake_suite.protocol import evaluation, per_step, replicates

GAIT = GaitEquation(omega=1.0, y=0.2, amplitude_deg=80, lambda_deg=120)
PROTOCOL = replicates.Replicates(k=2, joint_noise_rad=1e-3, first_seed=0)


def test_means_are_the_protocols_figures_and_the_spread_is_per_step():
  table = per_step.per_step_readings(GAIT, [0.1], PROTOCOL, steps=40,
                                     skip=10)
  assert len(table) == 2 * len(per_step.READINGS)
  for r, seed in enumerate(PROTOCOL.seeds):
    result = evaluation.evaluate(GAIT, 0.1, 40, 10, seed,
                                 PROTOCOL.task_kwargs())
    rows = table[table['replicate'] == r].set_index('reading')
    # The trajectory's series summarise to the protocol's own figures.
    assert rows.loc['com_progress', 'mean_mps'] == pytest.approx(
        result.velocity_mps, rel=1e-12)
    assert rows.loc['authors', 'mean_mps'] == pytest.approx(
        result.authors_velocity_mps, rel=1e-12)
    assert rows.loc['head_progress', 'mean_mps'] == pytest.approx(
        result.head_progress_mps, rel=1e-12)
  assert (table['step_sd_mps'] > 0).all()
  assert table['on_target_fraction'].between(0, 1).all()
  assert table['mean_velocity_reward'].between(0, 1).all()
  # Without the floor, far-off steps subtract: never more than clipped,
  # equal where every step lies within a1 of v_t.
  clipped = table['mean_velocity_reward']
  unclipped = table['mean_velocity_reward_unclipped']
  assert (unclipped <= clipped + 1e-15).all()
  # The gait ignores v_t: asked for 0.5 m/s, every step reads more than a1
  # below it, so clipped pays 0 and the authors' shape is negative.
  far = per_step.per_step_readings(GAIT, [0.5], PROTOCOL, steps=30, skip=10)
  com = far[far['reading'] == 'com_progress']
  assert (com['mean_velocity_reward'] == 0).all()
  assert (com['mean_velocity_reward_unclipped'] < 0).all()
  # The head swings within a gait cycle, the centre of mass hardly does.
  sd = table.groupby('reading')['step_sd_mps'].mean()
  assert sd['authors'] > sd['com_progress']


def test_summary_averages_the_replicates():
  table = per_step.per_step_readings(GAIT, [0.05, 0.1], PROTOCOL, steps=30,
                                     skip=10)
  summary = per_step.summarise(table)
  assert len(summary) == 2 * len(per_step.READINGS)
  assert (summary['replicates'] == 2).all()
  row = summary[(summary['target_velocity_mps'] == 0.1) &
                (summary['reading'] == 'authors')].iloc[0]
  means = table[(table['target_velocity_mps'] == 0.1) &
                (table['reading'] == 'authors')]['mean_mps']
  assert row['mean_mps'] == pytest.approx(means.mean())
  assert row['mean_min_mps'] == means.min()
  assert row['mean_max_mps'] == means.max()


@pytest.mark.parametrize('targets, band, message', [
    ([], per_step.BAND_MPS, 'at least one'),
    ([0.0], per_step.BAND_MPS, 'target velocity'),
    ([np.nan], per_step.BAND_MPS, 'target velocity'),
    ([0.1], 0.0, 'band'),
    ([0.1], np.inf, 'band'),
])
def test_bad_input_is_named(targets, band, message):
  with pytest.raises(ValueError, match=message):
    per_step.per_step_readings(GAIT, targets, PROTOCOL, steps=30, skip=10,
                               band=band)
