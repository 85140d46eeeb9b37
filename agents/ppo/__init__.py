"""PPO for the snake tasks: the configuration (`config`), the networks,
normalisers, advantages and update (`algorithm`), checkpoints and the
shipped policies (`checkpoints`), the training loop (`train`), the parallel
environment copies (`workers`, `ray_rollouts`) and the constrained
objective's pieces (`lagrangian`: PPO-Lagrangian).

    from snake_suite.agents import ppo
    policy = ppo.load_pretrained()      # policy(timestep) -> action
"""

from snake_suite.agents.ppo import lagrangian, train, workers
from snake_suite.agents.ppo.algorithm import (
    ACT_DIM,
    OBS_DIM,
    Agent,
    PPOPolicy,
    RunningMeanStd,
    compute_gae,
    explained_variance,
    layer_init,
    normalize_obs,
    ppo_update,
)
from snake_suite.agents.ppo.checkpoints import (
    CHECKPOINT_FORMAT,
    PRETRAINED_CONFIG,
    PRETRAINED_POLICY,
    CheckpointError,
    export_policy,
    load_checkpoint,
    load_policy,
    load_pretrained,
    load_variant,
    pretrained_metadata,
    save_checkpoint,
    shipped_variants,
)
from snake_suite.agents.ppo.config import PPOConfig

__all__ = [
    'ACT_DIM', 'CHECKPOINT_FORMAT', 'OBS_DIM', 'PRETRAINED_CONFIG',
    'PRETRAINED_POLICY', 'Agent', 'CheckpointError', 'PPOConfig',
    'PPOPolicy', 'RunningMeanStd', 'compute_gae', 'explained_variance',
    'export_policy', 'lagrangian', 'layer_init', 'load_checkpoint',
    'load_policy', 'load_pretrained', 'load_variant', 'normalize_obs',
    'ppo_update', 'pretrained_metadata', 'save_checkpoint',
    'shipped_variants', 'train', 'workers']
