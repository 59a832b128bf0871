"""What every rule is: `DecisionRule`, its hooks and the checks of its answers, and the
hyperparameter checks rules share. A rule's inputs and answer (`Query`, `Decision`, the action
spaces) are in `dropdagger.rules.decisions`."""

from __future__ import annotations

import abc
import dataclasses
import functools
from collections.abc import Callable
from typing import TYPE_CHECKING, ClassVar

import numpy as np

from dropdagger.util import checks
from dropdagger.util.plain import settings_of
from dropdagger.rules.decisions import CONTINUOUS, ActionSpace, Decision, Query

if TYPE_CHECKING:
    from dropdagger.novice.protocol import NovicePolicy


def check_number(name: str, value: object, ok: Callable[[float], bool], expected: str) -> None:
    """Refuses a hyperparameter that is not a finite number satisfying `ok`."""
    checks.real(name, value, ok, expected)


def check_tau(tau: float, name: str = "tau") -> None:
    """Refuses a distance threshold that is not a finite number >= 0."""
    check_number(name, tau, lambda v: v >= 0, "a finite number >= 0")


class DecisionRule(abc.ABC):
    """Base class. Subclasses are dataclasses whose fields are their hyperparameters."""

    id: ClassVar[str] = ""
    n_samples: ClassVar[int] = 0

    @abc.abstractmethod
    def novice_acts(self, q: Query) -> np.ndarray:
        """Boolean (B,): True where the novice acts."""

    def novice_action(self, q: Query) -> np.ndarray:
        """The action the novice takes where it acts."""
        return q.novice_action

    def expert_queried(self, q: Query, novice_acts: np.ndarray) -> np.ndarray:
        """Where the expert is asked; every rule of the paper asks it everywhere."""
        return np.ones(len(novice_acts), dtype=bool)

    def expert_acts_with(self, q: Query) -> np.ndarray:
        """The action taken where the expert acts (its label stays its own action)."""
        return q.expert_action

    def begin_episodes(self, episodes: np.ndarray) -> None:
        """Episodes `episodes` (ids in their phase) start: a rule with a mode resets theirs."""

    def after_step(self, q: Query, decision: Decision, rewards: np.ndarray, last: np.ndarray) -> None:
        """The step `q` was decided as `decision`; its rewards, and where episodes ended."""

    def fit(
        self, novice: NovicePolicy, observations: np.ndarray, expert_actions: np.ndarray, seed: int,
        space: ActionSpace = CONTINUOUS,
    ) -> None:
        """Learns from the aggregated data after the novice is trained (most rules: nothing)."""

    def holdout_share(self) -> float:
        """The share of each epoch's labelled states kept from the novice for `fit` (default 0)."""
        return 0.0

    def decide(self, q: Query) -> Decision:
        """Who acts and with what, every answer of the rule checked before it acts (a rule of
        a plugin that answers 0.5 or NaN, or raises, is refused by name)."""
        name = self._named()
        expert = np.asarray(q.expert_action)
        if len(expert) != len(q.novice_observation):
            raise ValueError(f"{name} was given {len(expert)} expert actions for {len(q.novice_observation)} states")
        checks.finite_array(f"the expert's actions given to {name}", expert, expert.shape)
        batch = (len(expert),)
        acts = checks.boolean_array(f"{name}: novice_acts", self._answer(name, self.novice_acts, q), batch)
        novice = checks.finite_array(f"{name}: novice_action", self._answer(name, self.novice_action, q), expert.shape)
        queried = checks.boolean_array(f"{name}: expert_queried", self._answer(name, self.expert_queried, q, acts), batch)
        taken = self._answer(name, self.expert_acts_with, q)
        if taken is not q.expert_action:  # a rule that drives with another action than the expert's (noise)
            expert = checks.finite_array(f"{name}: expert_acts_with", taken, expert.shape)
        action = np.where(acts.reshape(acts.shape + (1,) * (expert.ndim - 1)), novice, expert)
        return Decision(action=action, novice_acted=acts, expert_queried=queried)

    def attributes(self) -> dict:
        """The settings a rule keeps beyond its dataclass fields (a run's identity records them):
        its plain attributes, public or private, less the private ones the package's own rules it
        derives from use (their learned state and scratch, which change as they run)."""
        fields = {f.name for f in dataclasses.fields(self)}
        return settings_of(self, fields | _package_state(type(self)))

    def _named(self) -> str:
        """The rule as errors name it: its id and class."""
        return f"rule {self.id!r} ({type(self).__module__}.{type(self).__qualname__})"

    def checked_decision(self, q: Query) -> Decision:
        """`decide(q)`, checked whatever the rule overrides: a rule that overrides `decide`
        itself has its Decision checked as `decide` checks each answer, and a rule that wrote
        into the arrays it was handed is refused (the loop calls this)."""
        name = self._named()
        decision = self.decide(q) if type(self).decide is DecisionRule.decide else self._checked_own(name, q)
        written = q.written()
        if written:
            how = "{key: np.array(v) for key, v in q.expert_observation.items()}" \
                if written[0] == "expert_observation" else f"np.array(q.{written[0]})"
            raise ValueError(f"{name} wrote into q.{written[0]}: the arrays a rule is handed are the loop's "
                             f"states and labels; copy one to change it ({how})")
        return decision

    def _checked_own(self, name: str, q: Query) -> Decision:
        """The Decision of a rule's own `decide`, checked."""
        decision = self._answer(name, self.decide, q)
        if not isinstance(decision, Decision):
            raise ValueError(f"{name}: decide must return a rules.Decision, got {type(decision).__name__}")
        expert = np.asarray(q.expert_action)
        batch = (len(expert),)
        return Decision(action=checks.finite_array(f"{name}: decide's action", decision.action, expert.shape),
                        novice_acted=checks.boolean_array(f"{name}: decide's novice_acted", decision.novice_acted, batch),
                        expert_queried=checks.boolean_array(f"{name}: decide's expert_queried", decision.expert_queried,
                                                            batch))

    @staticmethod
    def _answer(name: str, method: Callable, *args: object) -> object:
        """`method(*args)`, an error it raises named after the rule."""
        try:
            return method(*args)
        except Exception as err:  # noqa: BLE001 - any fault of a rule's code, named
            raise ValueError(f"{name}: {method.__name__} raised {type(err).__name__}: {err}") from err

    def params(self) -> dict:
        """Hyperparameters, for configs and result tables."""
        return dataclasses.asdict(self)

    def state_dict(self) -> dict:
        """Learned state to checkpoint (most rules have none)."""
        return {}

    def load_state_dict(self, state: dict) -> None:
        pass


@functools.cache
def _package_state(cls: type) -> frozenset[str]:
    """The private names the package's own rules among `cls`'s bases use in their code: their
    learned state and scratch, which they set as they run."""
    names: set[str] = set()
    for base in cls.__mro__:
        if not base.__module__.startswith("dropdagger."):
            continue
        codes = [getattr(getattr(v, "__func__", v), "__code__", None) for v in vars(base).values()]
        stack = [code for code in codes if code is not None]
        while stack:
            code = stack.pop()
            names.update(name for name in code.co_names if name.startswith("_"))  # self._x = ...
            names.update(c for c in code.co_consts if isinstance(c, str) and c.startswith("_") and c.isidentifier())
            stack += [const for const in code.co_consts if hasattr(const, "co_names")]
    return frozenset(names)
