"""PPO for the snake tasks: the policy and its update (`algorithm`), the
training loop (`train`), the parallel environment copies (`workers`) and
the constrained objective's pieces (`lagrangian`: PPO-Lagrangian).

    from snake_suite.agents import ppo
    policy = ppo.load_pretrained()      # policy(timestep) -> action
"""

from snake_suite.agents.ppo import lagrangian, train, workers
from snake_suite.agents.ppo.algorithm import (
    ACT_DIM,
    CHECKPOINT_FORMAT,
    OBS_DIM,
    PRETRAINED_CONFIG,
    PRETRAINED_POLICY,
    Agent,
    CheckpointError,
    PPOConfig,
    PPOPolicy,
    RunningMeanStd,
    compute_gae,
    explained_variance,
    export_policy,
    layer_init,
    load_checkpoint,
    load_policy,
    load_pretrained,
    load_variant,
    normalize_obs,
    ppo_update,
    pretrained_metadata,
    save_checkpoint,
    shipped_variants,
)

__all__ = [
    'ACT_DIM', 'CHECKPOINT_FORMAT', 'OBS_DIM', 'PRETRAINED_CONFIG',
    'PRETRAINED_POLICY', 'Agent', 'CheckpointError', 'PPOConfig',
    'PPOPolicy', 'RunningMeanStd', 'compute_gae', 'explained_variance',
    'export_policy', 'lagrangian', 'layer_init', 'load_checkpoint',
    'load_policy', 'load_pretrained', 'load_variant', 'normalize_obs',
    'ppo_update', 'pretrained_metadata', 'save_checkpoint',
    'shipped_variants', 'train', 'workers']
