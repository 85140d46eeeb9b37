"""`snake-suite model-check` at toy sizes: the figures mean what they say."""

import numpy as np
import pytest

from snake_suite.agents import controllers, gait
from snake_suite.experiments import energy_audit, model_check

WHEELS = 18  # two per module of the default 9-module snake.
DT = 0.0125  # s, the default physics timestep.
STEPS, SKIP = 120, 20


@pytest.fixture(scope='module')
def result():
  return model_check.run(steps=200, n_gaits=3, seed=0)


def _gait(omega=None):
  params = list(gait.REFERENCE_GAIT)
  if omega is not None:
    params[0] = omega
  return gait.GaitEquation(*params)


def test_run_measures_every_action_set_at_both_timesteps(result):
  assert result['dt'] == DT and result['fine_factor'] == 5
  names = ('reference gait', 'uniform random', 'bang-bang random')
  assert set(result['rows']) == {(n, t) for n in names
                                 for t in (DT, DT / 5)}
  for (name, _), stats in result['rows'].items():
    assert 0 <= stats.grounded_wheels <= WHEELS, name
    assert stats.power > 0 and stats.slip >= 0, name
    assert np.isfinite(stats.max_lift), name
  for timestep in (DT, DT / 5):
    reference = result['rows'][('reference gait', timestep)]
    # The wheels roll more than they skid, and the snake stays on most.
    assert 0 <= reference.slip <= 1
    assert reference.grounded_wheels >= 0.75 * WHEELS
    assert reference.velocity > 0.05  # m/s: the gait slithers forward.
  coarse, fine = (result['rows'][('reference gait', t)].velocity
                  for t in (DT, DT / 5))
  assert abs(coarse - fine) <= 0.3 * fine  # the timestep converges.


def _spearman(a, b) -> float:
  """Spearman's rho of distinct values: 1 - 6 sum d^2 / (n (n^2 - 1))."""
  rank = lambda x: [sorted(x).index(v) for v in x]
  n = len(a)
  d2 = sum((p - q) ** 2 for p, q in zip(rank(a), rank(b)))
  return 1 - 6 * d2 / (n * (n * n - 1))


def test_rank_correlation_is_spearmans(result):
  rho = result['rank_correlation']
  assert -1 <= rho <= 1
  assert len(result['gaits']) == 3
  assert rho == pytest.approx(_spearman(*result['speeds'].values()))
  a, b = [0.3, 0.1, 0.2, 0.5, 0.4], [0.2, 0.1, 0.5, 0.3, 0.4]
  assert model_check._rank_correlation(a, a) == pytest.approx(1.0)
  assert model_check._rank_correlation(a, [-x for x in a]) == pytest.approx(
      -1.0)
  assert model_check._rank_correlation(a, b) == pytest.approx(
      _spearman(a, b)) == pytest.approx(0.3)


def test_format_report_lists_every_row(result):
  report = model_check.format_report(result)
  lines = report.splitlines()
  table = [line for line in lines if line.startswith('| ')]
  assert len(table) == 1 + len(result['rows'])  # header + one per row.
  for (name, timestep), stats in result['rows'].items():
    row = (f'| {name} | {timestep * 1e3:g} | {stats.velocity:.3f} | '
           f'{stats.power:.2f} |')
    assert sum(line.startswith(row) for line in table) == 1, row
  assert lines[-1].startswith('Spearman rank correlation of speed over 3 ')
  assert lines[-1].endswith(f"{result['rank_correlation']:.3f}")


def test_a_still_snake_stays_down_and_spends_nothing():
  still = model_check.measure(lambda timestep: np.zeros(8), STEPS, DT,
                              skip=SKIP)
  moving = model_check.measure(_gait(), STEPS, DT, skip=SKIP)
  assert still.grounded_wheels == WHEELS
  assert abs(still.velocity) < 1e-6 and still.power < 1e-6
  # Undulating lifts wheels off the floor, moves and costs power.
  assert moving.grounded_wheels < still.grounded_wheels
  assert moving.max_lift > still.max_lift
  assert moving.velocity > 0.05 and moving.power > 1.0


def test_a_faster_gait_moves_faster_at_more_power_with_fewer_wheels_down():
  slow, reference, fast = (
      model_check.measure(_gait(omega), STEPS, DT, skip=SKIP)
      for omega in (0.5, 1.0, 2.0))
  assert slow.velocity < reference.velocity < fast.velocity
  assert slow.power < reference.power < fast.power
  assert slow.grounded_wheels > fast.grounded_wheels


def test_replay_repeats_the_recorded_actions_and_restarts_at_first():
  actions = np.arange(6.0).reshape(3, 2)
  policy = model_check.replay(actions)

  class Step:
    def __init__(self, first):
      self._first = first

    def first(self):
      return self._first

  played = [policy(Step(k == 0)) for k in range(5)]
  np.testing.assert_array_equal(played, actions[[0, 1, 2, 2, 2]])
  np.testing.assert_array_equal(policy(Step(True)), actions[0])


def test_run_of_fewer_steps_than_the_skip():
  result = model_check.run(steps=60, n_gaits=3)
  assert all(np.isfinite(s.velocity) for s in result['rows'].values())
  with pytest.raises(ValueError, match='skip'):
    model_check.measure(_gait(), 60, skip=60)


def test_measure_at_the_default_timestep():
  stats = model_check.measure(_gait(), 60, skip=10)
  assert stats.grounded_wheels <= WHEELS


def test_energy_audit_reads_the_forces_of_the_state_it_reads():
  """The wheels' loads add up to the snake's weight (the environment's own
  data, between steps, pairs new contacts with old forces: about 10 x), and
  the floor's two terms add up to the floor."""
  policy = controllers.resolve('gait:1.0,0.3,110,100').make()
  a = energy_audit.audit(policy, 0.1, steps=80, skip=20)
  assert 0.9 < a.load_total_over_weight < 1.1
  assert a.floor_rolling + a.floor_sliding == pytest.approx(a.floor)
  assert a.damper > 0 and a.power > 0
  assert 0 < a.sliding_force_ratio_median <= 1.0 + 1e-6
  with pytest.raises(ValueError):
    energy_audit.audit(policy, 0.1, steps=10, skip=20)


def test_energy_audit_on_replicates_gives_each_figure_an_interval(capsys):
  make = controllers.resolve('gait:1.0,0.3,110,100').make
  table = energy_audit.audit_replicates(make, 0.1, k=2, steps=60, skip=20)
  assert table['replicate'].tolist() == [0, 1]
  assert table['velocity'].iloc[0] != table['velocity'].iloc[1]  # perturbed.
  text = energy_audit.format_replicates('gait', table)
  assert '2 report replicates' in text and 'sliding_force_ratio_mean' in text
