"""PPO-Lagrangian (`objective='lagrangian'`): the dual step, the episodes'
tracking errors, the update, exact resume, the shipped-policy path, the
refused configs and the CLI flags; and a default run untouched by it.

The default objective's bit-identity with the code before the option was
checked by hand (tiny runs of both, state dicts torch.equal); here the
default objective is only checked to build nothing of the option's."""

import dataclasses
import math

import numpy as np
import pytest
import torch

from snake_suite import cli, suite
from snake_suite.agents import controllers, ppo
from snake_suite.agents.ppo import lagrangian
from snake_suite.cli.train import config_from_args
from snake_suite.tasks import snake

# Episodes of 20 steps straddle the 16-step rollouts; 4 of the 20 steps
# are the skipped start-up (lagrangian.skip_steps).
TINY = dict(seed=3, num_workers=0, envs_per_worker=2, num_steps=16,
            num_minibatches=2, update_epochs=2, episode_steps=20,
            warmup_episodes=2, checkpoint_every=1, objective='lagrangian')
UPDATES = 5


def _config(**overrides) -> ppo.PPOConfig:
  values = {**TINY, 'total_timesteps': UPDATES * 32, **overrides}
  return ppo.PPOConfig(**values)


def _trained(**overrides) -> ppo.train.Trainer:
  trainer = ppo.train.Trainer(_config(**overrides))
  trainer.train(progress=False)
  return trainer


def _multipliers(trainer) -> np.ndarray:
  return np.array([row['lagrange_multiplier'] for row in trainer.log])


# --- The pieces ---------------------------------------------------------------

def test_dual_step_rises_and_falls_by_at_most_lr_times_tolerance():
  config = _config(lagrangian_tolerance=0.01, lagrangian_lr=10.0)
  start = np.array([1.0, 1.0, 1.0, 0.05, 2.0])
  # Far over, a little over, none ended (NaN), far under, at the limit.
  errors = np.array([0.2, 0.015, np.nan, 0.0, 0.01])
  np.testing.assert_allclose(lagrangian.dual_step(start, errors, config),
                             [1.1, 1.05, 1.0, 0.0, 2.0])


def test_zero_error_drives_a_multiplier_to_zero_and_keeps_it_there():
  config = _config(lagrangian_lr=30.0)
  multipliers, seen = np.array([1.0]), []
  for _ in range(6):
    multipliers = lagrangian.dual_step(multipliers, np.array([0.0]), config)
    seen.append(float(multipliers[0]))
  np.testing.assert_allclose(seen, [0.7, 0.4, 0.1, 0.0, 0.0, 0.0], atol=1e-12)


def test_episode_errors_average_the_signed_error_after_the_skip():
  errors = lagrangian.EpisodeErrors(num_envs=2, skip=2)
  never = np.array([False, False])
  # Copy 0: errors 9, 9 (skipped), then +0.1, -0.3 -> |mean| 0.1.
  # Copy 1: 9, 9, then 0.2, 0.2, 0.2 and its episode goes on.
  for e0, e1 in ((9, 9), (9, 9), (0.1, 0.2)):
    assert errors.add(np.array([e0, e1]), never).size == 0
  ended = errors.add(np.array([-0.3, 0.2]), np.array([True, False]))
  np.testing.assert_allclose(ended, [0.1])
  np.testing.assert_allclose(errors.add(np.array([5.0, 0.2]),
                                        np.array([False, True])), [0.2])
  # A new episode starts its own skip.
  assert list(errors.steps) == [1, 0] and errors.error_sum[0] == 0.0


def test_target_errors_average_per_target_and_skip_nan():
  run_targets = np.array([0.05, 0.1, 0.25])
  out = lagrangian.target_errors(np.array([0.02, 0.04, np.nan, 0.01]),
                                 np.array([0.25, 0.25, 0.05, 0.05]),
                                 run_targets)
  np.testing.assert_allclose(out, [0.01, np.nan, 0.03])
  with pytest.raises(ValueError, match='0.2 is none of the run'):
    lagrangian.target_index(run_targets, np.array([0.1, 0.2]))


def test_targets_are_the_schedule_and_the_warmup():
  assert lagrangian.targets(_config(schedule=(0.2, 0.05))).tolist() == [
      0.05, 0.1, 0.2]
  assert lagrangian.targets(_config(schedule=(0.2,), warmup_episodes=0)
                            ).tolist() == [0.2]
  assert lagrangian.skip_steps(1000) == 200 and lagrangian.skip_steps(20) == 4


# --- The update ---------------------------------------------------------------

def _batch(config, obs_dim=ppo.OBS_DIM, act_dim=ppo.ACT_DIM, multiplier=0.0):
  rng = np.random.default_rng(0)
  n = config.batch_size

  def tensor(*shape):
    return torch.from_numpy(rng.normal(size=shape)).float()

  return {'obs': tensor(n, obs_dim), 'actions': tensor(n, act_dim),
          'logprobs': tensor(n) - 8.0, 'values': tensor(n),
          'advantages': tensor(n), 'returns': tensor(n),
          'cost_advantages': tensor(n), 'cost_returns': tensor(n),
          'cost_values': tensor(n), 'multipliers': torch.full((n,),
                                                              multiplier)}


def _update(config, multiplier):
  torch.manual_seed(0)
  agent = ppo.Agent(config)
  optimizer = torch.optim.Adam(agent.parameters(), lr=1e-3, eps=1e-5)
  stats = ppo.ppo_update(agent, optimizer, _batch(config,
                                                  multiplier=multiplier),
                         config, torch.Generator().manual_seed(1))
  return agent, stats


def test_a_zero_multiplier_updates_policy_and_critic_as_the_reward_does():
  """(A_r - 0 A_c) / 1 = A_r, the cost critic's gradient is clipped apart,
  and the policy's initial weights are the reward objective's: bit for
  bit the reward's update, plus a trained cost critic."""
  reward_config = dataclasses.replace(_config(), objective='reward')
  reward, reward_stats = _update(reward_config, 0.0)
  lagrange, stats = _update(_config(), 0.0)
  expected = reward.state_dict()
  got = {k: v for k, v in lagrange.state_dict().items()
         if not k.startswith('cost_critic.')}
  assert got.keys() == expected.keys()
  for key in expected:
    assert torch.equal(got[key], expected[key]), key
  assert stats['pg_loss'] == reward_stats['pg_loss']
  assert math.isfinite(stats['cost_v_loss'])
  torch.manual_seed(0)
  untrained = ppo.Agent(_config()).cost_critic.state_dict()
  assert not all(torch.equal(untrained[k], lagrange.cost_critic.state_dict()[k])
                 for k in untrained)


def test_a_multiplier_changes_the_policy_update():
  zero, _ = _update(_config(), 0.0)
  some, _ = _update(_config(), 3.0)
  assert not torch.equal(zero.actor_mean[0].weight, some.actor_mean[0].weight)
  # The cost critic's gradient is clipped on its own: the policy's steps,
  # which the multiplier changes, leave its update alone.
  for key, value in zero.cost_critic.state_dict().items():
    assert torch.equal(value, some.cost_critic.state_dict()[key]), key


# --- Training -----------------------------------------------------------------

def test_a_target_far_from_the_policy_raises_its_multiplier():
  # An untrained policy barely moves: |v̄ - v_t| about 0.25 >> 0.01 m/s.
  trainer = _trained(schedule=(0.25,), warmup_episodes=0)
  multipliers = _multipliers(trainer)
  errors = [row['episode_velocity_error'] for row in trainer.log]
  assert all(e > 0.2 for e in errors if not math.isnan(e))
  assert np.all(np.diff(multipliers) >= 0) and multipliers[-1] > 1.0
  # Each ended-episode update adds lr * tol (the clip), no more.
  ended = sum(not math.isnan(e) for e in errors)
  assert multipliers[-1] == pytest.approx(1.0 + ended * 10.0 * 0.01)
  assert trainer.log[0].keys() == set(ppo.train.log_fields(trainer.config))
  assert all(r['cost_v_loss'] >= 0 for r in trainer.log)


def test_a_met_constraint_drives_the_multipliers_to_zero():
  # Every episode (|v̄ - v_t| <= 0.05) within a 1 m/s tolerance: lambda
  # falls by about 2 * 0.95 per dual step, in updates 2 to 5, to 0 and stays.
  trainer = _trained(schedule=(0.05,), warmup_episodes=0,
                     lagrangian_tolerance=1.0, lagrangian_init=5.0,
                     lagrangian_lr=2.0)
  multipliers = _multipliers(trainer)
  assert multipliers[0] == 5.0  # no episode ended in the first rollout.
  assert 3.0 < multipliers[1] < 3.2 and 1.0 < multipliers[2] < 1.4
  assert multipliers[3:].tolist() == [0.0, 0.0]
  assert trainer.multipliers.tolist() == [0.0]


def test_a_run_resumed_across_the_curriculum_switch_is_uninterrupted(
    tmp_path):
  # Killed after update 3, checkpointed at update 2: the switch (after 64
  # steps) is redone from the saved scale and multipliers.
  config = _config(checkpoint_every=2, lagrangian_start_step=64)
  whole = ppo.train.run(config, tmp_path / 'whole', progress=False)
  part = ppo.train.Trainer(config)
  (tmp_path / 'part').mkdir()
  part.train(tmp_path / 'part', progress=False, until_update=3)
  resumed = ppo.train.run(config, tmp_path / 'part', progress=False)
  got, expected = resumed.agent.state_dict(), whole.agent.state_dict()
  for key in expected:
    assert torch.equal(got[key], expected[key]), key
  np.testing.assert_array_equal(resumed.multipliers, whole.multipliers)
  assert resumed.ret_rms.var == whole.ret_rms.var


def test_the_curriculum_trains_on_the_task_reward_then_switches():
  # Two updates (64 steps) on the task's reward: the multipliers hold their
  # start and the rewards are the task's; then -P / scale and dual steps.
  trainer = _trained(schedule=(0.25,), warmup_episodes=0,
                     lagrangian_start_step=64)
  task = _trained(schedule=(0.25,), warmup_episodes=0, objective='reward')
  multipliers = _multipliers(trainer)
  assert multipliers[:2].tolist() == [1.0, 1.0]
  for row, reward_row in zip(trainer.log[:2], task.log[:2]):
    assert row['reward_mean'] == reward_row['reward_mean']
  assert all(row['reward_mean'] == pytest.approx(-row['power'] / 50.0)
             for row in trainer.log[2:])
  assert multipliers[-1] > 1.0  # the far target's constraint, from update 3.
  # Before the switch the update is the reward run's (zero multipliers).
  for a, b in zip(trainer.log[:2], task.log[:2]):
    assert a['pg_loss'] == b['pg_loss']


def test_a_curriculum_that_never_switches_is_refused():
  with pytest.raises(ValueError, match='lagrangian_start_step.*never'):
    _config(lagrangian_start_step=UPDATES * 32)
  with pytest.raises(ValueError, match='PPOConfig.lagrangian_start_step'):
    _config(lagrangian_start_step=-1)


def test_rewards_are_minus_power_over_the_scale():
  trainer = _trained(total_timesteps=32, lagrangian_power_scale=8.0)
  row = trainer.log[0]
  assert row['reward_mean'] == pytest.approx(-row['power'] / 8.0)


def test_resumed_run_ends_as_an_uninterrupted_one_and_its_policy_acts(
    tmp_path):
  config = _config(checkpoint_every=2)
  whole = ppo.train.run(config, tmp_path / 'whole', progress=False)
  # A run whose process died after update 3, its checkpoint of update 2.
  part = ppo.train.Trainer(config)
  (tmp_path / 'part').mkdir()
  part.train(tmp_path / 'part', progress=False, until_update=3)
  resumed = ppo.train.run(config, tmp_path / 'part', progress=False)
  assert resumed.update == whole.update == UPDATES
  got, expected = resumed.agent.state_dict(), whole.agent.state_dict()
  assert any(k.startswith('cost_critic.') for k in expected)
  for key in expected:
    assert torch.equal(got[key], expected[key]), key
  np.testing.assert_array_equal(resumed.multipliers, whole.multipliers)
  assert any(m != 1.0 for m in whole.multipliers)  # the dual step ran.
  for key in ppo.train.log_fields(config):
    if key not in ('time_s', 'sps', 'collect_s', 'update_s'):
      np.testing.assert_array_equal([r[key] for r in resumed.log],
                                    [r[key] for r in whole.log], key)
  # log.csv: the lagrangian columns, the lost update 3 rewritten once.
  lines = (tmp_path / 'part' / ppo.train.LOG_CSV).read_text().splitlines()
  assert lines[0].split(',') == list(ppo.train.log_fields(config))
  assert [float(line.split(',')[0]) for line in lines[1:]] == [
      float(u) for u in range(1, UPDATES + 1)]
  # The checkpoint loads weights-only with its multipliers; the exported
  # policy acts through the loader and the controller spec.
  state = ppo.load_checkpoint(tmp_path / 'whole' / ppo.train.CHECKPOINT)
  np.testing.assert_array_equal(state['lagrangian']['multipliers'].numpy(),
                                whole.multipliers)
  policy = controllers.resolve(
      f"ppo:{tmp_path / 'whole' / ppo.PRETRAINED_POLICY}").make()
  env = suite.load('snake', 'track_velocity',
                   task_kwargs={'target_velocity': 0.15, 'random': 0})
  timestep = env.reset()
  action = policy(timestep)
  assert action.shape == (ppo.ACT_DIM,) and np.abs(action).max() <= 1.5
  # It acts with the trained actor (the cost critic only trained).
  flat = snake.flatten_observation(timestep.observation)
  nobs = torch.from_numpy(ppo.normalize_obs(flat[None], whole.obs_rms,
                                            config))
  with torch.no_grad():
    expected_mean = whole.agent.actor_mean(nobs).numpy()[0]
  np.testing.assert_allclose(policy.mean_action(flat), expected_mean,
                             rtol=1e-5, atol=1e-6)


# --- The default objective and the refusals ----------------------------------

def test_the_default_objective_builds_nothing_of_the_option():
  config = ppo.PPOConfig(num_workers=0, envs_per_worker=1, num_steps=8,
                         num_minibatches=1, total_timesteps=8)
  assert config.objective == 'reward'
  agent = ppo.Agent(config)
  assert agent.cost_critic is None
  assert not [k for k in agent.state_dict() if 'cost' in k]
  trainer = ppo.train.Trainer(config)
  assert 'lagrangian' not in trainer.state_dict()
  assert trainer.log_fields == ppo.train.LOG_FIELDS


@pytest.mark.parametrize('field, value', [
    ('lagrangian_tolerance', 0.0), ('lagrangian_tolerance', -0.01),
    ('lagrangian_tolerance', math.nan), ('lagrangian_tolerance', math.inf),
    ('lagrangian_lr', 0.0), ('lagrangian_lr', math.nan),
    ('lagrangian_power_scale', -50.0), ('lagrangian_power_scale', math.inf),
    ('lagrangian_init', -1.0), ('lagrangian_init', math.nan),
    ('lagrangian_init', True)])
def test_bad_lagrangian_values_are_refused_naming_the_field(field, value):
  with pytest.raises(ValueError, match=f'PPOConfig.{field} '):
    _config(**{field: value})


def test_unknown_objective_lists_the_valid_ones():
  with pytest.raises(ValueError, match=r"objective.*one of \('reward', "
                     r"'lagrangian'\).*'constrained'"):
    _config(objective='constrained')


def test_lagrangian_settings_without_the_objective_are_refused():
  with pytest.raises(ValueError, match='lagrangian-tolerance.*only with '
                     "objective 'lagrangian'"):
    ppo.PPOConfig(lagrangian_tolerance=0.02)


@pytest.mark.parametrize('overrides, match', [
    (dict(executor='ray', num_workers=1), "executor 'local' only"),
    (dict(task='follow_line'), 'velocity tracking.*snake/follow_line')])
def test_configs_it_cannot_train_are_refused(overrides, match):
  with pytest.raises(ValueError, match=match):
    _config(**overrides)


def test_cli_flags_reach_the_config(tmp_path):
  parser = cli.build_parser('train')
  args = parser.parse_args([
      'train', '--out', str(tmp_path), '--objective', 'lagrangian',
      '--lagrangian-tolerance', '0.02', '--lagrangian-init', '0',
      '--lagrangian-lr', '3', '--lagrangian-power-scale', '80'])
  config, overrides = config_from_args(args)
  assert (config.objective, config.lagrangian_tolerance,
          config.lagrangian_init, config.lagrangian_lr,
          config.lagrangian_power_scale) == ('lagrangian', 0.02, 0.0, 3.0,
                                             80.0)
  assert set(overrides) >= {'objective', 'lagrangian_lr'}


def test_cli_bad_objective_exits_2_naming_the_flag(tmp_path, capsys):
  code = cli.main(['train', '--out', str(tmp_path / 'out'), '--objective',
                   'constrained'])
  err = capsys.readouterr().err
  assert code == 2 and '--objective' in err and 'Traceback' not in err
  assert not (tmp_path / 'out').exists()


def test_tensorboard_rows_of_either_objective_are_written():
  class Writer:
    def __init__(self):
      self.tags = []

    def add_scalar(self, tag, value, step):
      self.tags.append(tag)

  reward_row = {k: 1.0 for k in ppo.train.LOG_FIELDS}
  writer = Writer()
  ppo.train.log_to_tensorboard(writer, reward_row)
  assert 'charts/lagrange_multiplier' not in writer.tags
  ppo.train.log_to_tensorboard(writer, {
      **reward_row, **{k: 1.0 for k in ppo.train.LAGRANGIAN_LOG_FIELDS}})
  assert {'charts/lagrange_multiplier', 'losses/cost_value_loss'} <= set(
      writer.tags)
