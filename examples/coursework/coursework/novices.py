"""A novice network of one's own: any torch module; its dropout layers give the MC samples."""

from __future__ import annotations

from torch import nn


def wide_net(obs_size: int, act_size: int) -> nn.Module:
    """One wide hidden layer with dropout, instead of the paper's (64, 64, 32)."""
    return nn.Sequential(nn.Linear(obs_size, 256), nn.ReLU(), nn.Dropout(0.1), nn.Linear(256, act_size))
