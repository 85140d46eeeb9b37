"""`snake-suite replicates --out DIR`: the comparison on replicates, with CIs.

The envelope is re-chosen on replicate episodes (selection seeds) and
reported on fresh ones, each policy runs K replicates at every target, and
every claim is decided by its 95 % interval (`experiments.replicated`).
Resumable: rerun with the same --out.
"""

from __future__ import annotations

import argparse
import json
import pathlib

import pandas as pd

from snake_suite.agents import controllers, robust_envelope
from snake_suite.cli import CommandError, arguments
from snake_suite.experiments import (
  paper_claims,
  ppo_report,
  replicated,
  shipped_envelope,
)
from snake_suite.protocol import envelope, evaluation, replicates, tables
from snake_suite.utils import fileio, versions


def _policy(text: str) -> tuple[str, str]:
  """NAME=SPEC, or a bare SPEC named by itself."""
  name, sep, spec = text.partition('=')
  if not sep:
    return text, text
  if not name or not spec:
    raise argparse.ArgumentTypeError(
        f'expected NAME=SPEC or SPEC, got {text!r}.')
  return name, spec


def add_arguments(parser: argparse.ArgumentParser) -> None:
  parser.add_argument('--out', required=True, type=arguments.output_folder,
                      help='run folder (rerun with the same one to resume)')
  parser.add_argument('--policy', action='append', type=_policy,
                      metavar='[NAME=]SPEC',
                      help='a controller to compare; repeat for training '
                           'seeds; the first is the one the claims are '
                           'stated for (default: ppo:pretrained)')
  parser.add_argument('--variant', action='append', type=_policy,
                      metavar='[NAME=]SPEC',
                      help='another configuration to compare (not counted '
                           'as a training seed); repeatable')
  parser.add_argument('--replicates', type=arguments.positive_int,
                      default=replicates.REPLICATES,
                      help='K, episodes per point (default %(default)s)')
  parser.add_argument('--joint-noise', type=arguments.finite_float,
                      default=replicates.JOINT_NOISE_RAD,
                      help='sigma of the initial joint angles, rad '
                           '(default %(default)s)')
  parser.add_argument('--selection-replicates', type=arguments.positive_int,
                      default=None,
                      help='episodes per envelope candidate (default '
                           f'{robust_envelope.SELECTION_REPLICATES})')
  parser.add_argument('--top', type=arguments.positive_int, default=None,
                      help='envelope candidates per velocity bin (default '
                           f'{robust_envelope.TOP_CANDIDATES})')
  parser.add_argument('--bins', type=arguments.positive_int, default=None,
                      help='velocity bins of the envelope (default '
                           f'{envelope.DEFAULT_BINS})')
  parser.add_argument('--targets', type=arguments.target_velocity_list,
                      default=None,
                      help="target velocities (default: the paper's 46)")
  parser.add_argument('--steps', type=arguments.episode_steps,
                      default=evaluation.EPISODE_STEPS)
  parser.add_argument('--skip', type=arguments.non_negative_int,
                      default=evaluation.SKIP_STEPS)
  parser.add_argument('--workers', type=arguments.positive_int, default=2,
                      help='evaluation processes (default 2)')
  parser.add_argument('--against-shipped', action='store_true',
                      help="compare the policies with the shipped envelope "
                           "on the shipped run's protocol (K, seeds, steps) "
                           'instead of choosing the envelope again; '
                           'simulates only the policies')
  parser.add_argument('--paper-claims', action='store_true',
                      help="the paper's four other claims (linear power, BO "
                           'against the grid, gait type, head joint) on '
                           "the shipped run's replicates, each decided by "
                           'its interval')
  parser.add_argument('--tracked-scale', choices=('true', 'paper'),
                      default=None,
                      help="with --against-shipped: the scale the policies "
                           "were trained to track v_t in ('paper' for "
                           "reward_velocity='authors'; default: read from "
                           "the PPO policies' training configs, else 'true'; "
                           'one that contradicts them is refused)')
  parser.add_argument('--quiet', action='store_true', help='no progress bars')


# Options --against-shipped takes from the shipped run instead.
_PROTOCOL_OPTIONS = {'replicates': replicates.REPLICATES,
                     'joint_noise': replicates.JOINT_NOISE_RAD,
                     'selection_replicates': None, 'top': None, 'bins': None,
                     'steps': evaluation.EPISODE_STEPS,
                     'skip': evaluation.SKIP_STEPS}


def _against_shipped(args: argparse.Namespace) -> int:
  changed = [f"--{name.replace('_', '-')}" for name, default
             in _PROTOCOL_OPTIONS.items() if getattr(args, name) != default]
  if changed or args.variant:
    raise CommandError(
        f"--against-shipped uses the shipped run's protocol and envelope; "
        f"drop {', '.join(changed + ['--variant'] * bool(args.variant))}.")
  if not args.policy:
    raise CommandError('--against-shipped needs at least one --policy.')
  policies = dict(args.policy)
  if len(policies) != len(args.policy):
    raise CommandError('--policy names must be distinct.')
  summary = shipped_envelope.run(
      args.out, policies, args.tracked_scale, targets=args.targets,
      workers=args.workers, progress=not args.quiet)
  claims = pd.DataFrame(summary['claims'])
  for name, table in claims.groupby('policy', sort=False):
    print(f'## {name}')
    print(replicated.format_claims(table))
  print(f'Tables: {args.out}/comparison.csv, claims.csv, seeds.csv')
  return 0


def _paper_claims(args: argparse.Namespace) -> int:
  changed = [f"--{name.replace('_', '-')}" for name, default
             in _PROTOCOL_OPTIONS.items() if getattr(args, name) != default]
  if changed or args.policy or args.variant or args.against_shipped:
    raise CommandError("--paper-claims uses the shipped run's policy and "
                       'protocol; drop ' + ', '.join(
                           changed + ['--policy'] * bool(args.policy) +
                           ['--variant'] * bool(args.variant) +
                           ['--against-shipped'] * args.against_shipped)
                       + '.')
  inputs = paper_claims.shipped_inputs()
  table, numbers = paper_claims.measure(
      inputs['policy'], inputs['envelope'],
      controllers.resolve(inputs['spec']).make())
  out = pathlib.Path(args.out)
  tables.write_table(table, out / 'paper_claims.csv')
  fileio.write_text(out / 'paper_claims.json', json.dumps(
      {'numbers': numbers, 'versions': versions.environment()}, indent=2,
      default=float) + '\n')
  print(replicated.format_claims(table))
  return 0


def run(args: argparse.Namespace) -> int:
  if args.paper_claims:
    return _paper_claims(args)
  if args.against_shipped:
    return _against_shipped(args)
  if args.tracked_scale is not None:
    raise CommandError('--tracked-scale applies with --against-shipped '
                       '(the full run states its claims for true velocity).')
  if args.joint_noise < 0:
    raise CommandError(f'--joint-noise must be >= 0, got {args.joint_noise}.')
  evaluation.check_protocol(args.steps, args.skip)
  policies = dict(args.policy or [('ppo:pretrained', 'ppo:pretrained')])
  if len(policies) != len(args.policy or [None]):
    raise CommandError('--policy names must be distinct.')
  report = replicates.Replicates(k=args.replicates,
                                 joint_noise_rad=args.joint_noise)
  selection = replicates.Replicates(
      k=args.selection_replicates or robust_envelope.SELECTION_REPLICATES,
      joint_noise_rad=args.joint_noise, first_seed=replicates.SELECTION_SEED)
  summary = replicated.run_experiment(
      args.out, policies, dict(args.variant or []), report=report,
      selection=selection,
      targets=args.targets or ppo_report.TARGET_VELOCITIES, bins=args.bins,
      top=args.top, steps=args.steps, skip=args.skip, workers=args.workers,
      progress=not args.quiet)
  print(replicated.format_claims(pd.DataFrame(summary['claims'])))
  print(f'Report: {args.out}/report.md')
  return 0
