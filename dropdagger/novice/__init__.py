"""Novices: dropout MLPs and ensembles, and their batched training.

  config    NoviceConfig, the paper's network and optimiser settings
  mlp       stacked MLPs as flat parameter rows (one batched forward for many models)
  model     Novice: act, sample (MC dropout), predict, fit, save / load
  training  fit_many: many novices in one call, on the native kernel or torch
  streams   the counter-based random numbers training uses
  native    the CPU training kernel (kernel.cpp), compiled and cached on first use
  gradients, concrete   the torch trainer's gradients; Concrete Dropout
  custom    a torch module of your own as the novice
  protocol  NovicePolicy, the interface both kinds implement

The settings and the interface load without torch (so do the rules and the results tables
that read them); the classes and functions that train import it where they are first named.
"""

from __future__ import annotations

import importlib

from dropdagger.novice.config import LOSSES, NoviceConfig, optimiser_key
from dropdagger.novice.protocol import NovicePolicy

_TORCH_NAMES = {"ModuleNovice": "custom", "loss_gradient": "gradients", "Novice": "model", "fit_many": "training",
                "trainer_for": "training"}
"""The names here that live in a module importing torch, and that module."""


def __getattr__(name: str) -> object:
    if name in _TORCH_NAMES:
        return getattr(importlib.import_module(f"dropdagger.novice.{_TORCH_NAMES[name]}"), name)
    raise AttributeError(f"module 'dropdagger.novice' has no attribute {name!r}")


def make_novice(obs_size: int, act_size: int, config: NoviceConfig = NoviceConfig(), seed: int = 0) -> NovicePolicy:
    """The novice `config` describes: the batched MLP (`Novice`), or a module of your own."""
    from dropdagger.novice.custom import ModuleNovice
    from dropdagger.novice.model import Novice

    cls = ModuleNovice if config.module is not None else Novice
    return cls(obs_size, act_size, config, seed=seed)


def novice_from_state(state: dict) -> NovicePolicy:
    """A novice restored from its `state_dict()` (either kind)."""
    from dropdagger.novice.custom import ModuleNovice
    from dropdagger.novice.model import Novice

    config = NoviceConfig.from_dict(state["config"])
    if config.module is None:
        return Novice.from_state_dict(state)
    novice = ModuleNovice(state["obs_size"], state["act_size"], config)
    novice.load_state_dict(state)
    return novice


__all__ = ["LOSSES", "ModuleNovice", "Novice", "NoviceConfig", "NovicePolicy", "fit_many", "loss_gradient", "make_novice",
           "novice_from_state", "optimiser_key", "trainer_for"]
