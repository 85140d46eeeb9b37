"""Figure 3 on both scales, drawn from the shipped replicated files."""

import pandas as pd
import pytest

from snake_suite.experiments import replicated, replicated_figures
from snake_suite.protocol import tables


def test_the_shipped_figure_is_written(tmp_path):
  paths = replicated_figures.shipped_figure3_scales(str(tmp_path / 'f3'))
  assert sorted(p.rsplit('.', 1)[1] for p in paths) == ['png', 'svg']
  assert all((tmp_path / f'f3.{ext}').stat().st_size > 1000
             for ext in ('png', 'svg'))


def test_one_panel_per_scale_with_every_target():
  rows = pd.read_csv(tables.shipped('replicated_policy_seed1.csv'))
  envelopes = {s: pd.read_csv(tables.shipped(f'replicated_envelope_{s}.csv'))
               for s in replicated.SCALES}
  fig = replicated_figures.figure3_scales({'ppo': rows}, envelopes)
  assert len(fig.axes) == len(replicated.SCALES)
  # The policy's errorbar points: one per target in each panel.
  targets = rows['target_velocity_mps'].nunique()
  for ax in fig.axes:
    counts = [len(line.get_xdata()) for line in ax.get_lines()
              if line.get_color() == 'tab:red']
    assert targets in counts


def test_no_policy_is_refused():
  with pytest.raises(ValueError, match='at least one controller'):
    replicated_figures.figure3_scales({}, {})
