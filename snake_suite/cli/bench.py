"""`snake-suite bench WHAT`: the speed benchmarks, side by side in one run.

* `env`: environment steps/s against raw MuJoCo steps/s on the same model;
* `grid`: the batched gait engine at 1 and 2 threads against a bare
  `mujoco.rollout` of the same sets;
* `ppo`: PPO training throughput, in-house against Stable-Baselines3;
* `record`: an episode with and without Rerun recording;
* `substeps`: the core's physics call against one `mujoco.rollout` call
  per copy-step (the lever "One step, array-first" names), checked bit for
  bit alike;
* `vector`: the vectorised env (`wrappers.vector`) at 1 and 2 threads
  against the same copies stepped one after another;
* `versions`: the headline figures and claims under the running MuJoCo
  release (`benchmarks.version_study`), one folder per release, and the
  table of every release run into the same folder (docs/versions.md).

Each prints its ratios with the load average: absolute times on a shared
machine are noisy, ratios measured in one run are not.
"""

from __future__ import annotations

import argparse
import os
import pathlib

from snake_suite.agents import gait_engine
from snake_suite.benchmarks import (
  env_speed,
  ppo_speed,
  substep_speed,
  vector_speed,
  version_study,
)
from snake_suite.cli import CommandError, arguments, train
from snake_suite.experiments import replicated
from snake_suite.protocol import evaluation, replicates
from snake_suite.utils import fileio

_DEFAULT_TARGET = 0.15  # m/s, the paper's savings example.


def add_arguments(parser: argparse.ArgumentParser) -> None:
  benches = parser.add_subparsers(dest='bench', metavar='WHAT', required=True)
  env = benches.add_parser('env', help='env steps/s vs raw MuJoCo steps/s')
  env.add_argument('--steps', type=arguments.positive_int, default=1000)
  env.add_argument('--rounds', type=arguments.positive_int, default=3)
  env.set_defaults(bench_func=_env)

  grid = benches.add_parser('grid', help='the batched gait engine (1 vs 2 '
                            'threads, vs a bare mujoco.rollout)')
  grid.add_argument('--sets', type=arguments.positive_int, default=32,
                    help='parameter sets per measurement')
  grid.add_argument('--steps', type=arguments.positive_int, default=1000)
  grid.add_argument('--repeats', type=arguments.positive_int, default=2,
                    help='interleaved repetitions; the best counts')
  grid.add_argument('--json', help='also write the figures to this file')
  grid.set_defaults(bench_func=_grid)

  ppo = benches.add_parser('ppo', help='PPO training throughput: in-house '
                           'vs SB3')
  ppo.add_argument('--out', default='runs/bench_ppo', help='result folder')
  ppo.add_argument('--steps', type=arguments.non_negative_int,
                   default=200_000,
                   help='training steps of each PPO (0: workers only)')
  ppo.add_argument('--chunk', type=arguments.positive_int, default=32_768,
                   help='steps per alternating training piece')
  ppo.add_argument('--anchor', action='store_true',
                   help='also train SB3 with one copy, n_steps 2048, '
                        "minibatch 64 (the issue's anchor)")
  ppo.add_argument('--ray', action='store_true',
                   help='also measure collection on Ray actors, 1 against 2 '
                        '(a local Ray instance)')
  ppo.add_argument('--memory-steps', type=arguments.non_negative_int,
                   default=65_536,
                   help='steps of the peak-RSS training (0: skip it)')
  ppo.add_argument('--rounds', type=arguments.positive_int, default=3,
                   help='rounds of the worker measurement')
  train.add_config_arguments(ppo)
  ppo.set_defaults(bench_func=_ppo)

  record = benches.add_parser('record', help='an episode with and without '
                              'recording')
  record.add_argument('--steps', type=arguments.positive_int, default=1000)
  record.add_argument('--repeats', type=arguments.positive_int, default=5)
  record.add_argument('--target-velocity', type=arguments.positive_float,
                      default=_DEFAULT_TARGET)
  record.add_argument('--per-step-log', action='store_true',
                      help='also time one rr.log call per entity and step')
  record.set_defaults(bench_func=_record)

  vector = benches.add_parser('vector', help='the vectorised env: 1 vs 2 '
                              'threads vs sequential single envs')
  vector.add_argument('--num-envs', type=arguments.positive_int, default=16)
  vector.add_argument('--steps', type=arguments.positive_int, default=200)
  vector.add_argument('--rounds', type=arguments.positive_int, default=3,
                      help='alternating rounds; each figure is the best')
  vector.set_defaults(bench_func=_vector)

  substeps = benches.add_parser(
      'substeps', help="the core's physics call vs one mujoco.rollout call "
      'per copy-step')
  substeps.add_argument('--num-envs', type=arguments.positive_int,
                        default=16)
  substeps.add_argument('--steps', type=arguments.positive_int, default=200)
  substeps.add_argument('--rounds', type=arguments.positive_int, default=3,
                        help='alternating rounds; each figure is the best')
  substeps.set_defaults(bench_func=_substeps)

  study = benches.add_parser(
      'versions', help="the headline figures and claims under this "
      "interpreter's MuJoCo; the table of every release run into --out")
  study.add_argument('--out', type=arguments.output_folder,
                     default='runs/versions',
                     help='result folder, shared by the releases '
                          '(default %(default)s)')
  study.add_argument('--targets', type=arguments.target_velocity_list,
                     default=None,
                     help="target velocities (default: the paper's five, "
                          '0.05-0.25 m/s)')
  study.add_argument('--replicates', type=arguments.positive_int,
                     default=None,
                     help="K, episodes per point (default: the shipped "
                          "run's 8, on its report seeds)")
  study.add_argument('--steps', type=arguments.episode_steps, default=None,
                     help="episode length (default: the shipped run's)")
  study.add_argument('--skip', type=arguments.non_negative_int,
                     default=None,
                     help="discarded start (default: the shipped run's)")
  study.add_argument('--workers', type=arguments.positive_int, default=2,
                     help='processes for the policy episodes (default 2)')
  study.add_argument('--table-only', action='store_true',
                     help='simulate nothing: rebuild the table from --out')
  study.add_argument('--quiet', action='store_true', help='no progress bars')
  study.set_defaults(bench_func=_versions)


def run(args: argparse.Namespace) -> int:
  return args.bench_func(args)


def _env(args: argparse.Namespace) -> int:
  print(env_speed.format_result(env_speed.bench_env(args.steps, args.rounds)))
  return 0


def _substeps(args: argparse.Namespace) -> int:
  result = substep_speed.bench_substeps(args.num_envs, args.steps,
                                        args.rounds)
  print(result.format())
  return 0 if result.identical else 1


def _grid(args: argparse.Namespace) -> int:
  result = gait_engine.benchmark(n_sets=args.sets, steps=args.steps,
                                 repeats=args.repeats, chunk_size=args.sets)
  for key, value in result.items():
    print(f'{key:36s} {value:.3f}' if isinstance(value, float) else
          f'{key:36s} {value}')
  if args.json:
    fileio.write_json(args.json, result)
  return 0


def _ppo(args: argparse.Namespace) -> int:
  config, _ = train.config_from_args(args)
  out = pathlib.Path(args.out)
  out.mkdir(parents=True, exist_ok=True)
  collection = ppo_speed.measure_collection(rounds=args.rounds)
  if args.ray:
    collection += ppo_speed.measure_collection(
        ppo_speed.RAY_LAYOUTS, rounds=args.rounds, executor='ray')
  print(ppo_speed.markdown(collection, None, config), flush=True)
  memory = None
  if args.memory_steps > 0:
    memory = ppo_speed.measure_memory(config, args.memory_steps)
    print(ppo_speed.markdown([], None, config, memory), flush=True)
  training = None
  if args.steps > 0:
    ppo_speed.check_sb3()
    training = ppo_speed.compare_training(config, args.steps, args.chunk,
                                          args.anchor)
  result = {'config': config.to_dict(), 'collection': collection,
            'memory': memory, 'training': training,
            'load_average': os.getloadavg()}
  text = ppo_speed.markdown(collection, training, config, memory)
  text += f'\nload average (1, 5, 15 min) at the end: {os.getloadavg()}\n'
  fileio.write_json(out / 'bench_ppo.json', result)
  fileio.write_text(out / 'bench_ppo.md', text)
  print(text)
  return 0


def _record(args: argparse.Namespace) -> int:
  # Local: recording needs Rerun, which no other benchmark loads.
  from snake_suite.visualisation import recording
  result = recording.benchmark(steps=args.steps, repeats=args.repeats,
                               target_velocity=args.target_velocity,
                               per_step_log=args.per_step_log)
  print(f'{result["steps"]}-step episode, median of {args.repeats}:')
  print(f'  without recording          {result["plain"] * 1e3:8.1f} ms')
  print(f'  with capture (loop only)   {result["capture"] * 1e3:8.1f} ms')
  print(f'  save_rrd (send_columns)    {result["save"] * 1e3:8.1f} ms '
        f'(first in process: {result["save_first"] * 1e3:.1f} ms)')
  print(f'  with recording, total      {result["recorded"] * 1e3:8.1f} ms')
  if 'per_step_log' in result:
    print(f'  per-step rr.log instead    {result["per_step_log"] * 1e3:8.1f} '
          'ms (poses and 12 series only)')
  print(f'overhead: {result["overhead_percent"]:+.1f} % wall clock, '
        f'{result["cpu_overhead_percent"]:+.1f} % process CPU time '
        '(budget: +20 %)')
  return 0


def _vector(args: argparse.Namespace) -> int:
  print(vector_speed.bench_vector(args.num_envs, args.steps,
                                  args.rounds).format())
  return 0


def _versions(args: argparse.Namespace) -> int:
  out = pathlib.Path(args.out)
  if not args.table_only:
    summary = replicated.shipped_summary()
    if summary is None:
      raise FileNotFoundError('the package ships no replicated run '
                              f'({replicated.SHIPPED_SUMMARY}).')
    shipped = summary['replicates']
    report = replicates.Replicates(
        k=args.replicates or shipped['k'],
        joint_noise_rad=shipped['joint_noise_rad'],
        first_seed=shipped['first_seed'])
    steps = summary['steps'] if args.steps is None else args.steps
    skip = summary['skip'] if args.skip is None else args.skip
    evaluation.check_protocol(steps, skip)  # bad input is not a release's
    targets = args.targets or version_study.PAPER_TARGETS  # failure.
    try:
      result = version_study.run_study(targets, report, steps, skip,
                                       args.workers,
                                       progress=not args.quiet)
    except Exception as error:  # the release's own failure: recorded,
      # with its traceback, for the table (an expected outcome of the
      # study, not a bug of the command).
      folder = version_study.failure_record(out, error)
      _write_versions_table(out)
      raise CommandError(
          f'the study does not run under this release: {type(error).__name__}'
          f': {error} (recorded with its traceback in {folder}/'
          f'{version_study.SUMMARY})') from error
    folder = version_study.write(result, out)
    print(f'{folder}: {result.episodes["policy"]} policy and '
          f'{result.episodes["envelope"]} envelope episodes in '
          f'{result.timing["wall_s"]:.0f} s, load average at the end '
          f'{result.timing["load_average_at_end"]}')
  print(_write_versions_table(out))
  return 0


def _write_versions_table(out: pathlib.Path) -> str:
  """OUT/table.md from every release under OUT; returns its text."""
  records = version_study.read_records(out)
  if not records:
    raise FileNotFoundError(f'no release results under {out} '
                            '(mujoco-*/summary.json).')
  text = version_study.table_markdown(records)
  fileio.write_text(out / 'table.md', text + '\n')
  return text
