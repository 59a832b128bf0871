"""The HalfCheetah experts: (64, 64) MLP policies trained by TRPO, shipped as package data.

One expert per task setting (the task's `convention` and `frame_skip`), named after it in
`dropdagger/data/`:

  * `half_cheetah_expert_fs5.pt` - rllab convention, ``frame_skip=5`` (the task's default,
    gym's timing, which the paper's HalfCheetah figures match);
  * `half_cheetah_expert.pt` - rllab convention, ``frame_skip=1`` (rllab's timing);
  * `half_cheetah_expert_gym_fs5.pt` - gym convention (17-d observation), ``frame_skip=5``;
  * `half_cheetah_expert_fs5_stochastic.pt` - variant ``"stochastic"`` of the first: a
    retraining that also stores the Gaussian policy's learned log-std, so that
    ``stochastic=True`` can sample actions as the trained policy did.

Each weights file is checked against the SHA-256, frame skip and convention recorded beside
it and against the network shape it declares, so a corrupt or mismatched file fails loudly
instead of acting badly. By default an expert acts with the policy's mean; with
``stochastic=True`` it samples mean + exp(log_std) * N(0, 1), clipped to [-1, 1], from its
own generator (`reseed`).
"""

from __future__ import annotations

import hashlib
import io
import json
import re
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import torch
from torch import nn

from dropdagger.experts.base import Expert
from dropdagger.util.files import atomic_write, read_json
from dropdagger.tasks.half_cheetah import CONVENTIONS, FRAME_SKIP, OBSERVATION_SIZES

DATA_DIR = Path(__file__).resolve().parent.parent / "data"
WEIGHTS = DATA_DIR / "half_cheetah_expert.pt"
"""The rllab-convention expert for ``frame_skip=1``."""
FORMAT = "dropdagger-mlp-policy-v1"
ACT_SIZE = 6
_NAME = re.compile(r"half_cheetah_expert(?:_(?P<gym>gym))?(?:_fs(?P<fs>\d+))?(?:_(?P<variant>[a-z0-9]+))?")


def weights_path(frame_skip: int = FRAME_SKIP, convention: str = "rllab", variant: str | None = None) -> Path:
    """The shipped weights' path for a task setting (the file need not exist)."""
    if convention not in CONVENTIONS:
        raise ValueError(f"convention must be one of {list(CONVENTIONS)}, got {convention!r}")
    if variant is not None and not (isinstance(variant, str) and re.fullmatch(r"[a-z0-9]+", variant)):
        raise ValueError(f"variant must be None or a lowercase alphanumeric name such as 'stochastic', got {variant!r}")
    name = "half_cheetah_expert"
    if convention == "gym":
        name += "_gym"
    if frame_skip != 1 or convention == "gym":
        name += f"_fs{frame_skip}"
    if variant is not None:
        name += f"_{variant}"
    return DATA_DIR / f"{name}.pt"


def shipped() -> list[tuple[str, int, str | None]]:
    """(convention, frame_skip, variant) of every expert in `DATA_DIR`."""
    found = []
    for path in DATA_DIR.glob("half_cheetah_expert*.pt"):
        match = _NAME.fullmatch(path.stem)
        if match:
            found.append(("gym" if match["gym"] else "rllab", int(match["fs"] or 1), match["variant"]))
    return sorted(found, key=lambda t: (t[0], t[1], t[2] or ""))


class MLPPolicy(nn.Module):
    """A deterministic MLP policy: the mean action of a trained stochastic policy.

    Observations are optionally normalised (clip((obs - mean) / std, -clip, clip), as
    stable-baselines3's VecNormalize does); hidden layers use ReLU or tanh; the output is
    squashed by tanh (SAC; `mean_clip` bounds the pre-tanh mean, as under gSDE) or clipped
    to [-1, 1] (a Gaussian policy such as TRPO's, whose actions the task clips anyway).
    `log_std` (optional, not part of the state dict so that older files load) is the
    Gaussian's state-independent log standard deviation, for sampling experts.
    """

    def __init__(
        self,
        obs_size: int,
        act_size: int,
        hidden: Sequence[int] = (64, 64),
        mean_clip: float | None = None,
        activation: str = "relu",
        squash: bool = True,
        obs_clip: float | None = None,
    ) -> None:
        super().__init__()
        if activation not in ("relu", "tanh"):
            raise ValueError(f"activation must be 'relu' or 'tanh', got {activation!r}")
        self.mean_clip, self.activation, self.squash, self.obs_clip = mean_clip, activation, squash, obs_clip
        layers: list[nn.Module] = []
        size = obs_size
        for width in hidden:
            layers += [nn.Linear(size, width), nn.ReLU() if activation == "relu" else nn.Tanh()]
            size = width
        self.body = nn.Sequential(*layers)
        self.mu = nn.Linear(size, act_size)
        self.hidden = tuple(hidden)
        self.register_buffer("obs_mean", torch.zeros(obs_size))
        self.register_buffer("obs_std", torch.ones(obs_size))
        self.log_std: torch.Tensor | None = None

    @property
    def obs_size(self) -> int:
        return self.body[0].in_features if len(self.body) else self.mu.in_features

    def options(self) -> dict:
        return {"mean_clip": self.mean_clip, "activation": self.activation, "squash": self.squash,
                "obs_clip": self.obs_clip}

    def raw_mean(self, obs: torch.Tensor) -> torch.Tensor:
        """The Gaussian's mean, before the output's squashing or clipping."""
        x = (obs - self.obs_mean) / self.obs_std
        if self.obs_clip is not None:
            x = x.clamp(-self.obs_clip, self.obs_clip)
        mean = self.mu(self.body(x))
        if self.mean_clip is not None:
            mean = mean.clamp(-self.mean_clip, self.mean_clip)
        return mean

    def bound(self, raw: torch.Tensor) -> torch.Tensor:
        """Maps a raw (pre-squash) action into [-1, 1] as the trained policy did."""
        return torch.tanh(raw) if self.squash else raw.clamp(-1.0, 1.0)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.bound(self.raw_mean(obs))


def sha256(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def policy_payload(policy: MLPPolicy) -> dict:
    """Everything needed to rebuild `policy` (the content of a weights file)."""
    payload = {
        "format": FORMAT,
        "obs_size": policy.obs_size,
        "act_size": policy.mu.out_features,
        "hidden": list(policy.hidden),
        "options": policy.options(),
        "state_dict": policy.state_dict(),
    }
    if policy.log_std is not None:
        payload["log_std"] = policy.log_std.detach().clone()
    return payload


def policy_from_payload(payload: Mapping, source: object = "payload") -> MLPPolicy:
    """Rebuilds a policy from `policy_payload`'s dict (`source` names it in errors)."""
    if payload.get("format") != FORMAT:
        raise ValueError(f"expert weights {source} have format {payload.get('format')!r}, expected {FORMAT!r}")
    policy = MLPPolicy(payload["obs_size"], payload["act_size"], payload["hidden"], **payload.get("options", {}))
    policy.load_state_dict(payload["state_dict"])
    if payload.get("log_std") is not None:
        log_std = torch.as_tensor(payload["log_std"], dtype=torch.float32)
        if log_std.shape != (policy.mu.out_features,) or not torch.isfinite(log_std).all():
            raise ValueError(f"expert weights {source} have log_std of shape {tuple(log_std.shape)} (finite values "
                             f"expected, shape ({policy.mu.out_features},))")
        policy.log_std = log_std
    return policy.eval()


def save_policy(policy: MLPPolicy, path: Path, metadata: Mapping) -> None:
    """Writes the weights and a JSON sidecar (checksum, shape, training record), each whole
    or not at all (a crash between the two leaves a pair that `load_policy` refuses by name)."""
    path = Path(path)
    buffer = io.BytesIO()
    torch.save(policy_payload(policy), buffer)
    data = buffer.getvalue()
    atomic_write(path, data)
    sidecar = {"sha256": hashlib.sha256(data).hexdigest(), "format": FORMAT, **metadata}
    atomic_write(path.with_suffix(".json"), (json.dumps(sidecar, indent=2) + "\n").encode())


def load_payload(path: Path) -> dict:
    """The dict of tensors and plain data saved in `path` (no pickled code is ever loaded).

    Raises:
      ValueError: for a file torch cannot read that way, or one that holds no dict (a bare
        tensor), naming the file.
    """
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # noqa: BLE001 - torch raises many kinds for a bad file
        raise ValueError(f"expert weights {path} cannot be read as plain tensors and data ({type(err).__name__}; "
                         "pickled code is never loaded)") from err
    if not isinstance(payload, dict):
        raise ValueError(f"expert weights {path} hold a {type(payload).__name__}, not the weights file of an expert "
                         "(save_policy writes one)")
    return payload


def load_policy(path: Path = WEIGHTS) -> tuple[MLPPolicy, dict]:
    """Loads a policy saved by `save_policy`, verifying checksum and shape."""
    path = Path(path)
    sidecar_path = path.with_suffix(".json")
    if not path.exists() or not sidecar_path.exists():
        raise FileNotFoundError(
            f"expert weights {path} or their record {sidecar_path} are missing; "
            "reinstall the package or run `dropdagger train-expert half_cheetah`"
        )
    sidecar = read_json(sidecar_path, "the expert's record is damaged: reinstall the package or retrain the expert")
    digest = sha256(path)
    if digest != sidecar.get("sha256"):
        raise ValueError(
            f"expert weights {path} are corrupt or do not match their record: sha256 {digest}, "
            f"expected {sidecar.get('sha256')}"
        )
    payload = load_payload(path)
    if payload.get("format") != FORMAT:
        raise ValueError(f"expert weights {path} have format {payload.get('format')!r}, expected {FORMAT!r}")
    if payload["obs_size"] not in OBSERVATION_SIZES.values() or payload["act_size"] != ACT_SIZE:
        expected = " or ".join(f"{size} -> {ACT_SIZE} ({name} convention)" for name, size in OBSERVATION_SIZES.items())
        raise ValueError(
            f"expert weights {path} map {payload['obs_size']} -> {payload['act_size']}, "
            f"expected {expected} for half_cheetah"
        )
    return policy_from_payload(payload, path), sidecar


LABELS = ("mean", "sample")


class HalfCheetahExpert(Expert):
    """Labels HalfCheetah states from the clean ``state`` observation (17 or 20 numbers,
    per the weights' convention).

    Args:
      policy: the trained policy.
      record: its training record (the weights' sidecar).
      stochastic: act with samples from the Gaussian policy (needs `policy.log_std`) instead
        of its mean, as the trained policy explored: `batch` and calls return the samples.
      labels: what a stochastic expert labels states with: "mean" (its mean action) or
        "sample" (the sampled action it takes, as rllab's `get_action` returns).
    """

    domain = "half_cheetah"
    action_shape = (ACT_SIZE,)

    def __init__(self, policy: MLPPolicy, record: Mapping | None = None, stochastic: bool = False,
                 labels: str = "mean") -> None:
        if not isinstance(stochastic, bool):
            raise ValueError(f"stochastic must be True or False, got {stochastic!r}")
        if labels not in LABELS:
            raise ValueError(f"labels must be one of {list(LABELS)}, got {labels!r}")
        if stochastic and policy.log_std is None:
            raise ValueError(
                "stochastic=True needs weights with the policy's log_std, and these have none (they keep only the "
                "mean network); load variant='stochastic' or weights exported by `dropdagger train-expert` (TRPO)"
            )
        self.policy = policy.eval()
        self.record = dict(record or {})
        self.stochastic = stochastic
        self.labels = labels
        self.observation_shapes = {"state": (policy.obs_size,)}
        self._std = None if policy.log_std is None else np.exp(policy.log_std.double().numpy())
        self._rng = np.random.default_rng(0)

    @classmethod
    def load(
        cls,
        path: Path | None = None,
        frame_skip: int = FRAME_SKIP,
        convention: str = "rllab",
        variant: str | None = None,
        stochastic: bool = False,
        labels: str = "mean",
    ) -> "HalfCheetahExpert":
        """The shipped expert for the task setting `convention`, `frame_skip` (see
        `weights_path`; `variant="stochastic"` picks the retraining that stores log_std), or
        the weights at `path`, which must have been trained for that setting."""
        if convention not in CONVENTIONS:
            raise ValueError(f"convention must be one of {list(CONVENTIONS)}, got {convention!r}")
        if path is None:
            path = weights_path(frame_skip, convention, variant)
            if not path.exists():
                skips = sorted({fs for c, fs, v in shipped() if c == convention and v == variant})
                kind = f"the {convention} convention" + (f", variant {variant!r}" if variant else "")
                command = f"dropdagger train-expert half_cheetah --frame-skip {frame_skip}" + (
                    f" --convention {convention}" if convention != "rllab" else "")
                raise ValueError(f"no HalfCheetah expert shipped for {kind} at frame_skip={frame_skip}; experts ship "
                                 f"for frame_skip in {skips} (train one with `{command}`, or pass its weights' "
                                 f"path); shipped (convention, frame_skip, variant): {shipped()}")
        elif variant is not None:
            raise ValueError(f"pass either path or variant, not both (got path={str(path)!r}, variant={variant!r})")
        policy, record = load_policy(path)
        config = record.get("config", {})
        trained = (config.get("convention", "rllab"), config.get("frame_skip", 1))
        if trained[1] != frame_skip:
            raise ValueError(f"expert weights {path} were trained with frame_skip={trained[1]}, not {frame_skip}")
        if trained[0] != convention or policy.obs_size != OBSERVATION_SIZES[convention]:
            raise ValueError(f"expert weights {path} were trained for the {trained[0]} convention "
                             f"({policy.obs_size}-d observation), not the {convention} convention "
                             f"({OBSERVATION_SIZES[convention]}-d)")
        return cls(policy, record, stochastic=stochastic, labels=labels)

    @classmethod
    def for_task(cls, env: object, **options: object) -> "HalfCheetahExpert":
        """The shipped expert matching `env`, an environment on the half_cheetah physics: its
        `ImitationTask`'s declared `frame_skip` (and `convention`), or, for a task of your own,
        the frame skip its control timestep implies (rllab's convention unless it names one)."""
        from dropdagger.tasks.base import ImitationTask
        from dropdagger.tasks.half_cheetah import Physics

        task, physics = getattr(env, "task", None), getattr(env, "physics", None)
        if not isinstance(physics, Physics) or not callable(getattr(env, "control_timestep", None)):
            raise ValueError(f"expected an environment on the half_cheetah physics "
                             f"(dropdagger.tasks.half_cheetah.Physics), got {env!r}")
        if isinstance(task, ImitationTask):
            frame_skip = task.frame_skip
        else:
            frame_skip = round(env.control_timestep() / physics.timestep())
        return cls.load(frame_skip=frame_skip, convention=getattr(task, "convention", "rllab"), **options)

    def reseed(self, seed: int) -> None:
        """Seeds the sampling (stochastic=True); mean actions ignore it."""
        self._rng = np.random.default_rng(seed)

    def identity(self) -> dict:
        """Class, weights (the file's SHA-256, else a digest of the parameters) and mode."""
        weights = self.record.get("sha256") or "params:" + _digest(self.policy)
        return {"expert": type(self).__name__, "weights": weights, "stochastic": self.stochastic,
                **({"labels": self.labels} if self.stochastic else {})}

    def propose(self, observations: Mapping[str, np.ndarray],
                episodes: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(actions taken, labels): a stochastic expert acts with a sample and labels with the
        mean (or with that sample, `labels="sample"`)."""
        if not self.stochastic:
            return super().propose(observations, episodes)
        raw = self._raw_mean(self._check(observations, batched=True))
        sample = self._sample(raw)
        return sample, (sample if self.labels == "sample" else self._mean(raw))

    def _raw_mean(self, observations: Mapping[str, np.ndarray]) -> torch.Tensor:
        with torch.no_grad():
            return self.policy.raw_mean(torch.as_tensor(observations["state"], dtype=torch.float32))

    def _mean(self, raw: torch.Tensor) -> np.ndarray:
        return self.policy.bound(raw).double().numpy()

    def _sample(self, raw: torch.Tensor) -> np.ndarray:
        noise = self._std * self._rng.standard_normal(tuple(raw.shape))
        return self.policy.bound(raw.double() + torch.from_numpy(noise)).numpy()

    def act(self, observations: Mapping[str, np.ndarray]) -> np.ndarray:
        """The actions taken: the mean, or with stochastic=True a sample around it."""
        raw = self._raw_mean(observations)
        return self._sample(raw) if self.stochastic else self._mean(raw)


def _digest(policy: MLPPolicy) -> str:
    tensors = [*policy.state_dict().values()] + ([policy.log_std] if policy.log_std is not None else [])
    return hashlib.sha256(b"".join(t.detach().numpy().tobytes() for t in tensors)).hexdigest()
