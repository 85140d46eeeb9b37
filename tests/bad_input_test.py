"""The bad-input battery: every wrong input fails clearly, nothing silently.

Each case feeds one bad input to the command line (`cli.main`) or the API
and asserts how it fails: exit code 2 (or the exception type), no
traceback, and a message that names the culprit (the flag, file, argument
or value).
"""

import dataclasses
import fractions
import importlib.resources
import os
import pickle
import shutil
import socket
import time

import numpy as np
import pandas as pd
import pytest

from snake_suite import cli, suite
from snake_suite.agents import controllers
from snake_suite.protocol import tables
from snake_suite.visualisation import figures

ROOT = os.geteuid() == 0
# Root ignores permission bits; nothing can be created under /proc.
UNWRITABLE_ROOT = '/proc/snake_suite_bad_input'
TINY_GRID = ['--omega', '1.5', '--y', '0.3', '--amplitude', '70', '--lambda',
             '60', '--steps', '12', '--skip', '2', '--no-progress']
TINY_BO = ['--steps', '60', '--skip', '10', '--bands', '4', '--startup', '2',
           '--guided', '0', '--no-progress']
GAIT = 'gait:1.5,0.3,70,60'
# What torch's refusal of an unsafe pickle advises; the project never does.
UNSAFE_ADVICE = ('weights_only` set to `False', 'weights_only=False')


def _main(argv) -> int:
  """The CLI's exit code, argparse's SystemExit included."""
  try:
    return cli.main(argv)
  except SystemExit as e:
    return e.code


def _bytes(name):
  with importlib.resources.as_file(tables.shipped(name)) as path:
    return path.read_bytes()


@pytest.fixture(scope='module')
def files(tmp_path_factory):
  """Every bad file of the battery, by placeholder name."""
  base = tmp_path_factory.mktemp('bad')
  f = {'base': str(base)}
  grid = tables.load_baseline_table('grid').head(40)
  bo = tables.load_baseline_table('bayesopt').head(40)
  gz = _bytes(tables.TABLES['grid'])

  def put(name, data):
    path = base / name
    if isinstance(data, pd.DataFrame):
      data.to_csv(path, index=False)
    else:
      path.write_bytes(data if isinstance(data, bytes) else data.encode())
    f[name.replace('.', '_')] = str(path)

  put('truncated.csv.gz', gz[:len(gz) // 2])
  put('garbage.csv.gz', bytes(range(256)) * 8)
  put('header.csv', ','.join(grid.columns) + '\n')
  put('empty.csv', b'')
  put('text.csv', grid.assign(power_w=['lots'] * len(grid)))
  put('nan.csv', grid.assign(power_w=np.nan))
  put('diverged.csv', grid.assign(diverged=True))
  put('nostudy.csv', bo.drop(columns='study'))
  # The shipped BO table cut to a third, mid-row (item 2 of issue 22).
  bo_bytes = _bytes(tables.TABLES['bayesopt'])
  cut = bo_bytes[:len(bo_bytes) // 3]
  put('cut.csv', cut)
  # What the message must name: the cut row (the header is line 0), its
  # fields and the header's, counted from the bytes themselves.
  lines = cut.decode().split('\n')
  f['cut_row'] = f'row {len(lines) - 1}'
  f['cut_fields'] = f'{lines[-1].count(",") + 1} of'
  f['header_fields'] = f'{lines[0].count(",") + 1} fields'
  put('negative.csv', grid.assign(power_w=-grid['power_w']))
  put('bo_text.csv', bo.assign(velocity_mps=['fast'] * len(bo)))
  put('afile', 'not a folder')
  if ROOT:
    f['unwritable'] = UNWRITABLE_ROOT
  else:
    locked = base / 'locked'
    locked.mkdir(mode=0o500)
    f['unwritable'] = str(locked / 'sub')
  # A .pt that pickles an arbitrary object: weights_only loading refuses it.
  put('unsafe.pt', pickle.dumps(fractions.Fraction(1, 3), protocol=2))
  # A well-formed checkpoint whose weights are all NaN.
  import torch

  from snake_suite.agents import ppo
  config = ppo.PPOConfig()
  agent = ppo.Agent(config)
  state = {k: torch.full_like(v, float('nan'))
           for k, v in agent.state_dict().items()}
  f['nan_pt'] = str(base / 'nan.pt')
  ppo.save_checkpoint(f['nan_pt'], {
      'config': config.to_dict(), 'agent': state,
      'obs_rms': ppo.RunningMeanStd((ppo.OBS_DIM,)).state_dict()})
  # Finished search folders, then damaged.
  grid_dir = base / 'grid'
  assert cli.main(['grid-search', '--out', str(grid_dir), *TINY_GRID]) == 0
  for name in ('manifest.json', 'runs.json'):
    copy = base / f'grid_bad_{name}'
    shutil.copytree(grid_dir, copy)
    text = (copy / name).read_text()
    (copy / name).write_text(text[:len(text) // 2])
    f[f'grid_bad_{name}'.replace('.', '_')] = str(copy)
  bo_dir = base / 'bo'
  assert cli.main(['bayesopt', '--out', str(bo_dir), *TINY_BO]) == 0
  (bo_dir / 'bayesopt.db').write_bytes(b'\x00garbage\xff' * 512)
  f['bo'], f['bo_db'] = str(bo_dir), str(bo_dir / 'bayesopt.db')
  return f


@dataclasses.dataclass(frozen=True)
class Cli:
  """One bad command line; {placeholders} are `files` and {out}."""

  argv: tuple[str, ...]
  culprits: tuple[str, ...]  # each must appear in stderr.
  absent: tuple[str, ...] = ()  # none may appear in stderr.
  before_work: bool = False  # fails before creating {out}.


def _train(*flags):
  return Cli(('train', '--out', '{out}', *flags), (flags[0].split('=')[0],),
             before_work=True)


CLI_CASES = [
    # --out: a file, under a file, not writable; --save somewhere impossible.
    pytest.param(Cli(('grid-search', '--out', '{afile}', *TINY_GRID),
                     ('--out', '{afile}')), id='grid-out-is-a-file'),
    pytest.param(Cli(('bayesopt', '--out', '{afile}/sub', *TINY_BO),
                     ('--out', '{afile}')), id='bo-out-under-a-file'),
    pytest.param(Cli(('grid-search', '--out', '{unwritable}', *TINY_GRID),
                     ('{unwritable}',)), id='grid-out-not-writable'),
    pytest.param(Cli(('train', '--out', '{afile}', '--total-timesteps', '8'),
                     ('{afile}',)), id='train-out-is-a-file'),
    pytest.param(Cli(('train', '--out', '{unwritable}', '--total-timesteps',
                      '8'), ('{unwritable}',)), id='train-out-not-writable'),
    pytest.param(Cli(('figure4', '--out', '{afile}/figure4'), ('{afile}',)),
                 id='figure4-out-under-a-file'),
    pytest.param(Cli(('figure4', '--out', '{unwritable}/figure4'),
                     ('{unwritable}',)), id='figure4-out-not-writable'),
    pytest.param(Cli(('evaluate', GAIT, '--targets', '0.1', '--out',
                      '{afile}/sub'), ('{afile}',)),
                 id='evaluate-out-under-a-file'),
    pytest.param(Cli(('replay', '--controller', GAIT, '--steps', '5',
                      '--save', '/proc/x.rrd'), ('/proc/x.rrd',)),
                 id='replay-save-to-proc'),
    # Damaged, empty and useless tables.
    pytest.param(Cli(('evaluate', GAIT, '--targets', '0.1', '--grid',
                      '{truncated_csv_gz}', '--out', '{out}'),
                     ('{truncated_csv_gz}', 'truncated')),
                 id='evaluate-grid-truncated-gz'),
    pytest.param(Cli(('evaluate', GAIT, '--targets', '0.1', '--grid',
                      '{garbage_csv_gz}', '--out', '{out}'),
                     ('{garbage_csv_gz}',)), id='evaluate-grid-garbage-gz'),
    pytest.param(Cli(('figure4', '--grid', '{truncated_csv_gz}', '--out',
                      '{out}/f4'), ('{truncated_csv_gz}',), before_work=True),
                 id='figure4-grid-truncated-gz'),
    pytest.param(Cli(('figure4', '--grid', '{garbage_csv_gz}', '--out',
                      '{out}/f4'), ('{garbage_csv_gz}',), before_work=True),
                 id='figure4-grid-garbage-gz'),
    pytest.param(Cli(('figure4', '--grid', '{header_csv}', '--out',
                      '{out}/f4'), ('{header_csv}', 'no rows')),
                 id='figure4-grid-header-only'),
    pytest.param(Cli(('figure4', '--grid', '{empty_csv}', '--out',
                      '{out}/f4'), ('{empty_csv}', 'empty')),
                 id='figure4-grid-empty-file'),
    pytest.param(Cli(('figure4', '--grid', '{text_csv}', '--out',
                      '{out}/f4'), ('{text_csv}', 'power_w', "'lots'")),
                 id='figure4-grid-non-numeric'),
    pytest.param(Cli(('evaluate', GAIT, '--targets', '0.1', '--bayesopt',
                      '{bo_text_csv}', '--out', '{out}'),
                     ('{bo_text_csv}', 'velocity_mps', "'fast'")),
                 id='evaluate-bo-non-numeric'),
    pytest.param(Cli(('figure4', '--bayesopt', '{nostudy_csv}', '--out',
                      '{out}/f4'), ('{nostudy_csv}', 'study')),
                 id='figure4-bo-missing-study'),
    pytest.param(Cli(('figure4', '--grid', '{nan_csv}', '--out', '{out}/f4'),
                     ('{nan_csv}', 'no finite rows')),
                 id='figure4-grid-all-nan'),
    pytest.param(Cli(('evaluate', GAIT, '--targets', '0.1', '--grid',
                      '{diverged_csv}', '--out', '{out}'),
                     ('{diverged_csv}', 'no finite rows')),
                 id='evaluate-grid-all-diverged'),
    pytest.param(Cli(('replay', '--grid', '{nan_csv}', '--save',
                      '{out}/r.rrd'), ('{nan_csv}', 'no finite rows')),
                 id='replay-grid-all-nan'),
    pytest.param(Cli(('replay', '--grid', '{garbage_csv_gz}', '--save',
                      '{out}/r.rrd'), ('{garbage_csv_gz}',)),
                 id='replay-grid-garbage-gz'),
    # Damaged search folders.
    pytest.param(Cli(('bayesopt', '--out', '{bo}', *TINY_BO), ('{bo_db}',)),
                 id='bo-corrupt-db'),
    pytest.param(Cli(('grid-search', '--out', '{grid_bad_manifest_json}',
                      *TINY_GRID), ('{grid_bad_manifest_json}/manifest.json',
                                    'corrupt')),
                 id='grid-corrupt-manifest'),
    pytest.param(Cli(('grid-search', '--out', '{grid_bad_runs_json}',
                      *TINY_GRID), ('{grid_bad_runs_json}/runs.json',
                                    'corrupt')),
                 id='grid-corrupt-run-log'),
    # PPO flags out of range: refused before any work.
    pytest.param(_train('--checkpoint-every', '0'), id='train-checkpoint-0'),
    pytest.param(_train('--num-minibatches', '0'), id='train-minibatches-0'),
    pytest.param(_train('--total-timesteps', '0'), id='train-timesteps-0'),
    pytest.param(_train('--total-timesteps', '-5'), id='train-timesteps-neg'),
    pytest.param(_train('--gamma', '2'), id='train-gamma-2'),
    pytest.param(_train('--learning-rate', 'nan'), id='train-lr-nan'),
    pytest.param(_train('--torch-threads', '0'), id='train-threads-0'),
    pytest.param(_train('--schedule=-0.1'), id='train-schedule-negative'),
    # Search flags.
    pytest.param(Cli(('bayesopt', '--out', '{out}', '--bands', ''),
                     ('--bands',), before_work=True), id='bo-bands-empty'),
    pytest.param(Cli(('bayesopt', '--out', '{out}', '--bands', '3,3'),
                     ('--bands', '3,3'), before_work=True),
                 id='bo-bands-repeated'),
    pytest.param(Cli(('bayesopt', '--out', '{out}', '--bands', '12'),
                     ('band', '12'), before_work=True), id='bo-band-12'),
    pytest.param(Cli(('grid-search', '--out', '{out}', '--omega', ''),
                     ('--omega',), before_work=True), id='grid-omega-empty'),
    pytest.param(Cli(('grid-search', '--out', '{out}', '--max-chunks', '-1'),
                     ('--max-chunks',), before_work=True),
                 id='grid-max-chunks-neg'),
    pytest.param(Cli(('grid-search', '--out', '{out}', '--chunk-size', '0'),
                     ('--chunk-size',), before_work=True),
                 id='grid-chunk-size-0'),
    # Policy files and controller specs.
    pytest.param(Cli(('evaluate', 'ppo:{nan_pt}', '--targets', '0.1',
                      '--out', '{out}'), ('{nan_pt}',)),
                 id='evaluate-nan-weights'),
    pytest.param(Cli(('evaluate', 'ppo:{unsafe_pt}', '--targets', '0.1',
                      '--out', '{out}'), ('{unsafe_pt}',), UNSAFE_ADVICE,
                     before_work=True),
                 id='evaluate-unsafe-pickle'),
    pytest.param(Cli(('evaluate', 'gait:1,2', '--out', '{out}'),
                     ('1,2',), before_work=True), id='spec-gait-two-numbers'),
    pytest.param(Cli(('evaluate', 'gait:1,0.2,60,60:nope', '--out', '{out}'),
                     ('nope',), before_work=True), id='spec-gait-convention'),
    pytest.param(Cli(('evaluate', 'no_such_module_xyz:policy', '--out',
                      '{out}'), ('no_such_module_xyz',), before_work=True),
                 id='spec-module-missing'),
    pytest.param(Cli(('evaluate', 'ppo:{out}/none.pt', '--out', '{out}'),
                     ('{out}/none.pt',)), id='spec-ppo-missing-file'),
    # Issue 22, "Nothing silent, second pass" (the item in each id).
    pytest.param(Cli(('evaluate', GAIT, '--targets', '0.1', '--grid',
                      '{cut_csv}', '--out', '{out}'),
                     ('{cut_csv}', '{cut_row}', 'cut short'), before_work=True),
                 id='i2-evaluate-grid-cut-mid-row'),
    pytest.param(Cli(('evaluate', GAIT, '--targets', '0.1', '--bayesopt',
                      '{cut_csv}', '--out', '{out}'),
                     ('{cut_csv}', '{cut_row}', 'cut short'), before_work=True),
                 id='i2-evaluate-bo-cut-mid-row'),
    pytest.param(Cli(('evaluate', GAIT, '--targets', '0.1', '--grid',
                      '{negative_csv}', '--out', '{out}'),
                     ('{negative_csv}', 'power_w', 'negative'),
                     before_work=True), id='i3-evaluate-grid-negative-power'),
    pytest.param(Cli(('robustness', '--out', '{out}', '--frictions', '0'),
                     ('--frictions', '> 0'), before_work=True),
                 id='i3-robustness-friction-0'),
    pytest.param(Cli(('evaluate', GAIT, '--targets', '0.1', '--task-kwargs',
                      '{{"random": "x"}}', '--out', '{out}'),
                     ('--task-kwargs', 'random'), before_work=True),
                 id='i4-evaluate-task-kwargs-random'),
    pytest.param(Cli(('grid-search', '--out', '{out}', '--address',
                      '127.0.0.1:1', *TINY_GRID), ('--address', '127.0.0.1:1',
                                                   '--executor ray'),
                     before_work=True), id='i4-grid-address-without-ray'),
    pytest.param(Cli(('bayesopt', '--out', '{out}', '--address',
                      '127.0.0.1:1', *TINY_BO), ('--address', '--executor ray'),
                     before_work=True), id='i4-bo-address-without-ray'),
    pytest.param(Cli(('evaluate', 'os:system', '--targets', '0.1', '--out',
                      '{out}'), ('os:system', 'TypeError', 'not in snake_suite'),
                     before_work=True), id='i6-user-controller-raises'),
    pytest.param(Cli(('evaluate', GAIT, '--targets', '0.1', '--task-kwargs',
                      '{{"n_modules": 1000}}', '--out', '{out}'),
                     ('n_modules', '200', '1000'), before_work=True),
                 id='i7-evaluate-1000-modules'),
    pytest.param(Cli(('grid-search', '--out', '{out}', '--task-kwargs',
                      '{{"n_modules": 1000}}', *TINY_GRID),
                     ('n_modules', '200'), before_work=True),
                 id='i7-grid-1000-modules'),
    pytest.param(Cli(('evaluate', 'gait:5,0.2,60,60', '--out', '{out}'),
                     ('omega', 'command line'), ('pass allow_out_of_range',),
                     before_work=True), id='i15-gait-out-of-range'),
    pytest.param(Cli(('evaluate', GAIT, '--targets', '1e9', '--out', '{out}'),
                     ('--targets', 'MAX_TARGET_VELOCITY'), before_work=True),
                 id='i16-evaluate-target-1e9'),
    pytest.param(Cli(('robustness', '--out', '{out}', '--targets', '0.1,5'),
                     ('--targets', 'MAX_TARGET_VELOCITY'), before_work=True),
                 id='i16-robustness-target-5'),
    pytest.param(Cli(('replay', '--controller', GAIT, '--target-velocity',
                      '1e9', '--save', '{out}/r.rrd'),
                     ('--target-velocity',), before_work=True),
                 id='i16-replay-target-1e9'),
    pytest.param(Cli(('demo', '--steps', str(10**12)),
                     ('--steps', 'MAX_EPISODE_STEPS')), id='i16-demo-steps'),
    pytest.param(Cli(('grid-search', '--out', '{out}', *TINY_GRID[:8],
                      '--steps', str(10**9)), ('--steps', 'MAX_EPISODE_STEPS'),
                     before_work=True), id='i16-grid-steps'),
    pytest.param(_train('--total-timesteps', str(10**30)),
                 id='i16-train-timesteps-1e30'),
]


@pytest.mark.parametrize('case', CLI_CASES)
def test_bad_command_line_exits_2_naming_the_culprit(case, files, tmp_path,
                                                     capsys):
  values = {**files, 'out': str(tmp_path / 'out')}
  argv = [a.format(**values) for a in case.argv]
  code = _main(argv)
  err = capsys.readouterr().err
  assert code == 2, err
  assert 'Traceback' not in err and cli.REPORT_LINE not in err, err
  for culprit in case.culprits:
    assert culprit.format(**values) in err, err
  for text in case.absent:
    assert text not in err, err
  if case.before_work:
    assert not os.path.exists(values['out']), os.listdir(values['out'])


# --- The API ----------------------------------------------------------------

def _step(action):
  env = suite.load('snake', 'track_velocity', task_kwargs={'random': 0})
  env.reset()
  env.step(np.zeros(env.action_spec().shape))
  before = env.physics.get_state().copy()
  try:
    env.step(action)
  finally:
    # A refused action leaves the simulation where it was.
    np.testing.assert_array_equal(env.physics.get_state(), before)


def _gait_table(**columns):
  return tables.load_baseline_table('grid').head(20).assign(**columns)


def _bo_table():
  return tables.load_baseline_table('bayesopt').head(20)


@dataclasses.dataclass(frozen=True)
class Api:
  call: object  # call(files) raises.
  error: type
  culprits: tuple[str, ...]  # each must appear in the message.
  absent: tuple[str, ...] = ()


API_CASES = [
    pytest.param(Api(lambda f: _step(np.zeros(8, complex)), ValueError,
                     ('complex',)), id='step-complex'),
    pytest.param(Api(lambda f: _step(np.zeros(8, object)), ValueError,
                     ('object',)), id='step-object'),
    pytest.param(Api(lambda f: _step(np.full(8, np.nan)), ValueError,
                     ('non-finite', 'unchanged')), id='step-nan'),
    pytest.param(Api(lambda f: _step(np.zeros(3)), ValueError, ('(8,)',)),
                 id='step-shape'),
    pytest.param(Api(lambda f: suite.load('lizard', 'track_velocity'),
                     ValueError, ('lizard',)), id='load-unknown-domain'),
    pytest.param(Api(lambda f: suite.load('snake', 'fly'), ValueError,
                     ('fly',)), id='load-unknown-task'),
    pytest.param(Api(lambda f: suite.load('snake', 'track_velocity',
                                          task_kwargs={'wings': 2}),
                     ValueError, ('wings',)), id='load-unknown-kwarg'),
    pytest.param(Api(lambda f: controllers.resolve(''), ValueError,
                     ('empty',)), id='spec-empty'),
    pytest.param(Api(lambda f: controllers.resolve(':'), ValueError,
                     ("':'",)), id='spec-colon'),
    pytest.param(Api(lambda f: controllers.resolve('gait:a,b,c,d'),
                     ValueError, ('a,b,c,d',)), id='spec-gait-text'),
    pytest.param(Api(lambda f: controllers.resolve('gait:inf,0.2,60,60'),
                     ValueError, ('inf',)), id='spec-gait-inf'),
    pytest.param(Api(lambda f: controllers.resolve('gait:-1,0.2,60,60'),
                     ValueError, ('omega',)), id='spec-gait-out-of-range'),
    pytest.param(Api(lambda f: controllers.resolve('os:no_such_attr'),
                     ValueError, ('no_such_attr',)), id='spec-no-attribute'),
    pytest.param(Api(lambda f: controllers.resolve('os:sep'), ValueError,
                     ('os:sep',)), id='spec-not-callable'),
    pytest.param(Api(lambda f: controllers.resolve('ppo:'), ValueError,
                     ("'ppo:'",)), id='spec-ppo-empty'),
    pytest.param(Api(lambda f: tables.read_table(
        f['truncated_csv_gz'], tables.RESULTS_REQUIRED), ValueError,
        ('{truncated_csv_gz}', 'truncated')), id='read-truncated-gz'),
    pytest.param(Api(lambda f: tables.read_table(
        f['garbage_csv_gz'], tables.RESULTS_REQUIRED), ValueError,
        ('{garbage_csv_gz}',)), id='read-garbage-gz'),
    pytest.param(Api(lambda f: tables.read_table(
        f['empty_csv'], tables.RESULTS_REQUIRED), ValueError,
        ('{empty_csv}', 'empty')), id='read-empty-file'),
    pytest.param(Api(lambda f: tables.read_table(
        f['header_csv'], tables.RESULTS_REQUIRED), ValueError,
        ('{header_csv}', 'no rows')), id='read-header-only'),
    pytest.param(Api(lambda f: tables.table_or_shipped(f['nan_csv'], 'grid'),
                     ValueError, ('{nan_csv}', 'no finite rows')),
                 id='table-all-nan'),
    pytest.param(Api(lambda f: tables.table_or_shipped(f['nostudy_csv'],
                                                       'bayesopt'),
                     ValueError, ('{nostudy_csv}', 'study')),
                 id='table-bo-missing-study'),
    pytest.param(Api(lambda f: tables.check_results_table(
        _gait_table(diverged=['maybe'] * 20), 'mine.csv'), ValueError,
        ('mine.csv', 'diverged', "'maybe'")), id='table-diverged-text'),
    pytest.param(Api(lambda f: figures.figure4(
        _gait_table(), _bo_table().drop(columns='objective_value')),
        ValueError, ('objective_value',)), id='figure4-bo-columns'),
    pytest.param(Api(lambda f: figures.figure4(_gait_table().drop(
        columns='power_w')), ValueError, ('power_w',)),
        id='figure4-grid-columns'),
    pytest.param(Api(lambda f: __import__(
        'snake_suite.agents.ppo', fromlist=['ppo']).load_policy(
            f['unsafe_pt']), ValueError, ('{unsafe_pt}',), UNSAFE_ADVICE),
        id='load-policy-unsafe-pickle'),
    pytest.param(Api(lambda f: __import__(
        'snake_suite.agents.ppo', fromlist=['ppo']).load_policy(
            f['nan_pt']), ValueError, ('{nan_pt}', 'finite')),
        id='load-policy-nan-weights'),
    # Issue 22 (the item in each id).
    pytest.param(Api(lambda f: tables.read_table(
        f['cut_csv'], tables.REQUIRED['bayesopt']), ValueError,
        ('{cut_csv}', '{cut_row}', '{cut_fields}', '{header_fields}')),
        id='i2-read-cut-mid-row'),
    pytest.param(Api(lambda f: tables.check_results_table(
        _gait_table(power_j3_w=-1.0), 'mine.csv'), ValueError,
        ('mine.csv', 'power_j3_w', 'negative', 'row 1')),
        id='i3-table-negative-joint-power'),
    pytest.param(Api(lambda f: _gym_reset(options={'foo': 1}), ValueError,
                     ("'foo'", 'target_velocity')), id='i4-gym-reset-options'),
    pytest.param(Api(lambda f: suite.load(
        'snake', 'track_velocity', task_kwargs={'n_modules': 10**6}),
        ValueError, ('n_modules', 'MAX_MODULES', '200', str(10**6))),
        id='i5-load-a-million-modules'),
    pytest.param(Api(lambda f: suite.load(
        'snake', 'track_velocity', task_kwargs={'n_modules': 1000}),
        ValueError, ('n_modules', '200')), id='i7-load-1000-modules'),
    pytest.param(Api(lambda f: _policy('os:system')(None), ValueError,
                     ('os:system', 'TypeError')), id='i6-user-policy-raises'),
    pytest.param(Api(lambda f: _policy(f'{__name__}:_broken_factory'),
                     ValueError, (f'{__name__}:_broken_factory',
                                  'ZeroDivisionError')),
                 id='i6-user-factory-raises'),
    pytest.param(Api(lambda f: controllers.resolve('gait:5,0.2,60,60'),
                     ValueError, ('omega', 'command line'),
                     ('pass allow_out_of_range',)),
                 id='i15-gait-range-message'),
    pytest.param(Api(lambda f: __import__(
        'snake_suite.agents.ppo', fromlist=['ppo']).PPOConfig(
            total_timesteps=10**30), ValueError,
        ('total_timesteps', 'MAX_TOTAL_TIMESTEPS')),
        id='i16-config-timesteps-1e30'),
    *[pytest.param(Api(lambda f, dt=dt: suite.load(
        'snake', 'track_velocity', task_kwargs={'control_timestep': dt}),
        ValueError, ('control_timestep', 'physics_timestep')),
        id=f'i11-control-timestep-{dt:g}') for dt in (0.0, 1e-9,
                                                      float('nan'))],
]


def _broken_factory():
  """A user's policy factory with a bug of its own."""
  return 1 / 0


def _policy(spec):
  return controllers.resolve(spec).make()


def _gym_reset(**kwargs):
  gym_env = pytest.importorskip('snake_suite.wrappers.gym_env')
  env = gym_env.SnakeGymEnv()
  try:
    return env.reset(**kwargs)
  finally:
    env.close()


@pytest.mark.parametrize('case', API_CASES)
def test_bad_api_input_raises_naming_the_culprit(case, files):
  with pytest.raises(case.error) as info:
    case.call(files)
  message = str(info.value)
  for culprit in case.culprits:
    assert culprit.format(**files) in message, message
  for text in case.absent:
    assert text not in message, message


def test_good_tables_load_exactly_as_pandas_reads_them():
  for name, file in tables.TABLES.items():
    with importlib.resources.as_file(tables.shipped(file)) as path:
      raw = pd.read_csv(path, compression='infer')
      for required in (None, tables.REQUIRED[name]):
        pd.testing.assert_frame_equal(tables.read_table(path, required),
                                      raw, check_exact=True)
    pd.testing.assert_frame_equal(tables.load_baseline_table(name), raw,
                                  check_exact=True)


def _unused_port() -> int:
  with socket.socket() as s:
    s.bind(('127.0.0.1', 0))
    return s.getsockname()[1]


def test_unreachable_ray_address_fails_fast_naming_it(tmp_path, capsys):
  pytest.importorskip('ray', reason='Ray is optional: pip install '
                                    "'snake-suite[ray]' to test its executor")
  from snake_suite.agents import search
  address = f'127.0.0.1:{_unused_port()}'
  start = time.perf_counter()
  with pytest.raises(ValueError, match=address):
    search.RayExecutor({}, address=address)
  code = _main(['grid-search', '--out', str(tmp_path / 'g'), '--executor',
                   'ray', '--address', address, *TINY_GRID])
  assert time.perf_counter() - start < 20
  err = capsys.readouterr().err
  assert code == 2 and address in err and 'Traceback' not in err, err
  with pytest.raises(ValueError, match='HOST:PORT'):
    search.RayExecutor.check_address('no-port-here')
