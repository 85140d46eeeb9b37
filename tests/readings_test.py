"""The three velocity readings, the authors' one checked against their loop."""

import mujoco
import numpy as np
import pytest

from snake_suite import suite
from snake_suite.agents.gait import GaitEquation
from snake_suite.physics import kinematics
from snake_suite.protocol import evaluation
from snake_suite.tasks import snake

STEPS = 12
GAIT = GaitEquation(1.0, 0.4, 80.0, 120.0)


def _authors_loop(env, action) -> float:
  """One step as the authors' gym environment takes it, on a copy of the
  state: mj_forward (their set_state), the target 2 m ahead on x, the ctrl,
  4 x mj_step, then the head from the (stale) positions mj_step leaves."""
  model = env.physics.model.ptr
  spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
  state = np.empty(mujoco.mj_stateSize(model, spec))
  mujoco.mj_getState(model, env.physics.data.ptr, state, spec)
  data = mujoco.MjData(model)
  mujoco.mj_setState(model, data, state, spec)
  data.qacc_warmstart[:] = env.physics.data.qacc_warmstart
  mujoco.mj_forward(model, data)
  task = env.task
  centre = task.snake.head_centre_site
  site = env.physics.bind(centre).element_id
  start = data.site_xpos[site, :2].copy()
  root = env.physics.bind(task.snake.root_body).element_id
  target = kinematics.target_point(data.xpos[root, :2])
  data.ctrl[:] = task.snake.config.action_to_ctrl(np.clip(action, -1.5, 1.5))
  for _ in range(task.physics_steps_per_control_step):
    mujoco.mj_step(model, data)
  end = data.site_xpos[site, :2]
  return float((np.hypot(*(start - target)) - np.hypot(*(end - target)))
               / task.control_timestep)


def test_authors_reading_is_their_loop_exactly():
  env = evaluation.make_environment(steps=STEPS)
  timestep = env.reset()
  for _ in range(STEPS):
    action = GAIT(timestep)
    theirs = _authors_loop(env, action)
    timestep = env.step(action)
    assert env.task.last_authors_velocity == theirs
    assert env.task.last_reading('authors') == theirs


def test_composer_substep_loop_reads_the_same():
  """composer's own substep loop (taken when another substep hook runs)
  gives the readings the core gives."""
  fast = evaluation.make_environment(steps=STEPS)
  slow = evaluation.make_environment(steps=STEPS)
  slow.add_extra_hook('after_substep', lambda physics, random_state: None)
  timesteps = [fast.reset(), slow.reset()]
  assert fast.steps_on_core and not slow.steps_on_core
  for _ in range(STEPS):
    action = GAIT(timesteps[0])
    timesteps = [fast.step(action), slow.step(action)]
    for reading in snake.VELOCITY_READINGS:
      assert fast.task.last_reading(reading) == pytest.approx(
          slow.task.last_reading(reading), rel=1e-12, abs=1e-15)


def test_authors_reading_runs_at_about_three_quarters_of_the_head():
  """Over a steady gait the stale end shows 3 of 4 substeps of progress."""
  result = evaluation.evaluate(GAIT, steps=400, skip=200)
  ratio = result.authors_velocity_mps / result.head_progress_mps
  assert 0.6 < ratio < 0.9


def test_reward_velocity_option_selects_the_reading():
  env = suite.load('snake', 'track_velocity', task_kwargs={
      'reward_velocity': 'authors', 'episode_steps': STEPS,
      'target_velocity': 0.1})
  assert env.task.reward_velocity == 'authors'
  timestep = env.reset()
  for _ in range(STEPS):
    timestep = env.step(GAIT(timestep))
    task = env.task
    assert timestep.reward == snake.snake_reward(
        0.1, task.last_authors_velocity,
        float(task.reward_power(task.last_power)))
  default = suite.load('snake', 'track_velocity')
  assert default.task.reward_velocity == 'com_progress'


def test_unclipped_shape_is_the_printed_equation_beyond_the_band():
  """Within v_t +- a1 both shapes agree; beyond, the clipped one is 0 and
  the authors' (1 - |e|/a1)^5, negative: -1 at 2 a1, -32 at 3 a1."""
  for error in (0.0, 0.05, 0.1, 0.199):
    assert snake.velocity_reward(0.15, 0.15 + error, clipped=False) == (
        snake.velocity_reward(0.15, 0.15 + error))
  assert snake.velocity_reward(0.15, 0.55) == 0.0
  assert snake.velocity_reward(0.15, 0.55, clipped=False) == pytest.approx(-1)
  assert snake.velocity_reward(0.15, -0.45, clipped=False) == (
      pytest.approx(-32))


def test_reward_shape_option_reaches_the_reward():
  """An authors-shaped task pays the unclipped reward, in their reading,
  at every step; the default task keeps the floor."""
  env = suite.load('snake', 'track_velocity', task_kwargs={
      'reward_velocity': 'authors', 'velocity_reward_shape': 'authors',
      'episode_steps': STEPS, 'target_velocity': 0.1})
  assert env.task.velocity_reward_shape == 'authors'
  assert env.task.config.velocity_reward_shape == 'authors'
  timestep = env.reset()
  for _ in range(STEPS):
    timestep = env.step(GAIT(timestep))
    task = env.task
    expected = snake.snake_reward(
        0.1, task.last_authors_velocity,
        float(task.reward_power(task.last_power)), clipped=False)
    assert timestep.reward == expected
  assert suite.load('snake', 'track_velocity').task.velocity_reward_shape == (
      'clipped')


@pytest.mark.parametrize('bad', ['unclipped', 'Authors', '', None, 1])
def test_unknown_reward_shape_is_refused_naming_the_valid_ones(bad):
  with pytest.raises(ValueError, match="velocity_reward_shape must be one of "
                                       r"\['clipped', 'authors'\]"):
    suite.load('snake', 'track_velocity',
               task_kwargs={'velocity_reward_shape': bad})


@pytest.mark.parametrize('bad', ['true', 'Authors', '', None, 1])
def test_unknown_reading_is_refused_naming_the_valid_ones(bad):
  with pytest.raises(ValueError, match="'com_progress', 'head_progress', "
                                       "'authors'"):
    suite.load('snake', 'track_velocity',
               task_kwargs={'reward_velocity': bad})
  with pytest.raises(ValueError, match='reading must be one of'):
    evaluation.reading_column(bad)


def test_engines_report_the_authors_reading():
  from snake_suite.agents import gait_engine
  params = {'omega': [1.0], 'y': [0.4], 'amplitude_deg': [80.0],
            'lambda_deg': [120.0]}
  with gait_engine.BatchedEngine(nthread=1, steps=60, skip=10) as engine:
    row = engine.evaluate(params).iloc[0]
  single = evaluation.evaluate(GAIT, steps=60, skip=10)
  assert row['authors_velocity_mps'] == pytest.approx(
      single.authors_velocity_mps, rel=1e-9)
