"""Controllers and searches: PPO, the gait equation and its baselines."""

from snake_suite.agents.gait import GaitEquation

__all__ = ['GaitEquation']
