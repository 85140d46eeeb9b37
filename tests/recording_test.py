"""Tests of snake_suite.visualisation.recording, replay and video: .rrd files read back."""

import subprocess
import sys

import numpy as np
import pytest
from rerun.chunk import RrdReader

from snake_suite import cli, suite
from snake_suite.agents import controllers
from snake_suite.physics import energy
from snake_suite.visualisation import recording, rendering, replay, video

STEPS = 20
SEED = 3
TARGET = 0.15
GAIT = '1.0,0.2,60,60'  # omega, y, A, lambda: inside the paper's Table 1.


def wave_policy(n_joints=8):
  """A travelling wave, counting its own calls (restarts on FIRST)."""
  state = {'k': 0}

  def policy(timestep):
    if timestep.first():
      state['k'] = 0
    state['k'] += 1
    return 0.8 * np.sin(0.3 * state['k'] - np.arange(n_joints))
  return policy


def make_env(**kwargs):
  kwargs = dict(dict(target_velocity=TARGET, random=SEED), **kwargs)
  return suite.load('snake', 'track_velocity', task_kwargs=kwargs)


def reference_run(steps=STEPS):
  """What the environment produced, read directly from it at each step."""
  env = make_env()
  policy = wave_policy()
  timestep = env.reset()
  names = [f'snake/module_{i}' for i in range(9)]
  out = {'xpos': [env.physics.named.data.xpos[names].copy()],
         'xquat': [env.physics.named.data.xquat[names].copy()],
         'velocity': [], 'reward': [], 'phi': [], 'joint_power': []}
  for _ in range(steps):
    timestep = env.step(policy(timestep))
    out['xpos'].append(env.physics.named.data.xpos[names].copy())
    out['xquat'].append(env.physics.named.data.xquat[names].copy())
    out['velocity'].append(env.task.last_velocity)
    out['reward'].append(timestep.reward)
    out['phi'].append(timestep.observation['snake/joints_pos'].copy())
    out['joint_power'].append(env.task.last_joint_power)
  return {k: np.array(v) for k, v in out.items()}


@pytest.fixture(scope='module')
def recorded(tmp_path_factory):
  env = make_env()
  episode = recording.record_episode(
      env, wave_policy(), STEPS,
      metadata=dict(controller='wave', seed=SEED, task_kwargs=dict(
          target_velocity=TARGET)))
  path = tmp_path_factory.mktemp('rrd') / 'episode.rrd'
  recording.save_rrd(path, episode)
  return env, episode, path, recording.read_rrd(path)


def test_number_of_logged_steps(recorded):
  _, _, _, contents = recorded
  # Poses: the state after reset (step 0) and after each step.
  np.testing.assert_array_equal(contents.steps('world/snake/module_4'),
                                np.arange(STEPS + 1))
  # Series: one value per step.
  for path in ('joints/snake/angle/joint_1', 'joints/snake/torque/joint_8',
               'joints/snake/power/joint_3', 'summary/snake/reward',
               'summary/snake/velocity/target',
               'summary/snake/power_over_floor/step'):
    np.testing.assert_array_equal(contents.steps(path),
                                  np.arange(1, STEPS + 1), err_msg=path)
  sim_time = contents.temporal['summary/snake/reward'].column('sim_time')
  np.testing.assert_allclose(
      [t.total_seconds() for t in sim_time.to_pylist()],
      np.arange(1, STEPS + 1) * 0.05)


def test_body_count_and_geometry(recorded):
  env, _, _, contents = recorded
  snake = env.task.snake
  moving = [p for p in contents.temporal if p.startswith('world/snake/') and
            'Transform3D:translation' in contents.temporal[p].column_names]
  assert len(moving) == len(snake.modules) + len(snake.wheels) == 27
  boxes = [p for p, t in contents.static.items()
           if 'Boxes3D:half_sizes' in t.column_names]
  wheels = [p for p, t in contents.static.items()
            if 'Ellipsoids3D:half_sizes' in t.column_names]
  assert len(boxes) == 9 and len(wheels) == 18
  half = contents.static['world/snake/module_2'].column(
      'Boxes3D:half_sizes').to_pylist()[0][0]
  c = snake.config
  np.testing.assert_allclose(half, c.body_half_size, rtol=1e-6)
  centre = contents.static['world/snake/module_2'].column(
      'Boxes3D:centers').to_pylist()[0][0]
  np.testing.assert_allclose(centre, [-c.body_offset, 0, 0], rtol=1e-6)
  assert 'ViewCoordinates:xyz' in contents.static['world'].column_names
  for path in ('world/floor', 'world/snake/module_0/head'):
    assert path in contents.static


def test_values_match_environment(recorded):
  _, _, _, contents = recorded
  ref = reference_run()
  translation = contents.column('world/snake/module_5',
                                'Transform3D:translation')
  np.testing.assert_allclose(translation, ref['xpos'][:, 5], atol=1e-6)
  quat_xyzw = contents.column('world/snake/module_8', 'Transform3D:quaternion')
  np.testing.assert_allclose(quat_xyzw[:, [3, 0, 1, 2]], ref['xquat'][:, 8],
                             atol=1e-6)
  scalar = 'Scalars:scalars'
  np.testing.assert_allclose(
      contents.column('summary/snake/velocity/forward', scalar),
      ref['velocity'], rtol=1e-12)
  np.testing.assert_allclose(contents.column('summary/snake/reward', scalar),
                             ref['reward'], rtol=1e-12)
  np.testing.assert_allclose(
      contents.column('joints/snake/angle/joint_3', scalar), ref['phi'][:, 2],
      rtol=1e-12)
  np.testing.assert_allclose(
      contents.column('summary/snake/power/total', scalar),
      ref['joint_power'].sum(1), rtol=1e-12)
  assert ref['velocity'].std() > 0  # the values are not all alike.


def test_power_floor_ratio(recorded):
  _, episode, _, contents = recorded
  scalar = 'Scalars:scalars'
  power = contents.column('summary/snake/power/total', scalar)
  floor = contents.column('summary/snake/power/floor', scalar)
  ratio = contents.column('summary/snake/power_over_floor/step', scalar)
  moving = floor > 0
  assert moving.any()
  np.testing.assert_allclose(ratio[moving], power[moving] / floor[moving])
  assert np.isnan(ratio[~moving]).all()
  running = contents.column('summary/snake/power_over_floor/running', scalar)
  c = episode.constants
  mean_v = episode.velocity.mean()
  assert 0 < mean_v < energy.rolling_limit_speed(
      c.wheel_damping, c.wheel_radius_m, c.normal_force_n, c.friction)
  # The rolling branch of the floor: n_wheels c (v / r)^2.
  expected = episode.power.mean() / (
      c.n_wheels * c.wheel_damping * (mean_v / c.wheel_radius_m) ** 2)
  np.testing.assert_allclose(running[-1], expected, rtol=1e-9)


def test_head_path_grows(recorded):
  _, episode, _, contents = recorded
  strips = contents.temporal['world/snake/head_path'].column(
      'LineStrips3D:strips').to_pylist()
  assert [len(row[0]) for row in strips] == list(range(1, STEPS + 2))
  np.testing.assert_allclose(strips[-1][0][-1], episode.head_pos[-1],
                             atol=1e-6)


def test_metadata_document(recorded):
  _, episode, _, contents = recorded
  meta = contents.metadata('snake')
  assert contents.text('meta/snake').startswith('# snake')
  assert meta['controller'] == 'wave' and meta['seed'] == SEED
  assert meta['task_kwargs'] == {'target_velocity': TARGET}
  assert meta['summary']['velocity_mps'] == pytest.approx(
      episode.velocity.mean())
  assert meta['constants']['mass_kg'] == pytest.approx(
      episode.constants.mass_kg)


def blueprint_views(path):
  """(class, origin, name, queries) of each view in the file's blueprint."""
  reader = RrdReader(path)
  views, queries = {}, {}
  for chunk in reader.stream(store=reader.blueprints()[0]):
    batch = chunk.to_record_batch()
    entity = batch.schema.metadata[b'rerun:entity_path'].decode()
    values = {n: batch.column(n).to_pylist()[0]
              for n in batch.schema.names if n.startswith('View')}
    if 'ViewBlueprint:class_identifier' in values:
      views[entity] = {k: v[0] for k, v in values.items()}
    if 'ViewContents:query' in values:
      queries[entity.rsplit('/', 1)[0]] = values['ViewContents:query']
  return [(v['ViewBlueprint:class_identifier'],
           v['ViewBlueprint:space_origin'], v['ViewBlueprint:display_name'],
           queries.get(entity)) for entity, v in views.items()]


def test_blueprint_lays_out_world_plots_and_joints(recorded, tmp_path):
  _, episode, _, _ = recorded
  path = recording.save_rrd(tmp_path / 'two.rrd', {'a': episode, 'b': episode})
  views = blueprint_views(path)
  assert ('3D', 'world', 'snake', ['$origin/**']) in views
  velocity = [q for c, _, name, q in views if name.startswith('velocity')]
  assert velocity and '/summary/a/velocity/**' in velocity[0]
  assert '/summary/b/velocity/**' in velocity[0]
  origins = {o for c, o, _, _ in views if c == 'TimeSeries'}
  assert {'joints/a/angle', 'joints/b/torque', 'summary'} <= origins
  assert {o for c, o, _, _ in views if c == 'TextDocument'} == {'meta/a',
                                                                'meta/b'}


def test_two_snakes_side_by_side(recorded, tmp_path):
  env, episode, _, _ = recorded
  other = recording.record_episode(env, lambda ts: np.zeros(8), 5)
  path = recording.save_rrd(tmp_path / 'cmp.rrd',
                            {'ppo': episode, 'gait': other})
  contents = recording.read_rrd(path)
  for name, steps in (('ppo', STEPS), ('gait', 5)):
    bodies = [p for p in contents.temporal if p.startswith(f'world/{name}/')
              and p != f'world/{name}/head_path']
    assert len(bodies) == 27, name
    assert len(contents.steps(f'summary/{name}/reward')) == steps
    assert f'meta/{name}' in contents.static
  offsets = [contents.static[f'world/{n}'].column(
      'Transform3D:translation').to_pylist()[0][0] for n in ('ppo', 'gait')]
  np.testing.assert_allclose(np.subtract(offsets[1], offsets[0]),
                             recording.COMPARE_OFFSET)


def test_recording_environment_records_every_episode():
  seen = []
  env = recording.RecordingEnvironment(make_env(episode_steps=4),
                                       metadata={'controller': 'zero'},
                                       on_episode=seen.append)
  for _ in range(2):
    timestep = env.reset()
    while not timestep.last():
      timestep = env.step(np.zeros(8))
  env.reset()
  env.step(np.zeros(8))
  env.reset()  # cuts the third episode short after one step.
  assert [e.steps for e in env.episodes] == [4, 4, 1]
  assert seen == env.episodes
  assert env.task.episode_steps == 4  # attribute access passes through.
  assert env.episodes[0].metadata == {'controller': 'zero'}


def test_episode_from_states_matches_capture(recorded):
  env, episode, _, _ = recorded
  rebuilt = recording.episode_from_states(
      env, episode.qpos, episode.velocity, episode.joint_power,
      episode.joint_torque, head_velocity=episode.head_velocity)
  np.testing.assert_allclose(rebuilt.body_pos, episode.body_pos, atol=1e-12)
  np.testing.assert_allclose(rebuilt.body_quat, episode.body_quat, atol=1e-12)
  np.testing.assert_allclose(rebuilt.head_pos, episode.head_pos, atol=1e-12)
  np.testing.assert_allclose(rebuilt.joint_angle, episode.joint_angle,
                             atol=1e-12)
  np.testing.assert_allclose(rebuilt.reward, episode.reward, rtol=1e-12)
  np.testing.assert_allclose(rebuilt.normalised_power,
                             episode.normalised_power, rtol=1e-12)


def test_episode_rejects_inconsistent_arrays(recorded):
  _, episode, _, _ = recorded
  fields = dict(vars(episode))
  fields['body_pos'] = fields['body_pos'][:-1]
  with pytest.raises(ValueError, match='body_pos'):
    recording.Episode(**fields)
  with pytest.raises(ValueError, match='steps'):
    recording.record_episode(make_env(), wave_policy(), steps=0)
  with pytest.raises(ValueError, match='path part'):
    recording.log_episode(episode, 'a/b', recording=None)
  with pytest.raises(FileNotFoundError):
    recording.read_rrd('/nonexistent/file.rrd')


def test_benchmark_times_the_episode_it_writes(tmp_path):
  steps = 10
  result = recording.benchmark(steps=steps, repeats=1, out_dir=tmp_path,
                               per_step_log=True)
  assert result['steps'] == steps
  for key in ('plain', 'capture', 'save', 'per_step_log', 'save_first'):
    assert np.isfinite(result[key]) and result[key] > 0, key
  # One repeat: its save is the first one, Rerun's start-up included.
  assert result['save_first'] == result['save']
  assert sorted(p.name for p in tmp_path.glob('*.rrd')) == [
      'bench_0.rrd', 'bench_per_step_0.rrd']
  # What was timed is the whole episode the benchmark claims: the wave
  # policy's at 0.15 m/s, seed 0, run here directly, steps 1..10 in both
  # files, whichever way they were logged.
  env = suite.load('snake', 'track_velocity', task_kwargs=dict(
      target_velocity=0.15, random=0, episode_steps=steps))
  policy, timestep = recording._wave_policy(env), env.reset()
  rewards = []
  while not timestep.last():
    timestep = env.step(policy(timestep))
    rewards.append(timestep.reward)
  columnar = recording.read_rrd(tmp_path / 'bench_0.rrd')
  per_step = recording.read_rrd(tmp_path / 'bench_per_step_0.rrd')
  for contents, path in ((columnar, 'summary/snake/reward'),
                         (per_step, 'summary/snake/r')):
    np.testing.assert_array_equal(contents.steps(path),
                                  np.arange(1, steps + 1))
    np.testing.assert_allclose(contents.column(path, 'Scalars:scalars'),
                               rewards, rtol=1e-12)
  assert np.ptp(rewards) > 0  # a moving snake, not a constant series.
  # The per-step log sends the same poses: every body at steps 0..10.
  np.testing.assert_allclose(
      per_step.column('world/snake/module_4', 'Transform3D:translation'),
      columnar.column('world/snake/module_4', 'Transform3D:translation'),
      atol=1e-6)


# --- The replay command ------------------------------------------------------

def run_cli(argv):
  """Runs a command through the real parser, raising its errors."""
  parser = cli.build_parser(argv[0])
  args = parser.parse_args(argv)
  return args.func(args)


def test_replay_gait_writes_rrd(tmp_path, capsys):
  path = tmp_path / 'gait.rrd'
  assert run_cli(['replay', '--gait', GAIT, '--steps', '8', '--seed', '1',
                  '--target-velocity', '0.1', '--save', str(path)]) == 0
  assert f'rerun {path}' in capsys.readouterr().out
  contents = recording.read_rrd(path)
  assert len(contents.steps('summary/gait/reward')) == 8
  meta = contents.metadata('gait')
  assert meta['controller'] == 'gait_equation'
  assert meta['parameters'] == dict(omega=1.0, y=0.2, amplitude_deg=60.0,
                                    lambda_deg=60.0)
  assert meta['seed'] == 1 and meta['task_kwargs'] == {'target_velocity': 0.1}


def test_replay_errors_are_clear(tmp_path, monkeypatch, capsys):
  with pytest.raises(ValueError, match='give a controller'):
    run_cli(['replay', '--save', str(tmp_path / 'x.rrd')])
  with pytest.raises(ValueError, match='nothing to write'):
    run_cli(['replay', '--gait', GAIT, '--headless'])
  with pytest.raises(ValueError, match='four numbers'):
    controllers.parse_gait('1,2,3')
  with pytest.raises(FileNotFoundError, match='none.pt'):
    run_cli(['replay', '--policy', str(tmp_path / 'none.pt'), '--save',
             str(tmp_path / 'x.rrd')])
  monkeypatch.delenv('DISPLAY', raising=False)
  monkeypatch.delenv('WAYLAND_DISPLAY', raising=False)
  for spawning in (['--spawn'], []):  # rerun's default sink is the viewer.
    with pytest.raises(ValueError, match='no display'):
      run_cli(['replay', '--gait', GAIT, *spawning])
  monkeypatch.setattr(rendering, 'rendering_problem', lambda: 'no GL here')
  assert cli.main(['replay', '--gait', GAIT, '--video',
                   str(tmp_path / 'x.mp4')]) == 2
  assert 'no GL here' in capsys.readouterr().err


def test_unimportable_controller_is_an_error_not_a_crash(capsys):
  assert cli.main(['replay', '--controller', 'no_such_module_xyz:policy',
                   '--save', 'x.rrd']) == 2
  err = capsys.readouterr().err
  assert 'no_such_module_xyz' in err and 'Traceback' not in err


# --- Video and montage (skipped without OpenGL) ------------------------------

def _skip_without_gl():
  problem = rendering.rendering_problem()
  if problem:
    pytest.skip(problem)


def test_render_frames(recorded):
  _skip_without_gl()
  env, episode, _, _ = recorded
  frames = video.render_frames(env, episode, [0, STEPS], width=64, height=48)
  assert frames.shape == (2, 48, 64, 3) and frames.dtype == np.uint8
  assert frames.std() > 5  # a picture, not a blank buffer.
  assert not np.array_equal(frames[0], frames[1])  # the snake moved.
  with pytest.raises(ValueError, match='steps'):
    video.render_frames(env, episode, [STEPS + 1])


def test_video_and_montage(recorded, tmp_path):
  _skip_without_gl()
  env, episode, _, _ = recorded
  frames = video.render_frames(env, episode, width=64, height=48)
  shown = video.montage_steps(episode.control_timestep, start=2, n_frames=4)
  assert shown == [2, 5, 8, 11]  # every 150 ms = 3 control steps.
  path = video.save_montage(tmp_path / 'montage.png', [
      ('a', frames[shown], [k * 0.05 for k in shown]),
      ('b', frames[shown[:3]], [0, 0.15, 0.3])], title='test')
  assert path.stat().st_size > 1000
  problem = video.video_writer_problem()
  if problem:
    pytest.skip(problem)
  import imageio.v2 as imageio
  path, count = video.write_video(tmp_path / 'episode.mp4', iter(frames),
                                  fps=20)
  assert count == STEPS + 1
  assert imageio.get_reader(path).count_frames() == STEPS + 1


def test_replay_video_cli(tmp_path):
  _skip_without_gl()
  if video.video_writer_problem():
    pytest.skip(video.video_writer_problem())
  path = tmp_path / 'gait.mp4'
  assert run_cli(['replay', '--gait', GAIT, '--steps', '4', '--width', '64',
                  '--height', '48', '--video', str(path)]) == 0
  import imageio.v2 as imageio
  assert imageio.get_reader(path).count_frames() == 5


def test_long_head_path_is_decimated_but_ends_at_the_head():
  points = np.random.default_rng(0).normal(size=(1001, 3)).astype(np.float32)
  strips = recording._growing_path(points).to_pylist()
  assert len(strips) == 1001
  assert max(len(s) for s in strips) <= recording.MAX_PATH_POINTS + 1
  stride = int(np.ceil(1001 / recording.MAX_PATH_POINTS))
  for k in (0, 1, 500, 999, 1000):
    expected = np.concatenate([points[:k:stride], points[k:k + 1]])
    np.testing.assert_array_equal(strips[k], expected)


def test_replay_policy_and_gait_side_by_side(tmp_path, capsys):
  from snake_suite.agents import ppo
  config = ppo.PPOConfig()
  state = {'config': config, 'agent': ppo.Agent(config).state_dict(),
           'obs_rms': ppo.RunningMeanStd((ppo.OBS_DIM,)).state_dict()}
  checkpoint = ppo.export_policy(state, tmp_path, summary={})  # untrained.
  path = tmp_path / 'cmp.rrd'
  assert run_cli(['replay', '--policy', str(checkpoint), '--gait', GAIT,
                  '--steps', '6', '--save', str(path)]) == 0
  out = capsys.readouterr().out
  assert 'ppo: 6 steps' in out and 'gait: 6 steps' in out
  contents = recording.read_rrd(path)
  for name in ('ppo', 'gait'):
    assert len(contents.steps(f'summary/{name}/reward')) == 6
  meta = contents.metadata('ppo')
  assert meta['controller'] == 'ppo'
  assert meta['checkpoint'] == str(checkpoint.resolve())


def test_rerun_viewer_verifies_the_file(recorded):
  _, _, path, _ = recorded
  viewer = recording.viewer_executable()
  if viewer is None:
    pytest.skip("no 'rerun' executable to verify with")
  result = subprocess.run([viewer, 'rrd', 'verify', str(path)],
                          capture_output=True, text=True, timeout=120)
  assert result.returncode == 0, result.stderr[-2000:]
  assert 'verified without error' in result.stdout + result.stderr


def test_grid_picks_the_least_power_gait_at_the_target(tmp_path, capsys):
  from snake_suite.agents import gait
  columns = gait.PARAMETER_COLUMNS
  table = tmp_path / 'grid.csv'
  rows = [  # omega, y, A, lambda, v, P, diverged
      (1.0, 0.2, 60, 60, 0.152, 5.0, False),
      (1.25, 0.2, 60, 60, 0.148, 4.0, False),  # the one.
      (1.5, 0.2, 60, 60, 0.150, 1.0, True),  # diverged.
      (0.5, 0.2, 60, 60, 0.100, 0.5, False),  # too slow.
  ]
  header = [columns[k] for k in replay.GAIT_FIELDS] + [
      'velocity_mps', 'power_w', 'diverged']
  table.write_text('\n'.join([','.join(header)] + [
      ','.join(str(x) for x in row) for row in rows]) + '\n')
  params, chosen = replay.most_efficient_gait(table, 0.15)
  assert params == dict(omega=1.25, y=0.2, amplitude_deg=60.0,
                        lambda_deg=60.0)
  assert chosen['power_w'] == 4.0 and chosen['velocity_mps'] == 0.148
  with pytest.raises(ValueError, match='within'):
    replay.most_efficient_gait(table, 0.25)
  path = tmp_path / 'g.rrd'
  assert run_cli(['replay', '--grid', str(table), '--steps', '3', '--save',
                  str(path)]) == 0
  meta = recording.read_rrd(path).metadata('gait')
  assert meta['parameters']['omega'] == 1.25
  assert meta['selected']['table'] == str(table)
  with pytest.raises(ValueError, match='not both'):
    run_cli(['replay', '--grid', str(table), '--gait', GAIT, '--save',
             str(path)])


def test_static_data_does_not_shadow_temporal_components(recorded):
  # Rerun shows a static component instead of its temporal values.
  _, _, _, contents = recorded

  def components(table):
    return {c for c in table.column_names if ':' in c}
  shared = [path for path in contents.temporal if path in contents.static]
  assert 'world/snake/head_path' in shared
  for path in shared:
    assert not (components(contents.temporal[path]) &
                components(contents.static[path])), path


def test_missing_video_writer_says_what_to_install(monkeypatch, tmp_path,
                                                   capsys):
  monkeypatch.setitem(sys.modules, 'imageio_ffmpeg', None)  # import fails.
  problem = video.video_writer_problem()
  assert 'pip install imageio imageio-ffmpeg' in problem
  with pytest.raises(rendering.RenderingUnavailableError, match='imageio'):
    video.write_video(tmp_path / 'x.mp4', [], fps=20)
  monkeypatch.setattr(rendering, 'rendering_problem', lambda: None)
  assert cli.main(['replay', '--gait', GAIT, '--video',
                   str(tmp_path / 'x.mp4')]) == 2
  assert 'imageio-ffmpeg' in capsys.readouterr().err


def test_rendering_without_gl_is_a_clear_error(recorded, monkeypatch):
  env, episode, _, _ = recorded
  monkeypatch.setattr(rendering, 'rendering_problem',
                      lambda: 'MUJOCO_GL=egl failed; apt-get install libegl1')
  with pytest.raises(rendering.RenderingUnavailableError, match='libegl1'):
    video.render_frames(env, episode, [0])


def test_compare_defaults_to_shipped_policy_and_grid(tmp_path, monkeypatch):
  import pandas as pd

  from snake_suite.agents import gait, ppo
  from snake_suite.protocol import tables
  table = pd.DataFrame({gait.PARAMETER_COLUMNS['omega']: [1.0, 1.5],
                        gait.PARAMETER_COLUMNS['y']: [0.2, 0.2],
                        gait.PARAMETER_COLUMNS['amplitude_deg']: [60, 60],
                        gait.PARAMETER_COLUMNS['lambda_deg']: [60, 60],
                        'velocity_mps': [0.15, 0.151], 'power_w': [3.0, 2.0],
                        'diverged': [False, False]})
  monkeypatch.setattr(tables, 'load_baseline_table', lambda name: table)
  monkeypatch.setattr(ppo, 'load_pretrained', wave_policy)
  path = tmp_path / 'cmp.rrd'
  assert run_cli(['replay', '--compare', '--steps', '4', '--save',
                  str(path)]) == 0
  contents = recording.read_rrd(path)
  assert contents.metadata('ppo')['checkpoint'] == 'pretrained'
  chosen = contents.metadata('gait')
  assert chosen['parameters']['omega'] == 1.5
  assert chosen['selected']['table'] == 'shipped'


def test_spawn_streams_to_the_viewer_and_the_file(recorded, tmp_path,
                                                  monkeypatch):
  _, episode, _, _ = recorded
  calls = []
  monkeypatch.setattr(recording.rr, 'spawn',
                      lambda **kwargs: calls.append(kwargs))
  # The viewer's sink, as a second file: no display here.
  viewer_file = tmp_path / 'viewer.rrd'
  monkeypatch.setattr(recording.rr, 'GrpcSink',
                      lambda: recording.rr.FileSink(str(viewer_file)))
  path = recording.save_rrd(tmp_path / 'saved.rrd', episode, spawn=True)
  assert len(calls) == 1 and calls[0]['connect'] is False
  for written in (path, viewer_file):
    assert len(recording.read_rrd(written).steps(
        'summary/snake/reward')) == STEPS
