"""The paper's rules (BehaviorCloning, ExpertLabelsOnly, VanillaDAgger, SafeDAgger*,
DropoutDAgger) and the two it is compared with beyond them (EnsembleDAgger, SafeDAgger)."""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING, ClassVar

import numpy as np

from dropdagger.util import checks
from dropdagger.novice.config import MAX_SAMPLES
from dropdagger.rules.base import DecisionRule, check_number, check_tau
from dropdagger.rules.decisions import CONTINUOUS, ActionSpace, DiscreteActions, Query

if TYPE_CHECKING:
    from dropdagger.novice.protocol import NovicePolicy
    from dropdagger.rules.learned import DeviationClassifier


@dataclasses.dataclass
class BehaviorCloning(DecisionRule):
    """The expert always acts; the novice learns from expert trajectories only."""

    id: ClassVar[str] = "behavior_cloning"

    def novice_acts(self, q: Query) -> np.ndarray:
        return np.zeros(len(q.expert_action), dtype=bool)


@dataclasses.dataclass
class ExpertLabelsOnly(DecisionRule):
    """The novice always acts; the expert only labels."""

    id: ClassVar[str] = "expert_labels_only"

    def novice_acts(self, q: Query) -> np.ndarray:
        return np.ones(len(q.expert_action), dtype=bool)


@dataclasses.dataclass
class VanillaDAgger(DecisionRule):
    """The expert acts with probability beta_i = beta_0 * lambda^i (Ross et al.)."""

    id: ClassVar[str] = "vanilla_dagger"
    beta_0: float = 1.0
    decay: float = 0.63
    """lambda in the paper."""

    def __post_init__(self) -> None:
        check_number("beta_0", self.beta_0, lambda v: 0.0 <= v <= 1.0, "in [0, 1]")
        check_number("lambda (decay)", self.decay, lambda v: 0.0 < v <= 1.0, "in (0, 1]")

    def beta(self, epoch: int) -> float:
        return self.beta_0 * self.decay**epoch

    def novice_acts(self, q: Query) -> np.ndarray:
        return q.rng.uniform(size=len(q.expert_action)) > self.beta(q.epoch)


@dataclasses.dataclass
class SafeDAggerStar(DecisionRule):
    """The novice acts iff its action is within tau (L2) of the expert's."""

    id: ClassVar[str] = "safe_dagger_star"
    tau: float = 0.6

    def __post_init__(self) -> None:
        check_tau(self.tau)

    def novice_acts(self, q: Query) -> np.ndarray:
        return q.space.distance(q.novice_action, q.expert_action) <= self.tau


ACTS_WITH = ("mean", "deterministic")


@dataclasses.dataclass
class SamplingRule(DecisionRule):
    """Base of the rules that read `n` MC-dropout samples of the novice's action per state.

    Where the novice acts, it acts with the samples' summary (their mean; for discrete
    actions the majority), as the paper's DropoutDAgger does, or with `acts_with =
    "deterministic"` its deterministic action (dropout off).
    """

    n: int = dataclasses.field(default=50, kw_only=True)
    """N, the number of MC-dropout samples per state."""
    acts_with: str = dataclasses.field(default="mean", kw_only=True)
    """"mean" of the samples (the paper's text) or "deterministic" (dropout off)."""

    def __post_init__(self) -> None:
        checks.integer("n (N)", self.n, self.min_samples, MAX_SAMPLES)
        if self.acts_with not in ACTS_WITH:
            raise ValueError(f"acts_with must be one of {list(ACTS_WITH)}, got {self.acts_with!r}")

    min_samples: ClassVar[int] = 1

    @property
    def n_samples(self) -> int:  # type: ignore[override]
        return self.n

    def novice_action(self, q: Query) -> np.ndarray:
        return q.space.center(q.samples) if self.acts_with == "mean" else q.novice_action

    def confidence(self, q: Query) -> np.ndarray | None:
        """Per state, the statistic the rule compares with `threshold` (displays show it
        beside the threshold); None for a rule without one."""
        return None

    @property
    def threshold(self) -> float | None:
        """The value `confidence` must reach for the novice to act; None without one."""
        return None

    def threshold_at(self, epoch: int) -> float | None:
        """The threshold at DAgger epoch `epoch` (displays show it): `threshold`, unless a rule
        with a schedule says otherwise."""
        return self.threshold


@dataclasses.dataclass
class DropoutDAgger(SamplingRule):
    """The novice's mean action acts iff a fraction >= p of its N MC-dropout samples lies
    within tau of the expert's action (the paper's rule)."""

    id: ClassVar[str] = "dropout_dagger"
    tau: float = 0.3
    p: float = 0.6
    # The ball's norm on continuous actions: "l2" (the paper's ||.||) or "max" (tau per dimension).
    norm: str = "l2"

    def __post_init__(self) -> None:
        super().__post_init__()
        check_tau(self.tau)
        check_number("p", self.p, lambda v: 0.0 <= v <= 1.0, "in [0, 1]")
        if self.norm not in ("l2", "max"):
            raise ValueError(f"norm must be 'l2' or 'max', got {self.norm!r}")

    @staticmethod
    def p_hat(samples: np.ndarray, expert_action: np.ndarray, tau: float, space: ActionSpace = CONTINUOUS) -> np.ndarray:
        """Fraction of samples (N, B, ...) inside the tau-ball around the expert action (B, ...)."""
        return (space.distance(samples, np.asarray(expert_action)[None]) <= tau).mean(0)

    def confidence(self, q: Query) -> np.ndarray:
        """p_hat: the fraction of the samples inside this rule's ball (its norm) per state."""
        if self.norm == "max" and not isinstance(q.space, DiscreteActions):
            return (np.abs(q.samples - np.asarray(q.expert_action)[None]).max(-1) <= self.tau).mean(0)
        return self.p_hat(q.samples, q.expert_action, self.tau, q.space)

    @property
    def threshold(self) -> float:
        return float(self.p)

    def novice_acts(self, q: Query) -> np.ndarray:
        return self.confidence(q) >= self.p


@dataclasses.dataclass
class EnsembleDAgger(SamplingRule):
    """The novice's mean action acts iff it is within tau of the expert's and the novice's
    predictive spread (L2 norm of the per-dimension std of its samples) is <= chi
    (Menda, Driggs-Campbell and Kochenderfer, 2019)."""

    id: ClassVar[str] = "ensemble_dagger"
    min_samples: ClassVar[int] = 2
    tau: float = 0.3
    chi: float = 0.1

    def __post_init__(self) -> None:
        super().__post_init__()
        check_tau(self.tau)
        check_tau(self.chi, "chi")

    def novice_acts(self, q: Query) -> np.ndarray:
        center = q.space.center(q.samples)
        return (q.space.distance(center, q.expert_action) <= self.tau) & (q.space.spread(q.samples) <= self.chi)


@dataclasses.dataclass
class SafeDAgger(DecisionRule):
    """Zhang and Cho (2016): a learned classifier predicts from the novice's observation
    whether the novice would deviate from the expert by more than tau; where it predicts
    "safe" the novice acts and the expert is not queried (no label is kept), elsewhere the
    expert acts and labels. Before the first fit every state is deemed unsafe.

    The classifier (an MLP, hidden (64, 64), cross-entropy) is fit after each novice
    training on a held-out share of the data (`holdout`), as in the original, with targets
    1{|novice(o) - expert(o)| > tau}; the novice trains on the rest.
    """

    id: ClassVar[str] = "safe_dagger"
    tau: float = 0.6
    threshold: float = 0.5
    """Deemed safe where the predicted probability of deviating is below this."""
    holdout: float = 0.3
    epochs: int = 50

    def __post_init__(self) -> None:
        check_tau(self.tau)
        check_number("threshold", self.threshold, lambda v: 0.0 <= v <= 1.0, "in [0, 1]")
        check_number("holdout", self.holdout, lambda v: 0.0 < v < 1.0, "in (0, 1)")
        checks.integer("epochs", self.epochs, 1, 100_000)
        self._classifier: DeviationClassifier | None = None

    def holdout_share(self) -> float:
        return self.holdout

    def safe_probability(self, observations: np.ndarray) -> np.ndarray:
        """Predicted probability that the novice stays within tau, (B,)."""
        if self._classifier is None:
            return np.zeros(len(observations))
        return self._classifier.safe_probability(observations)

    def novice_acts(self, q: Query) -> np.ndarray:
        return self.safe_probability(q.novice_observation) > 1.0 - self.threshold

    def expert_queried(self, q: Query, novice_acts: np.ndarray) -> np.ndarray:
        return ~novice_acts

    def fit(
        self, novice: NovicePolicy, observations: np.ndarray, expert_actions: np.ndarray, seed: int,
        space: ActionSpace = CONTINUOUS,
    ) -> None:
        from dropdagger.rules.learned import DeviationClassifier

        labels = np.asarray(expert_actions).reshape(len(observations), -1)
        deviates = space.distance(novice.act(observations), labels[:, 0] if novice.discrete else labels) > self.tau
        self._classifier = DeviationClassifier.fit(observations, deviates, seed, self.epochs)

    def state_dict(self) -> dict:
        return {} if self._classifier is None else self._classifier.state_dict()

    def load_state_dict(self, state: dict) -> None:
        from dropdagger.rules.learned import DeviationClassifier

        self._classifier = DeviationClassifier.from_state(state) if state else None
