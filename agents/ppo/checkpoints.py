"""PPO checkpoints and policy files; the shipped policies.

`save_checkpoint` and `load_checkpoint` write and read a training state
(weights-only, checked against this code); `load_policy` turns a
checkpoint or an exported policy file (`export_policy`) into a
deterministic `PPOPolicy`; `load_pretrained` and `load_variant` load the
policies shipped in `snake_suite/pretrained/`.

    from snake_suite.agents import ppo
    policy = ppo.load_pretrained()      # policy(timestep) -> action
"""

from __future__ import annotations

import importlib.resources
import io
import json
import os
import pathlib
import pickle
from typing import Any

import numpy as np
import torch

from snake_suite.agents.ppo.algorithm import Agent, PPOPolicy, RunningMeanStd
from snake_suite.agents.ppo.config import PPOConfig
from snake_suite.protocol import tables
from snake_suite.tasks import snake
from snake_suite.utils import fileio

CHECKPOINT_FORMAT = 'snake_suite.ppo/1'
PRETRAINED_POLICY = 'ppo_policy.pt'
PRETRAINED_CONFIG = 'ppo_policy.json'


# --- Checkpoints --------------------------------------------------------------

class CheckpointError(ValueError):
  """A checkpoint file that cannot be read or does not fit this code."""


def tensor_tree(tree: Any) -> Any:
  """`tree` (dicts, lists, tuples) with numpy arrays and scalars as tensors.

  A weights_only checkpoint holds tensors but no numpy objects. The tensors
  are copies: the arrays they came from change as training goes on.
  """
  if isinstance(tree, dict):
    return {key: tensor_tree(value) for key, value in tree.items()}
  if isinstance(tree, (list, tuple)):
    return type(tree)(tensor_tree(value) for value in tree)
  if isinstance(tree, (np.ndarray, np.generic)):
    return torch.from_numpy(np.array(tree))
  return tree


def numpy_tree(tree: Any) -> Any:
  """The inverse of `tensor_tree`: tensors back to numpy arrays (copies)."""
  if isinstance(tree, dict):
    return {key: numpy_tree(value) for key, value in tree.items()}
  if isinstance(tree, (list, tuple)):
    return type(tree)(numpy_tree(value) for value in tree)
  if isinstance(tree, torch.Tensor):
    return tree.numpy().copy()
  return tree


def save_checkpoint(path: str | os.PathLike, state: dict[str, Any]) -> None:
  """Writes `state` atomically (`fileio.write_bytes`).

  Serialised in memory first, then written by the project's writer: torch's
  own file writer turns a full disk or a file-size limit into a bare
  RuntimeError ("unexpected pos ..."), whereas `fileio` raises an OSError
  naming the checkpoint (the previous one stays intact either way).
  """
  state = dict(state, format=CHECKPOINT_FORMAT)
  buffer = io.BytesIO()
  torch.save(state, buffer)
  fileio.write_bytes(path, buffer.getvalue())


def load_checkpoint(path: str | os.PathLike,
                    required: tuple[str, ...] = ('config', 'agent',
                                                 'obs_rms')
                    ) -> dict[str, Any]:
  """Reads a checkpoint with `weights_only=True` and checks its format.

  Raises:
    FileNotFoundError: No file at `path`.
    CheckpointError: The file is corrupt, of another format, or lacks keys.
  """
  path = pathlib.Path(path)
  if not path.is_file():
    raise FileNotFoundError(f'no PPO checkpoint at {path}')
  try:
    data = path.read_bytes()
    state = torch.load(io.BytesIO(data), weights_only=True)
  except pickle.UnpicklingError as e:
    # Never pass on torch's advice to retry with weights_only=False: the
    # file holds Python objects, and loading it would run them.
    text = str(e).partition('WeightsUnpickler error:')[2].strip()
    detail = ' '.join(text.split('\n')[0].partition(' was not an allowed')[0]
                      .split())
    raise CheckpointError(f'{path}: refused: not a PPO checkpoint of this '
                          f'project ({detail or "not loadable as weights"}); '
                          'weights-only loading ran nothing in it. Delete or '
                          'replace it.') from None
  except Exception as e:
    raise CheckpointError(f'{path}: not a readable PPO checkpoint '
                          f'({type(e).__name__}: {e}); delete or replace '
                          'it.') from e
  if not isinstance(state, dict) or state.get('format') != CHECKPOINT_FORMAT:
    found = state.get('format') if isinstance(state, dict) else type(state)
    raise CheckpointError(f'{path}: format {found!r}, expected '
                          f'{CHECKPOINT_FORMAT!r}.')
  missing = [k for k in required if k not in state]
  if missing:
    raise CheckpointError(f'{path}: checkpoint lacks {missing}.')
  try:
    state['config'] = PPOConfig.from_dict(state['config'])
  except (TypeError, ValueError) as e:
    raise CheckpointError(f'{path}: incompatible config ({e}).') from e
  return state


def checkpoint_dims(state: dict[str, Any], path) -> tuple[int, int]:
  """(obs_dim, act_dim) of a loaded checkpoint, read from its tensors."""
  try:
    return (int(np.prod(state['obs_rms']['mean'].shape)),
            int(state['agent']['actor_logstd'].shape[-1]))
  except (KeyError, AttributeError, IndexError, TypeError) as e:
    raise CheckpointError(f'{path}: cannot tell the observation and action '
                          f'sizes ({type(e).__name__}: {e}).') from e


def agent_from_state(state: dict[str, Any], path) -> Agent:
  """Builds the Agent of a loaded checkpoint; names `path` on mismatch."""
  agent = Agent(state['config'], *checkpoint_dims(state, path))
  bad = [k for k, t in state['agent'].items() if torch.is_tensor(t)
         and t.is_floating_point() and not torch.isfinite(t).all()]
  if bad:
    raise CheckpointError(f'{path}: non-finite weights in {bad[:3]} (a '
                          'diverged run?); the policy would act NaN. Use an '
                          'earlier checkpoint.')
  try:
    agent.load_state_dict(state['agent'])
  except (RuntimeError, KeyError) as e:
    raise CheckpointError(f'{path}: weights do not fit the saved config '
                          f'({e}).') from e
  return agent


# --- Policy files and the shipped policies ------------------------------------

def load_policy(path: str | os.PathLike) -> PPOPolicy:
  """The deterministic policy of a training checkpoint or exported policy.

  Raises:
    FileNotFoundError: No file at `path`.
    CheckpointError: Corrupt or incompatible file (the message names it).
  """
  state = load_checkpoint(path)
  obs_rms = RunningMeanStd((checkpoint_dims(state, path)[0],))
  try:
    obs_rms.load_state_dict(state['obs_rms'])
  except (KeyError, ValueError, AttributeError) as e:
    raise CheckpointError(f'{path}: bad observation normaliser ({e}).') from e
  if not (np.all(np.isfinite(obs_rms.mean))
          and np.all(np.isfinite(obs_rms.var))):
    raise CheckpointError(f'{path}: non-finite observation normaliser (a '
                          'diverged run?).')
  # Checkpoints before the tracking tasks hold no keys: the paper's 26.
  keys = tuple(state.get('observation_keys', snake.OBSERVATION_KEYS))
  return PPOPolicy(agent_from_state(state, path), obs_rms, state['config'],
                   keys)


def export_policy(state: dict[str, Any], out_dir: str | os.PathLike,
                  summary: dict[str, Any]) -> pathlib.Path:
  """Writes the small shippable policy: weights + normaliser + config json.

  Args:
    state: A training state (as saved by `ppo.train`).
    out_dir: Folder for `ppo_policy.pt` and `ppo_policy.json`.
    summary: Plain data for the json (training command, log summary).

  Returns:
    The path of the policy file.
  """
  out_dir = pathlib.Path(out_dir)
  config = state['config']
  config = config.to_dict() if isinstance(config, PPOConfig) else config
  path = out_dir / PRETRAINED_POLICY
  save_checkpoint(path, {'config': config, 'agent': state['agent'],
                         'obs_rms': state['obs_rms'],
                         'global_step': state.get('global_step', 0),
                         'observation_keys': list(state.get(
                             'observation_keys', snake.OBSERVATION_KEYS))})
  fileio.write_text(out_dir / PRETRAINED_CONFIG,
                    json.dumps({'config': config, **summary}, indent=2) + '\n')
  return path


def pretrained_metadata() -> dict[str, Any]:
  """The shipped policy's json: its config, command, log summary, model."""
  return tables.read_shipped_json(PRETRAINED_CONFIG)


def load_pretrained() -> PPOPolicy:
  """The policy shipped in `snake_suite/pretrained/` (deterministic).

  Raises:
    FileNotFoundError: The package was installed without the policy file.
  """
  resource = importlib.resources.files('snake_suite') / 'pretrained' / (
      PRETRAINED_POLICY)
  if not resource.is_file():
    raise FileNotFoundError(
        f'the pretrained PPO policy {resource} is missing from this '
        'installation; train one with `snake-suite train --out DIR` and '
        'load it with snake_suite.agents.ppo.load_policy(DIR/ppo_policy.pt).')
  with importlib.resources.as_file(resource) as path:
    return load_policy(path)


VARIANTS_FILE = 'ppo_variants.json'  # the shipped policies, by name.


def shipped_variants() -> dict[str, dict[str, Any]]:
  """The shipped PPO policies: name -> policy file, training, results and,
  for a policy trained with task options, its `task_kwargs`."""
  try:
    return tables.read_shipped_json(VARIANTS_FILE)
  except FileNotFoundError:
    return {}


def load_variant(name: str) -> PPOPolicy:
  """A shipped PPO variant by name (`shipped_variants()`).

  Raises:
    ValueError: Unknown name (the message lists the shipped ones).
  """
  variants = shipped_variants()
  if name not in variants:
    raise ValueError(f'no shipped PPO variant {name!r}; shipped: '
                     f'{sorted(variants)}.')
  with importlib.resources.as_file(tables.shipped(
      variants[name]['policy'])) as path:
    return load_policy(path)
