"""Where researchers already work: dm_control's signature, TensorBoard,
Optuna's dashboard, Rerun's server, and the recipes in examples/ (issue 23).

The recipes run with tiny budgets, each skipped with the reason where its
library is not installed.
"""

import importlib.util
import inspect
import pathlib
import sys

import numpy as np
import pytest

from snake_suite import suite

ROOT = pathlib.Path(__file__).resolve().parent.parent


def test_load_takes_dm_control_s_arguments():
  from dm_control import suite as dm_suite
  ours = list(inspect.signature(suite.load).parameters)
  theirs = list(inspect.signature(dm_suite.load).parameters)
  assert ours[:len(theirs)] == theirs
  plain = suite.load('snake', 'track_velocity', {'random': 0})
  tinted = suite.load('snake', 'track_velocity', {'random': 0},
                      visualize_reward=True)
  a, b = plain.reset(), tinted.reset()
  np.testing.assert_array_equal(a.observation['snake/joints_pos'],
                                b.observation['snake/joints_pos'])
  with pytest.raises(ValueError, match='visualize_reward'):
    suite.load('snake', 'track_velocity', visualize_reward='yes')
