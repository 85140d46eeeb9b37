"""The shaped travelling wave (`agents.wave_gait`) and its controller spec."""

import numpy as np
import pytest

from snake_suite.agents import controllers, gait, wave_gait
from snake_suite.protocol import evaluation


def test_one_harmonic_with_the_ramp_is_the_gait_equation():
  sets = [(1.0, 0.2, 80.0, 120.0), (0.25, 0.1, 122.0, 93.5),
          (2.75, 0.5, 40.0, 190.0)]
  errors = np.array([0.0, 0.3, -1.2])
  vectors = np.stack([wave_gait.from_gait_equation(*s) for s in sets])
  params = gait.check_parameters(*np.array(sets).T)
  for step in (0, 1, 17, 999):
    np.testing.assert_allclose(
        wave_gait.actions(vectors, step, errors, harmonics=1),
        gait.actions(params, step, errors), rtol=0, atol=1e-12)


def test_an_episode_matches_the_gait_equation():
  omega, y, a, lam = gait.REFERENCE_GAIT
  wave = wave_gait.WaveGait(wave_gait.from_gait_equation(omega, y, a, lam),
                            harmonics=1)
  ours = evaluation.evaluate(wave, 0.1, steps=60, skip=10)
  theirs = evaluation.evaluate(gait.GaitEquation(omega, y, a, lam), 0.1,
                               steps=60, skip=10)
  assert ours.velocity_mps == pytest.approx(theirs.velocity_mps, rel=1e-9)
  assert ours.power_w == pytest.approx(theirs.power_w, rel=1e-9)


def test_higher_harmonics_change_the_shape_not_the_period():
  base = wave_gait.from_gait_equation(*gait.REFERENCE_GAIT, harmonics=2)
  shaped = base.copy()
  shaped[-2:] = (0.3, -0.2)  # c_2, d_2
  a = wave_gait.actions(base, 100, 0.0, harmonics=2)
  b = wave_gait.actions(shaped, 100, 0.0, harmonics=2)
  assert not np.allclose(a, b)
  # omega = 1 pi rad/s: a period of 2 s = 40 steps, late enough that the
  # soft start has settled to 1e-10.
  late = wave_gait.actions(shaped, 1000, 0.0, harmonics=2)
  later = wave_gait.actions(shaped, 1040, 0.0, harmonics=2)
  np.testing.assert_allclose(late, later, atol=1e-9)


def test_per_joint_amplitudes_are_independent():
  vector = wave_gait.from_gait_equation(*gait.REFERENCE_GAIT)
  vector[2 + 3] = 0.0  # joint 4 at rest.
  action = wave_gait.actions(vector, 200, 0.0, harmonics=1)[0]
  assert action[3] == 0.0 and np.all(np.delete(action, 3) != 0.0)


def test_the_spec_round_trips():
  vector = wave_gait.from_gait_equation(*gait.REFERENCE_GAIT, harmonics=3)
  vector[-4:] = (0.1, -0.05, 0.02, 0.3)
  controller = controllers.wave_controller(3, vector)
  again = controllers.resolve(controller.spec)
  assert again.metadata['parameters'] == list(vector)
  timestep = evaluation.make_environment(0.1, 5, 0).reset()
  np.testing.assert_array_equal(controller.make()(timestep),
                                again.make()(timestep))


@pytest.mark.parametrize('harmonics', [0, -1, 1.5, True, '2'])
def test_bad_harmonics_are_named(harmonics):
  with pytest.raises(ValueError, match='harmonics must be an integer >= 1'):
    wave_gait.WaveGait(np.zeros(10), harmonics)


def test_bad_vectors_are_named():
  with pytest.raises(ValueError, match=r'takes 12 parameters \(omega'):
    wave_gait.WaveGait(np.zeros(10), 2)
  vector = np.zeros(10)
  vector[4] = np.nan
  with pytest.raises(ValueError, match='finite'):
    wave_gait.WaveGait(vector, 1)
  for spec in ('wave:x:1,2', 'wave:2', 'wave:2:1,a'):
    with pytest.raises(ValueError, match='wave:H:V1,V2'):
      controllers.resolve(spec)
