"""`snake-suite replay` and `snake-suite bench-record`: record controllers.

    snake-suite replay --gait 1.0,0.2,60,60 --save gait.rrd
    snake-suite replay --policy pretrained --gait 1.0,0.2,60,60 --save cmp.rrd
    snake-suite replay --compare --grid runs/grid/grid_results.csv --save c.rrd
    snake-suite replay --policy runs/ppo/ppo_policy.pt --video ppo.mp4
    snake-suite replay --policy pretrained --montage figure2.png
    snake-suite bench-record --steps 1000 --repeats 5

The controllers come from other modules, imported only when asked for:
`snake_suite.agents.GaitEquation` and `snake_suite.agents.ppo.policy`
(`load_pretrained`, `load_policy`).
"""

from __future__ import annotations

import dataclasses
import importlib
import os
import pathlib
import sys
from typing import Any, Callable

import numpy as np

from snake_suite.protocol import evaluation
from snake_suite.reporting import recording
from snake_suite.reporting import video
from snake_suite.agents import gait

DEFAULT_TARGET_VELOCITY = 0.15  # m/s, the speed of the paper's comparison.
VIDEO_GAP_PX = 8  # black columns between side-by-side clips (even width).
GAIT_FIELDS = gait.PARAMETERS  # omega, y, amplitude_deg, lambda_deg


class ControllerUnavailableError(RuntimeError):
  """A controller's module is not there (yet): the message says which."""


@dataclasses.dataclass(frozen=True)
class Controller:
  """A named way to build a fresh policy, and what to record about it."""

  name: str  # entity path part: 'ppo', 'gait'.
  make: Callable[[], recording.Policy]
  metadata: dict[str, Any]


def parse_gait(text: str) -> dict[str, float]:
  """'OMEGA,Y,A,LAMBDA' -> {'omega': .., 'y': .., ...}.

  Raises:
    ValueError: Not four comma-separated numbers.
  """
  parts = text.split(',')
  try:
    values = [float(p) for p in parts]
  except ValueError:
    values = []
  if len(values) != len(GAIT_FIELDS):
    raise ValueError(f'--gait takes four numbers OMEGA,Y,A,LAMBDA (A and '
                     f'LAMBDA in degrees), got {text!r}.')
  return dict(zip(GAIT_FIELDS, values))


def _import(module: str, attribute: str, what: str):
  try:
    return getattr(importlib.import_module(module), attribute)
  except (ImportError, AttributeError) as e:
    raise ControllerUnavailableError(
        f'{what} needs {module}.{attribute}, which is not available in this '
        f'installation ({e}).') from e


def gait_controller(params: dict[str, float],
                    **metadata: Any) -> Controller:
  """The gait equation with `params` (see `parse_gait`)."""
  gait_cls = _import('snake_suite.agents', 'GaitEquation', '--gait')
  return Controller(
      name='gait', make=lambda: gait_cls(*(params[k] for k in GAIT_FIELDS)),
      metadata=dict(controller='gait_equation', parameters=params,
                    **metadata))


def most_efficient_gait(table: str | os.PathLike, target_velocity: float,
                        tolerance: float | None = None
                        ) -> tuple[dict[str, float], dict[str, Any]]:
  """The least-power gait of a results table that runs at about v_t.

  Args:
    table: A results table with gait parameter columns: a file such as
      `snake-suite grid-search`'s grid_results.csv, or 'shipped' for the
      package's grid-search table.
    target_velocity: v_t, m/s.
    tolerance: Largest |velocity_mps - v_t| of a candidate, m/s
      (`ppo_figures.SPEED_TOLERANCE` if None, as for the paper's Figure 5).

  Returns:
    (parameters by `GAIT_FIELDS` name, how the row was chosen).

  Raises:
    FileNotFoundError: No such table.
    ValueError: Missing columns, or no gait within the tolerance.
  """
  from snake_suite.reporting import ppo_figures  # pylint: disable=g-import-not-at-top
  columns = _import('snake_suite.agents.gait', 'PARAMETER_COLUMNS', '--grid')
  tolerance = ppo_figures.SPEED_TOLERANCE if tolerance is None else tolerance
  if str(table) == 'shipped':
    from snake_suite.protocol import tables  # pylint: disable=g-import-not-at-top
    rows = tables.load_baseline_table('grid')
  elif not pathlib.Path(table).is_file():
    raise FileNotFoundError(f'No results table at {table}.')
  else:
    rows = evaluation.read_table(table)
  missing = [columns[k] for k in GAIT_FIELDS if columns[k] not in rows]
  if missing:
    raise ValueError(f'The table {table} lacks the columns {missing}.')
  row = ppo_figures.most_efficient_at(rows, target_velocity, tolerance)
  if row is None:
    raise ValueError(f'No gait in the table {table} runs within {tolerance} '
                     f'm/s of v_t = {target_velocity} m/s.')
  params = {k: float(row[columns[k]]) for k in GAIT_FIELDS}
  chosen = dict(table=str(table), tolerance_mps=tolerance,
                velocity_mps=float(row['velocity_mps']),
                power_w=float(row['power_w']))
  return params, chosen


def ppo_controller(source: str) -> Controller:
  """The shipped PPO policy ('pretrained') or a checkpoint file."""
  if source == 'pretrained':
    load = _import('snake_suite.agents.ppo', 'load_pretrained',
                   '--policy pretrained')
    make, checkpoint = load, 'pretrained'
  else:
    path = pathlib.Path(source)
    if not path.is_file():
      raise FileNotFoundError(f'No policy checkpoint at {path}.')
    load = _import('snake_suite.agents.ppo', 'load_policy', '--policy PATH')
    make, checkpoint = (lambda: load(str(path))), str(path.resolve())

  def checked():
    policy = make()
    if not callable(policy):
      raise TypeError(f'The PPO loader returned {type(policy).__name__}, '
                      'not a policy(timestep) -> action callable.')
    return policy
  return Controller(name='ppo', make=checked,
                    metadata=dict(controller='ppo', checkpoint=checkpoint))


def record(controller: Controller, target_velocity: float, seed: int,
           steps: int | None):
  """Runs one episode of `controller`; returns (env, episode)."""
  from snake_suite import suite  # pylint: disable=g-import-not-at-top
  task_kwargs = dict(target_velocity=target_velocity)
  env = suite.load('snake', 'track_velocity',
                   task_kwargs=dict(task_kwargs, random=seed))
  metadata = dict(controller.metadata, seed=seed, task='snake/track_velocity',
                  task_kwargs=task_kwargs, steps=steps)
  episode = recording.record_episode(env, controller.make(), steps, metadata)
  return env, episode


def display_problem() -> str | None:
  """None where `--spawn` can open a viewer window, else why not."""
  if sys.platform.startswith('linux') and not (
      os.environ.get('DISPLAY') or os.environ.get('WAYLAND_DISPLAY')):
    return 'there is no display (neither DISPLAY nor WAYLAND_DISPLAY is set)'
  if recording.viewer_executable() is None:
    return ("the Rerun viewer executable 'rerun' is not on PATH (it comes "
            "with 'pip install rerun-sdk')")
  return None


def _controllers(args) -> list[Controller]:
  if args.compare and not args.policy:
    args.policy = 'pretrained'
  if args.gait and args.grid:
    raise ValueError('Give --gait or --grid, not both.')
  if args.compare and not args.gait:
    args.grid = args.grid or 'shipped'
  controllers = []
  if args.policy:
    controllers.append(ppo_controller(args.policy))
  if args.gait:
    controllers.append(gait_controller(parse_gait(args.gait)))
  if args.grid:
    params, chosen = most_efficient_gait(args.grid, args.target_velocity,
                                         args.grid_tolerance)
    print(f'--grid: the least-power gait within {chosen["tolerance_mps"]} '
          f'm/s of v_t in {args.grid}: {params}')
    controllers.append(gait_controller(params, selected=chosen))
  if not controllers:
    raise ValueError('Give a controller: --policy PATH|pretrained, --gait '
                     'OMEGA,Y,A,LAMBDA or --grid TABLE.csv, or a policy and a '
                     'gait (side by side).')
  return controllers


def _run_replay(args) -> int:
  if not (args.save or args.spawn or args.video or args.montage):
    raise ValueError('Nothing to write: give --save FILE.rrd, --spawn, '
                     '--video FILE.mp4 or --montage FILE.png.')
  if args.steps is not None and args.steps < 1:
    raise ValueError(f'--steps must be >= 1, got {args.steps}.')
  if args.spawn and (problem := display_problem()):
    raise ValueError(f'--spawn cannot open the viewer: {problem}. Use --save '
                     'FILE.rrd and open it with `rerun FILE.rrd` on a '
                     'machine with a display.')
  controllers = _controllers(args)
  if args.montage and len(controllers) > 1:
    raise ValueError('--montage shows one controller: give --policy or '
                     '--gait, not both.')
  if args.video or args.montage:
    problem = video.rendering_problem() or (
        video.video_writer_problem() if args.video else None)
    if problem:
      raise video.RenderingUnavailableError(problem)

  runs = {}
  if args.save or args.spawn or args.video:
    runs = {c.name: record(c, args.target_velocity, args.seed, args.steps)
            for c in controllers}
  episodes = {name: episode for name, (_, episode) in runs.items()}
  for name, episode in episodes.items():
    print(f'{name}: {_describe(episode)}')
  if args.save or args.spawn:
    path = recording.save_rrd(args.save, episodes, spawn=args.spawn)
    if path:
      print(f'Saved {path}; open it with: rerun {path}')
  if args.video:
    _save_video(args, runs)
  if args.montage:
    _save_montage(args, controllers[0])
  return 0


def _describe(episode: recording.Episode) -> str:
  """One line of protocol figures (after the protocol's skip if long enough)."""
  skip = evaluation.SKIP_STEPS if episode.steps > evaluation.SKIP_STEPS else 0
  s = episode.summary(skip)
  return (f'{s["steps"]} steps (figures after step {skip}): v = '
          f'{s["velocity_mps"]:.3f} m/s (v_t {s["target_velocity_mps"]:.3f}), '
          f'P = {s["power_w"]:.3f} W, P / P_floor = {s["p_over_floor"]:.2f}, '
          f'return = {s["episode_return"]:.2f}')


def _save_video(args, runs) -> None:
  """One video; several controllers are placed side by side."""
  clips = [video.iter_frames(env, episode, width=args.width,
                             height=args.height)
           for env, episode in runs.values()]
  fps = 1.0 / next(iter(runs.values()))[1].control_timestep
  gap = np.zeros((args.height, VIDEO_GAP_PX, 3), dtype=np.uint8)

  def side_by_side(frames):
    parts = [frames[0]]
    for frame in frames[1:]:
      parts += [gap, frame]
    return np.concatenate(parts, axis=1)
  path, count = video.write_video(
      args.video, (side_by_side(frames) for frames in zip(*clips)), fps=fps)
  print(f'Saved {path} ({count} frames at {fps:g} fps, left to right: '
        f'{", ".join(runs)})')


def _save_montage(args, controller: Controller) -> None:
  velocities = [float(v) for v in args.montage_velocities.split(',')]
  rows = []
  for v in velocities:
    env, episode = record(controller, v, args.seed, args.steps)
    shown = video.montage_steps(episode.control_timestep, args.montage_start)
    if shown[-1] > episode.steps:
      raise ValueError(f'--montage-start {args.montage_start} leaves too few '
                       f'steps in a {episode.steps}-step episode.')
    frames = video.render_frames(env, episode, shown, width=args.width,
                                 height=args.height)
    print(f'montage v_t = {v:g}: {_describe(episode)}')
    rows.append((f'v_t = {v:g} m/s', frames,
                 [k * episode.control_timestep for k in shown]))
  path = video.save_montage(
      args.montage, rows, title=f'{controller.metadata["controller"]}: '
      f'frames every {video.MONTAGE_INTERVAL_S * 1000:g} ms')
  print(f'Saved {path}')


def _run_bench(args) -> int:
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


def _guarded(run):
  """Turns a missing controller or renderer into an error message."""

  def func(args) -> int:
    try:
      return run(args)
    except (ControllerUnavailableError, video.RenderingUnavailableError) as e:
      print(f'snake-suite {args.command}: error: {e}', file=sys.stderr)
      return 2
  return func


def add_subparser(subparsers) -> None:
  """Registers `replay` and `bench-record`."""
  p = subparsers.add_parser(
      'replay', help='record an episode of a controller to a Rerun .rrd file',
      description='Runs one episode and records it (3D poses and time '
      'series) to a Rerun .rrd file, a viewer, a video or a montage. With '
      'both --policy and --gait, the two run side by side in one file.')
  p.add_argument('--policy', metavar='PATH|pretrained',
                 help="a PPO checkpoint, or 'pretrained' for the shipped one")
  p.add_argument('--gait', metavar='OMEGA,Y,A,LAMBDA',
                 help='gait-equation parameters (A and LAMBDA in degrees)')
  p.add_argument('--grid', metavar='TABLE.csv|shipped',
                 help='the gait of a grid-search results table (or the '
                 'shipped one) with the least power within --grid-tolerance '
                 'of v_t')
  p.add_argument('--grid-tolerance', type=float, default=None, metavar='M_S',
                 help='m/s (default: that of the paper\'s Figure 5, 0.01)')
  p.add_argument('--compare', action='store_true',
                 help='the shipped policy (unless --policy) and a gait side '
                 'by side: --gait, --grid, or by default the shipped grid\'s '
                 'most efficient gait at v_t')
  p.add_argument('--target-velocity', type=float,
                 default=DEFAULT_TARGET_VELOCITY, help='v_t in m/s')
  p.add_argument('--seed', type=int, default=0)
  p.add_argument('--steps', type=int, default=None,
                 help='control steps (default: a whole episode)')
  p.add_argument('--save', metavar='FILE.rrd', help='write a Rerun file')
  p.add_argument('--spawn', action='store_true',
                 help='open the Rerun viewer (needs a display)')
  p.add_argument('--video', metavar='FILE.mp4',
                 help='render from a tracking camera (needs OpenGL, imageio)')
  p.add_argument('--montage', metavar='FILE.png',
                 help="the paper's Figure 2: frames every 150 ms at two "
                 'target velocities')
  p.add_argument('--montage-velocities', default='0.05,0.25',
                 metavar='V1,V2', help='target velocities of the rows')
  p.add_argument('--montage-start', type=int, default=200,
                 help='first montage step (after the start-up transient)')
  p.add_argument('--width', type=int, default=320)
  p.add_argument('--height', type=int, default=240)
  p.set_defaults(func=_guarded(_run_replay))

  b = subparsers.add_parser(
      'bench-record', help='time an episode with and without recording',
      description='Measures the cost of recording: the same episode without '
      'recording and with capture + save_rrd, interleaved.')
  b.add_argument('--steps', type=int, default=1000)
  b.add_argument('--repeats', type=int, default=5)
  b.add_argument('--target-velocity', type=float,
                 default=DEFAULT_TARGET_VELOCITY)
  b.add_argument('--per-step-log', action='store_true',
                 help='also time one rr.log call per entity and step')
  b.set_defaults(func=_guarded(_run_bench))
