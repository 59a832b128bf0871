"""Novices: dropout MLPs and ensembles, and their batched training.

  config    NoviceConfig, the paper's network and optimiser settings
  mlp       stacked MLPs as flat parameter rows (one batched forward for many models)
  model     Novice: act, sample (MC dropout), predict, fit, save / load
  training  fit_many: many novices in one call, on the native kernel or torch
  streams   the counter-based random numbers training uses
  native    the CPU training kernel (kernel.cpp), compiled and cached on first use
  gradients, concrete   the torch trainer's gradients; Concrete Dropout
"""

from dropdagger.novice.config import LOSSES, NoviceConfig, optimiser_key
from dropdagger.novice.gradients import loss_gradient
from dropdagger.novice.model import Novice
from dropdagger.novice.training import fit_many, trainer_for

__all__ = ["LOSSES", "Novice", "NoviceConfig", "fit_many", "loss_gradient", "optimiser_key", "trainer_for"]
