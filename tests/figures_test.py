"""Lower envelope, its interpolation, and Figure 4."""

import os

import numpy as np
import pandas as pd
import pytest

from snake_suite.protocol.envelope import envelope_power_at, lower_envelope
from snake_suite.visualisation import figures

EDGES = [0.0, 0.03, 0.06, 0.1]


def _cloud():
  return pd.DataFrame({
      'velocity_mps': [0.01, 0.02, 0.04, 0.05, 0.09, -0.1, 0.07, 0.08],
      'power_w': [1.0, 0.5, 3.0, 2.0, 4.0, 0.1, np.nan, 0.2],
      'diverged': [False] * 7 + [True]})


def test_lower_envelope_picks_the_least_power_per_bin():
  envelope = lower_envelope(_cloud(), bins=EDGES)
  # Backwards, NaN and diverged rows never count.
  assert envelope.velocity_mps.tolist() == [0.02, 0.05, 0.09]
  assert envelope.power_w.tolist() == [0.5, 2.0, 4.0]
  assert envelope.velocity_bin_lo_mps.tolist() == [0.0, 0.03, 0.06]
  assert envelope.velocity_bin_hi_mps.tolist() == [0.03, 0.06, 0.1]
  twice = lower_envelope(pd.concat([_cloud(), _cloud()]), bins=EDGES)
  pd.testing.assert_frame_equal(twice, envelope)  # repeated index labels.
  equal = lower_envelope(_cloud(), bins=2)  # (0, .045], (.045, .09]
  assert equal.power_w.tolist() == [0.5, 2.0]
  with pytest.raises(ValueError, match='increasing'):
    lower_envelope(_cloud(), bins=[0.1, 0.0])


def test_envelope_power_at_interpolates_inside_only():
  envelope = lower_envelope(_cloud(), bins=EDGES)
  assert envelope_power_at(0.035, envelope) == pytest.approx(1.25)
  np.testing.assert_allclose(
      envelope_power_at(np.array([0.02, 0.09, 0.2, 0.0]), envelope),
      [0.5, 4.0, np.nan, np.nan])


def test_figure4_writes_png_and_svg(tmp_path):
  bo = _cloud().assign(power_w=lambda t: t.power_w * 0.9,
                       study=['a', 'a', 'a', 'b', 'b', 'b', 'b', 'b'],
                       objective_value=lambda t: t.power_w / t.velocity_mps)
  paths = figures.save_figure(figures.figure4(_cloud(), bo, bins=EDGES),
                              str(tmp_path / 'fig4'))
  assert [os.path.basename(p) for p in paths] == ['fig4.png', 'fig4.svg']
  with open(paths[0], 'rb') as f:
    assert f.read(8) == b'\x89PNG\r\n\x1a\n'
  with open(paths[1], encoding='utf-8') as f:
    svg = f.read()
  assert '<svg' in svg and 'Bayesian optimisation' in svg
