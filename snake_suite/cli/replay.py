"""`snake-suite replay`: record controllers' episodes to Rerun, video, montage.

    snake-suite replay --controller gait:1.0,0.2,60,60 --save gait.rrd
    snake-suite replay --controller ppo:pretrained --controller gait:1,0.2,60,60 --save cmp.rrd
    snake-suite replay --compare --grid runs/grid/grid_results.csv --save c.rrd
    snake-suite replay --controller mylab.gaits:wave --connect
    snake-suite replay --policy pretrained --montage figure2.png

Several controllers run side by side in one recording. The Rerun sinks are
rerun's own script flags (`--save`, `--connect`, `--serve`, `--stdout`,
`--headless`); `--save` goes through the project's atomic writer, and with
no sink, video or montage the viewer is spawned (`--spawn` asks for it
explicitly).
"""

from __future__ import annotations

import argparse
import dataclasses
import socket
import urllib.parse

import rerun as rr

from snake_suite.agents import controllers
from snake_suite.cli import CommandError, arguments
from snake_suite.visualisation import recording, rendering, replay, video


def add_arguments(parser: argparse.ArgumentParser) -> None:
  parser.add_argument('--controller', action='append', default=[],
                      metavar='SPEC',
                      help='gait:OMEGA,Y,A,LAMBDA, ppo:pretrained, ppo:PATH or '
                           'module:attribute (repeat to compare)')
  parser.add_argument('--policy', metavar='PATH|pretrained',
                      help='shortcut for --controller ppo:PATH')
  parser.add_argument('--gait', metavar='OMEGA,Y,A,LAMBDA',
                      help='shortcut for --controller gait:OMEGA,Y,A,LAMBDA')
  parser.add_argument('--grid', metavar='TABLE.csv|shipped',
                      help='the gait of a grid-search results table (or the '
                      'shipped one) with the least power within '
                      '--grid-tolerance of v_t')
  parser.add_argument('--grid-tolerance', type=arguments.positive_float,
                      default=None, metavar='M_S',
                      help="m/s (default: that of the paper's Figure 5, 0.01)")
  parser.add_argument('--compare', action='store_true',
                      help='the shipped policy (unless --policy) and a gait '
                      "side by side: --gait, --grid, or the shipped grid's "
                      'most efficient gait at v_t')
  parser.add_argument('--target-velocity', type=arguments.target_velocity,
                      default=replay.DEFAULT_TARGET_VELOCITY,
                      help='v_t in m/s')
  parser.add_argument('--seed', type=int, default=0)
  parser.add_argument('--steps', type=arguments.episode_steps, default=None,
                      help='control steps (default: a whole episode)')
  arguments.add_task_arguments(parser)
  rr.script_add_args(parser)
  parser.add_argument('--spawn', action='store_true',
                      help='open the Rerun viewer (needs a display)')
  parser.add_argument('--video', metavar='FILE.mp4', type=arguments.output_file,
                      help='render from a tracking camera (needs OpenGL, '
                           'imageio)')
  parser.add_argument('--montage', metavar='FILE.png', type=arguments.output_file,
                      help="the paper's Figure 2: frames every 150 ms at two "
                           'target velocities')
  parser.add_argument('--montage-velocities', default=(0.05, 0.25),
                      type=arguments.positive_float_list, metavar='V1,V2',
                      help='target velocities of the rows')
  parser.add_argument('--montage-start', type=arguments.non_negative_int,
                      default=200,
                      help='first montage step (after the start-up transient)')
  parser.add_argument('--width', type=arguments.positive_int, default=320)
  parser.add_argument('--height', type=arguments.positive_int, default=240)


def _controllers(args: argparse.Namespace) -> list[controllers.Controller]:
  if args.compare and not args.policy:
    args.policy = 'pretrained'
  if args.gait and args.grid:
    raise CommandError('give --gait or --grid, not both.')
  if args.compare and not args.gait:
    args.grid = args.grid or 'shipped'
  specs = list(args.controller)
  if args.policy:
    specs.append(f'ppo:{args.policy}')
  if args.gait:
    specs.append(f'gait:{args.gait}')
  chosen = [controllers.resolve(spec) for spec in specs]
  if args.grid:
    params, selected = replay.most_efficient_gait(
        args.grid, args.target_velocity, args.grid_tolerance)
    print(f'--grid: the least-power gait within {selected["tolerance_mps"]} '
          f'm/s of v_t in {args.grid}: {params}')
    chosen.append(controllers.gait_controller(params, selected=selected))
  if not chosen:
    raise CommandError('give a controller: --controller SPEC, --policy '
                       'PATH|pretrained, --gait OMEGA,Y,A,LAMBDA or --grid '
                       'TABLE.csv.')
  names = [c.name for c in chosen]
  for i, c in enumerate(chosen):  # unique entity names in the recording.
    if names.count(c.name) > 1:
      chosen[i] = dataclasses.replace(c, name=f'{c.name}_{i}')
  return chosen


def _rerun_sinks(args: argparse.Namespace) -> tuple[bool, bool]:
  """(write --save, stream to a viewer or server) as the flags ask."""
  streamed = args.connect or args.serve or args.stdout or args.spawn
  if not (args.save or streamed or args.video or args.montage
          or args.headless):
    streamed = True  # rerun's default: spawn a viewer.
  return bool(args.save), bool(streamed)


WEB_PORT = 9090  # rerun's default web viewer port.


def _free_port(preferred: int) -> int:
  """`preferred` if nothing listens there, else a free port the OS picks
  (rerun would pick one itself but not say which)."""
  with socket.socket() as probe:
    try:
      probe.bind(('', preferred))
      return preferred
    except OSError:
      probe.bind(('', 0))
      return probe.getsockname()[1]


def _serve(blueprint) -> 'rr.RecordingStream':
  """`--serve`: rerun's gRPC server and web viewer, as `rr.script_setup`
  starts them, with both URLs printed (rerun's own setup prints neither)."""
  rr.init(recording.APP_ID, default_enabled=True, strict=True)
  rec = rr.get_global_data_recording()
  grpc_url = rec.serve_grpc(default_blueprint=blueprint)
  port = _free_port(WEB_PORT)
  rr.serve_web_viewer(web_port=port, connect_to=grpc_url,
                      open_browser=replay.display_problem() is None)
  print(f'Serving the Rerun web viewer at http://localhost:{port}/?url='
        f'{urllib.parse.quote(grpc_url, safe="")} (a native viewer: '
        f'rerun --connect {grpc_url}); Ctrl-C stops it.', flush=True)
  return rec


def run(args: argparse.Namespace) -> int:
  save, stream = _rerun_sinks(args)
  if not (save or stream or args.video or args.montage):
    raise CommandError('nothing to write: give --save FILE.rrd, --connect, '
                       '--spawn, --video FILE.mp4 or --montage FILE.png.')
  spawning = stream and not (args.connect or args.serve or args.stdout)
  if spawning and (problem := replay.display_problem()):
    raise CommandError(f'cannot open the Rerun viewer: {problem}. Use --save '
                       'FILE.rrd and open it with `rerun FILE.rrd` on a '
                       'machine with a display.')
  chosen = _controllers(args)
  if args.montage and len(chosen) > 1:
    raise CommandError('--montage shows one controller.')
  if args.video or args.montage:
    problem = rendering.rendering_problem() or (
        video.video_writer_problem() if args.video else None)
    if problem:
      raise CommandError(problem)
  task = arguments.task_spec(args)
  runs = {}
  if save or stream or args.video:
    runs = {c.name: replay.record(c, args.target_velocity, args.seed,
                                  args.steps, task) for c in chosen}
  episodes = {name: episode for name, (_, episode) in runs.items()}
  for name, episode in episodes.items():
    print(f'{name}: {replay.describe(episode)}')
  if save:
    path = recording.save_rrd(args.save, episodes)
    print(f'Saved {path}; open it with: rerun {path}')
  if stream:
    sink_args = argparse.Namespace(**{**vars(args), 'save': None,
                                      'headless': False})
    blueprint = recording.blueprint(list(episodes))
    if args.serve:
      rec = _serve(blueprint)
    else:
      rec = rr.script_setup(sink_args, recording.APP_ID,
                            default_blueprint=blueprint)
    recording.log_episodes(rec, episodes)
    rr.script_teardown(sink_args)
  if args.video:
    replay.save_video(args.video, runs, args.width, args.height)
  if args.montage:
    replay.save_montage(args.montage, chosen[0], args.montage_velocities,
                        args.montage_start, args.seed, args.steps,
                        args.width, args.height, task)
  return 0
