"""Decision rules: at each step, for a batch of states, who acts - the expert or the novice.

A rule sees a `Query` (the expert's and the novice's proposals, and MC-dropout samples if
it asked for them) and answers with a boolean per state: does the novice act? Writing a
new rule takes a few lines::

    @dataclasses.dataclass
    class CloseEnough(DecisionRule):
        id: ClassVar[str] = "close_enough"
        tau: float = 0.5

        def novice_acts(self, q: Query) -> np.ndarray:
            return distance(q.novice_action, q.expert_action) <= self.tau

    register(CloseEnough)

Rules that read the novice's MC-dropout samples derive from `SamplingRule` (its field `n` is
the sample count); rules that act with something other than the novice's deterministic action
override `novice_action`; rules that learn (SafeDAgger's classifier) override `fit`, called
after each novice training, and say which share of the data they keep for it
(`holdout_share`). Which steps' labels enter the data is `expert_queried`. Rules that carry a
mode between steps (who drives now, per episode: `dropdagger.rules.gates`) reset it in
`begin_episodes`; rules that learn from every step (its action and reward) read `after_step`;
`expert_acts_with` is the action the expert drives with (default its own).

  decisions  the action spaces, a rule's `Query` and its `Decision`
  base       DecisionRule: the hooks, and the checks of every answer
  paper      the paper's rules, EnsembleDAgger and SafeDAgger
  gates      gates with a mode per episode: HG-DAgger, LazyDAgger, ThriftyDAgger
  learned    the small torch networks rules fit (loaded only when one fits or predicts)
"""

from __future__ import annotations

import dataclasses

from dropdagger.tasks import plugins
from dropdagger.rules.base import DecisionRule, check_number, check_tau
from dropdagger.rules.decisions import (CONTINUOUS, ActionSpace, ContinuousActions, Decision, DiscreteActions, Query,
                                        distance)
from dropdagger.rules.gates import HGDAgger, LazyDAgger, ModeRule, ThriftyDAgger
from dropdagger.rules.paper import (ACTS_WITH, BehaviorCloning, DropoutDAgger, EnsembleDAgger, ExpertLabelsOnly,
                                    SafeDAgger, SafeDAggerStar, SamplingRule, VanillaDAgger)


def _checked_rule(cls: object, name: str) -> type[DecisionRule]:
    """`cls` if it is a DecisionRule dataclass with an id, else ValueError naming it."""
    if not (isinstance(cls, type) and issubclass(cls, DecisionRule) and dataclasses.is_dataclass(cls)):
        raise ValueError(f"{name} is not a DecisionRule dataclass (got {cls!r})")
    if not cls.id:
        raise ValueError(f"{cls.__name__} needs a non-empty class attribute `id`")
    return cls


RULES: plugins.Registry[type[DecisionRule]] = plugins.Registry("rule", "dropdagger.rules", _checked_rule, DecisionRule,
                                                               form="module:Class")
"""Rule classes by id: the package's, those `register`ed here, installed packages' on first use."""


def register(cls: type[DecisionRule]) -> type[DecisionRule]:
    """Adds a rule class to `RULES` under its `id` (usable in configs and on the command line
    of this process; for worker processes, name it as "module:Class" or by an entry point)."""
    if not (isinstance(cls, type) and issubclass(cls, DecisionRule)):
        raise ValueError(f"a rule must be a DecisionRule subclass, got {cls!r}")
    return RULES.add(cls.id, cls)


for _cls in (BehaviorCloning, ExpertLabelsOnly, VanillaDAgger, SafeDAggerStar, DropoutDAgger, EnsembleDAgger, SafeDAgger,
             HGDAgger, LazyDAgger, ThriftyDAgger):
    RULES.add(_cls.id, _cls, builtin=True)


def available() -> list[str]:
    """Every rule id: the package's, those registered here, and installed packages' (entry
    points of the group ``dropdagger.rules``)."""
    return RULES.names()


def rule_class(rule_id: str) -> type[DecisionRule]:
    """The class of a rule id, of an installed package's rule, or of "module:Class".

    Raises:
      ValueError: for an unknown id, naming the valid ones, or an object that is not a rule.
    """
    return RULES.lookup(rule_id)


def make_rule(rule_id: str, **params: object) -> DecisionRule:
    """Builds a rule from its id (or "module:Class") and hyperparameters (unknown names are refused)."""
    cls = rule_class(rule_id)
    fields = {f.name for f in dataclasses.fields(cls) if not f.name.startswith("_")}
    unknown = sorted(set(params) - fields)
    if unknown:
        raise ValueError(f"rule {rule_id!r} has no hyperparameters {unknown}; valid: {sorted(fields)}")
    return cls(**params)


__all__ = ["ACTS_WITH", "CONTINUOUS", "RULES", "ActionSpace", "BehaviorCloning", "ContinuousActions", "Decision",
           "DecisionRule", "DiscreteActions", "DropoutDAgger", "EnsembleDAgger", "ExpertLabelsOnly", "HGDAgger",
           "LazyDAgger", "ModeRule", "Query", "SafeDAgger", "SafeDAggerStar", "SamplingRule", "ThriftyDAgger",
           "VanillaDAgger", "available", "check_number", "check_tau", "distance", "make_rule", "register",
           "rule_class"]
