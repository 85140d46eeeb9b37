"""The paper's four other claims on replicates (`experiments.paper_claims`)."""

import numpy as np
import pandas as pd
import pytest

from snake_suite.agents import gait, gait_engine
from snake_suite.experiments import paper_claims
from snake_suite.protocol import intervals, replicates

KEYS = ('omega', 'y', 'amplitude_deg', 'lambda_deg')


def _rows(velocity, power, noise=0.0, joints=None):
  """Replicate rows of gaits 0..n-1 at the given mean velocity and power."""
  rng = np.random.default_rng(0)
  rows = []
  for g, (v, p) in enumerate(zip(velocity, power)):
    for r in range(8):
      row = {'replicate': r, 'omega': float(g), 'y': 0.1,
             'amplitude_deg': 40.0, 'lambda_deg': 90.0,
             'velocity_mps': v + noise * rng.normal(),
             'power_w': p + noise * rng.normal()}
      profile = joints if joints is not None else np.full(8, p / 8)
      for j, w in enumerate(profile):
        row[f'power_j{j + 1}_w'] = w + 0.01 * rng.normal()
      rows.append(row)
  return pd.DataFrame(rows)


def test_a_straight_line_has_r2_one_and_a_curve_less():
  v = np.linspace(0.02, 0.25, 10)
  line = paper_claims.linear_growth(_rows(v, 300 * v + 2), KEYS)
  assert line.estimate == pytest.approx(1.0)
  curve = paper_claims.linear_growth(_rows(v, 1e5 * v ** 4, noise=1e-3),
                                     KEYS)
  assert curve.high < 0.9 and curve.low < curve.estimate < curve.high


def test_the_head_joint_margin_names_the_gait_nearest_the_speed():
  joints = np.array([5.0, 1, 1, 1, 1, 1, 1, 1])
  rows = pd.concat([_rows([0.1], [12.0]),
                    _rows([0.24], [12.0], joints=joints).assign(omega=7.0)])
  found, margin = paper_claims.head_joint(rows, 0.25)
  assert found['omega'] == 7.0
  assert margin.low > 3.5 and paper_claims._verdict_counts(margin, 0.0)[
      'holds'] == 1


@pytest.mark.parametrize('low, high, above, verdict', [
    (0.95, 0.97, True, 'holds'), (0.5, 0.8, True, 'fails'),
    (0.8, 0.95, True, 'undecided'), (1.0, 1.04, False, 'holds'),
    (1.06, 1.2, False, 'fails'), (np.nan, np.nan, True, 'undecided')])
def test_verdicts_read_the_interval(low, high, above, verdict):
  counts = paper_claims._verdict_counts(
      intervals.Interval(0.5 * (low + high), low, high, 8),
      0.9 if above else 1.05, above)
  assert counts == {k: int(k == verdict)
                    for k in ('holds', 'fails', 'undecided')}


def test_the_shipped_claims_without_simulation():
  inputs = paper_claims.shipped_inputs()
  table, numbers = paper_claims.measure(inputs['policy'], inputs['envelope'],
                                        simulate=False)
  assert list(table.columns) == list(paper_claims.COLUMNS)
  assert len(table) == 2
  assert (table[['holds', 'fails', 'undecided']].sum(axis=1) == 1).all()
  assert 0.9 < numbers['linear_r2']['PPO']['estimate'] <= 1.0


def test_bo_against_grid_pairs_the_replicates(monkeypatch):
  """The bands' ratio and verdict from given replicate rows (the
  simulation itself is the engine's, tested elsewhere)."""
  def fake(sets, report, **kwargs):
    rows = []
    for _, s in sets.iterrows():
      for r in range(report.k):
        # Every set: APPV 100 + r on replicate r, so each ratio is 1.
        rows.append({**s[list(KEYS)].to_dict(), 'replicate': r,
                     'appv_j_per_m': float(100 + r)})
    return pd.DataFrame(rows)

  monkeypatch.setattr(gait_engine, 'evaluate_replicates', fake)
  bands = paper_claims.bo_against_grid(replicates.Replicates(k=4))
  assert len(bands) == 12
  np.testing.assert_allclose(bands['bo_over_grid'], 1.0)
  assert bands['holds'].sum() == 12


def test_gait_type_difference_is_paired_over_the_replicates():
  report = replicates.Replicates(k=2)
  means, difference = paper_claims.gait_type_difference(
      gait.GaitEquation(*gait.REFERENCE_GAIT), report)
  assert set(means) == {'0.05', '0.25'}
  assert difference.n == 2
  assert -1.0 <= difference.estimate <= 1.0


def test_the_shipped_table_reproduces_from_the_shipped_rows():
  """The two claims computed from shipped rows come out as shipped (the
  other two were simulated by `snake-suite replicates --paper-claims`)."""
  from snake_suite.protocol import tables
  shipped = pd.read_csv(tables.shipped('replicated_paper_claims.csv'))
  inputs = paper_claims.shipped_inputs()
  fresh, _ = paper_claims.measure(inputs['policy'], inputs['envelope'],
                                  simulate=False)
  merged = fresh.merge(shipped, on='claim',
                       suffixes=('', '_shipped'))
  assert len(merged) == len(fresh) == 2
  for column in ('ours', 'holds', 'fails', 'undecided'):
    assert list(merged[column]) == list(merged[f'{column}_shipped'])
  assert len(shipped) == 4
