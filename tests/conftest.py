"""Shared fixtures: environments are cheap to build but not free."""

import numpy as np
import pytest

from snake_suite import suite


@pytest.fixture
def env():
  """The default task at a fixed target, seeded."""
  return suite.load('snake', 'track_velocity',
                    task_kwargs={'target_velocity': 0.15, 'random': 0})


def random_policy(spec, seed=0):
  """A uniform random policy over the action spec, seeded."""
  rng = np.random.default_rng(seed)
  return lambda timestep: rng.uniform(spec.minimum, spec.maximum, spec.shape)
