"""The novice's settings: the paper's network and optimiser, and the options beyond it."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping

from dropdagger.util import checks

LOSSES = ("mse", "cross_entropy")
DEVICES = ("cpu", "cuda")
MAX_SAMPLES = 10_000
"""The most MC-dropout samples one call draws (a bound on memory: samples x states x actions)."""
MAX_MEMBERS = 1000
"""The largest ensemble (a bound on memory: members x parameters)."""
MAX_WEIGHTS = 100_000_000
"""A novice's weights between hidden layers, all members: far above any novice trained here, and
below what a 24 GiB machine can allocate with its Adam moments and gradients."""
ADAM_EPS = 1e-8
"""Adam's epsilon (torch.optim.Adam's default), in both trainers."""
INPUT_DROPOUT_MIN_SIZE = 17
"""The fewest observation numbers the default (`dropout_inputs=None`) drops: the paper's
smallest observation (HalfCheetah's 17 in the gym convention; 20 in rllab's, 100 lidar rays and
more in the room) keeps the paper's input dropout, while a handful of state variables, each
needed (gymnasium's Pendulum-v1: cos, sin and speed), is seen whole."""


@dataclasses.dataclass(frozen=True)
class NoviceConfig:
    """The paper's novice and optimiser (docs: Specification, "The novice"), and options beyond it."""

    hidden: tuple[int, ...] = (64, 64, 32)
    """The hidden layers' widths (the paper's 64, 64, 32)."""
    dropout: float = 0.05
    """Dropout probability d at every weight layer, in [0, 1) (ignored when `concrete`)."""
    dropout_inputs: bool | None = None
    """Dropout on the observations too (Gal and Ghahramani's MC dropout: the input of every
    weight layer); False: on the hidden layers' inputs only, the observations always whole;
    None: True where the observation has at least `INPUT_DROPOUT_MIN_SIZE` numbers, else False
    (decided by `for_observations` when the novice is built)."""
    output_bound: float | None = None
    """If set, the output layer is `output_bound * tanh(z)`: actions bounded to
    [-output_bound, output_bound] by the network, not by the environment's clipping (None:
    the paper's linear output; continuous actions only)."""
    ensemble_size: int = 1
    """K members; K = 1 is the paper's single dropout network."""
    bootstrap: bool = True
    """With K > 1, each member trains on its own bootstrap resample (else its own shuffle)."""
    learning_rate: float = 1e-3
    """Adam's step size."""
    betas: tuple[float, float] = (0.9, 0.999)
    """Adam's decay rates of its first and second moments."""
    weight_decay: float = 1e-5
    """L2 weight added to the gradient, as torch.optim.Adam's weight_decay (not with `concrete`,
    whose weight regulariser replaces it)."""
    train_epochs: int = 100
    """Passes over the data per training (the paper's "100 epochs"), unless `train_steps` is set."""
    train_steps: int | None = None
    """If set, a fixed number of minibatch updates per training instead of `train_epochs` passes
    (the other reading of "trained for 100 epochs"): the passes continue until this many steps."""
    batch_size: int = 32
    """States per minibatch update."""
    warm_start: bool = False
    """Continue from the previous DAgger epoch's weights instead of re-initialising."""
    loss: str = "mse"
    """"mse" for continuous actions; "cross_entropy" for discrete ones (act_size logits)."""
    concrete: bool = False
    """Learn each layer's dropout rate by Concrete Dropout instead of fixing it to `dropout`."""
    concrete_init: float = 0.1
    """Initial learned rate, in (0, 1)."""
    concrete_temperature: float = 0.1
    """Temperature of the relaxed Bernoulli masks."""
    concrete_length_scale: float = 0.1
    """Prior length scale l: the weight regulariser is l^2 / N * |W|^2 / (1 - p)."""
    concrete_precision: float = 1.0
    """Model precision tau: the rate regulariser is 2 / (tau N) * fan_in * -H(p)."""
    device: str = "cpu"
    """Where training runs: "cpu" (the native kernel, or torch without a C++ compiler) or "cuda"."""
    module: str | None = None
    """A torch module of your own as the novice: "package.module:function", called as
    ``function(obs_size, act_size)`` (its dropout layers give the MC samples); None: the MLP."""

    def __post_init__(self) -> None:
        checks.real("dropout", self.dropout, lambda v: 0.0 <= v < 1.0, "a number in [0, 1)")
        checks.integer("ensemble_size", self.ensemble_size, 1, MAX_MEMBERS)
        for name in ("train_epochs", "batch_size"):
            checks.integer(name, getattr(self, name), 1, 1_000_000)
        if self.train_steps is not None:
            checks.integer("train_steps", self.train_steps, 1)
        hidden = tuple(self.hidden) if isinstance(self.hidden, (tuple, list)) else None
        if not hidden or not all(checks.is_integer(h) and 1 <= h <= 65536 for h in hidden):
            raise ValueError(f"hidden must be a non-empty list of integer widths in [1, 65536], got {self.hidden!r}")
        object.__setattr__(self, "hidden", tuple(int(h) for h in hidden))
        weights = self.ensemble_size * sum(a * b for a, b in zip(self.hidden, self.hidden[1:]))
        if weights > MAX_WEIGHTS:
            raise ValueError(f"hidden {list(self.hidden)} with ensemble_size {self.ensemble_size} has {weights:,} weights "
                             f"between hidden layers, more than the {MAX_WEIGHTS:,} a novice may have; use narrower layers")
        checks.real("learning_rate", self.learning_rate, lambda v: v > 0, "a finite number > 0")
        betas = tuple(self.betas) if isinstance(self.betas, (tuple, list)) else ()
        if len(betas) != 2 or not all(checks.is_real(b) and 0.0 <= b < 1.0 for b in betas):
            raise ValueError(f"betas must be two numbers in [0, 1), got {self.betas!r}")
        object.__setattr__(self, "betas", tuple(float(b) for b in betas))
        checks.real("weight_decay", self.weight_decay, lambda v: v >= 0, "a finite number >= 0")
        for name in ("bootstrap", "warm_start", "concrete"):
            checks.boolean(name, getattr(self, name))
        if self.dropout_inputs is not None:
            checks.boolean("dropout_inputs", self.dropout_inputs)
        if self.loss not in LOSSES:
            raise ValueError(f"loss must be one of {list(LOSSES)}, got {self.loss!r}")
        checks.real("concrete_init", self.concrete_init, lambda v: 0.0 < v < 1.0, "a number in (0, 1)")
        for name in ("concrete_temperature", "concrete_length_scale", "concrete_precision"):
            checks.real(name, getattr(self, name), lambda v: v > 0, "a finite number > 0")
        if self.dropout_inputs is False and self.concrete:
            raise ValueError("dropout_inputs=False fixes the input layer's rate at 0; concrete learns every layer's")
        if self.output_bound is not None:
            bound = checks.real("output_bound", self.output_bound, lambda v: v > 0, "a finite number > 0 or None")
            object.__setattr__(self, "output_bound", bound)
            if self.loss != "mse":
                raise ValueError(f"output_bound bounds continuous actions; loss {self.loss!r} gives logits")
        if self.module is not None and not (isinstance(self.module, str) and self.module):
            raise ValueError(f"module must be 'package.module:function', a registered name or None, got {self.module!r}")
        if self.device not in DEVICES:
            raise ValueError(f"device must be one of {list(DEVICES)}, got {self.device!r}")

    def for_observations(self, obs_size: int) -> NoviceConfig:
        """This config with `dropout_inputs` decided for observations of `obs_size` numbers: as
        set, or by default True from `INPUT_DROPOUT_MIN_SIZE` numbers on (and with `concrete`,
        which learns every layer's rate), False below. Dropout on a few state variables that
        are each needed (no other number carries what a dropped one did) biases the
        regression toward actions that ignore them."""
        if self.dropout_inputs is not None:
            return self
        checks.integer("obs_size", obs_size, 1)
        return dataclasses.replace(self, dropout_inputs=self.concrete or obs_size >= INPUT_DROPOUT_MIN_SIZE)

    def for_task(self, obs_size: int, discrete: bool) -> NoviceConfig:
        """This config as a task decides it (`for_observations`), with the loss its actions
        take: cross-entropy of logits for discrete actions, else as set.

        Raises:
          ValueError: for `loss="cross_entropy"` on continuous actions.
        """
        config = self.for_observations(obs_size)
        if discrete:
            return config if config.loss == "cross_entropy" else dataclasses.replace(config, loss="cross_entropy")
        if config.loss == "cross_entropy":
            raise ValueError("loss='cross_entropy' needs a task with discrete actions; this one's are continuous")
        return config

    def layer_rates(self, layers: int) -> tuple[float, ...]:
        """The fixed dropout probability of each weight layer's input (the first: the observations).

        Raises:
          ValueError: while `dropout_inputs` is undecided (None): see `for_observations`.
        """
        if self.dropout_inputs is None:
            raise ValueError("dropout_inputs=None is decided by the observation's size: call for_observations(obs_size)")
        return tuple(0.0 if layer == 0 and not self.dropout_inputs else self.dropout for layer in range(layers))

    @property
    def rate_label(self) -> float | str:
        """The dropout rate for tables: d, or "concrete" where it is learned."""
        return "concrete" if self.concrete else self.dropout

    @classmethod
    def from_dict(cls, data: Mapping) -> NoviceConfig:
        """Returns the config of `dataclasses.asdict` output (JSON turns tuples into lists).

        Raises:
          ValueError: for a setting that is not a field, or a bad value.
        """
        return cls(**known_settings(cls, data, "novice"))


def known_settings(cls: type, data: object, what: str) -> dict:
    """`data` as a dict of settings of the dataclass `cls`, or ValueError naming a value that is
    no table or the settings that are no field of it (`what`: whose settings, for the message)."""
    if not isinstance(data, Mapping):
        raise ValueError(f"a {what} config must be a table of settings, got {data!r}")
    valid = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - valid)
    if unknown:
        raise ValueError(f"unknown {what} settings {unknown}; valid: {sorted(valid)}")
    return dict(data)


def optimiser_key(cfg: NoviceConfig) -> tuple:
    """The settings novices must share to train in one batched call (`fit_many`)."""
    return (cfg.hidden, cfg.learning_rate, cfg.betas, cfg.weight_decay, cfg.train_epochs, cfg.train_steps,
            cfg.batch_size, cfg.loss, cfg.concrete, cfg.concrete_temperature, cfg.concrete_length_scale,
            cfg.concrete_precision, cfg.device, cfg.module, cfg.output_bound)
