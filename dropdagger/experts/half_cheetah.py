"""The HalfCheetah experts: (64, 64) MLP policies trained by TRPO, shipped as package data.

One expert per control rate: `half_cheetah_expert.pt` for the task's default (one 0.01 s
physics step per control step) and `half_cheetah_expert_fs5.pt` for ``frame_skip=5`` (gym's
timing, which the paper's HalfCheetah figures match). Each weights file is checked against
the SHA-256 and the frame skip recorded beside it and against the network shape it
declares, so a corrupt or mismatched file fails loudly instead of acting badly.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import torch
from torch import nn

from dropdagger.experts.base import Expert

DATA_DIR = Path(__file__).resolve().parent.parent / "data"
WEIGHTS = DATA_DIR / "half_cheetah_expert.pt"


def weights_path(frame_skip: int = 1) -> Path:
    """The shipped weights for the task's `frame_skip`."""
    return WEIGHTS if frame_skip == 1 else DATA_DIR / f"half_cheetah_expert_fs{frame_skip}.pt"

FORMAT = "dropdagger-mlp-policy-v1"
OBS_SIZE, ACT_SIZE = 20, 6


class MLPPolicy(nn.Module):
    """A deterministic MLP policy: the mean action of a trained stochastic policy.

    Observations are optionally normalised (clip((obs - mean) / std, -clip, clip), as
    stable-baselines3's VecNormalize does); hidden layers use ReLU or tanh; the output is
    squashed by tanh (SAC; `mean_clip` bounds the pre-tanh mean, as under gSDE) or clipped
    to [-1, 1] (a Gaussian policy such as TRPO's, whose actions the task clips anyway).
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

    def options(self) -> dict:
        return {"mean_clip": self.mean_clip, "activation": self.activation, "squash": self.squash,
                "obs_clip": self.obs_clip}

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        x = (obs - self.obs_mean) / self.obs_std
        if self.obs_clip is not None:
            x = x.clamp(-self.obs_clip, self.obs_clip)
        mean = self.mu(self.body(x))
        if self.mean_clip is not None:
            mean = mean.clamp(-self.mean_clip, self.mean_clip)
        return torch.tanh(mean) if self.squash else mean.clamp(-1.0, 1.0)


def sha256(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def save_policy(policy: MLPPolicy, path: Path, metadata: Mapping) -> None:
    """Writes the weights and a JSON sidecar (checksum, shape, training record)."""
    path = Path(path)
    payload = {
        "format": FORMAT,
        "obs_size": policy.body[0].in_features,
        "act_size": policy.mu.out_features,
        "hidden": list(policy.hidden),
        "options": policy.options(),
        "state_dict": policy.state_dict(),
    }
    torch.save(payload, path)
    sidecar = {"sha256": sha256(path), "format": FORMAT, **metadata}
    path.with_suffix(".json").write_text(json.dumps(sidecar, indent=2) + "\n")


def load_policy(path: Path = WEIGHTS) -> tuple[MLPPolicy, dict]:
    """Loads a policy saved by `save_policy`, verifying checksum and shape."""
    path = Path(path)
    sidecar_path = path.with_suffix(".json")
    if not path.exists() or not sidecar_path.exists():
        raise FileNotFoundError(
            f"expert weights {path} or their record {sidecar_path} are missing; "
            "reinstall the package or run `dropdagger train-expert half_cheetah`"
        )
    sidecar = json.loads(sidecar_path.read_text())
    digest = sha256(path)
    if digest != sidecar.get("sha256"):
        raise ValueError(
            f"expert weights {path} are corrupt or do not match their record: sha256 {digest}, "
            f"expected {sidecar.get('sha256')}"
        )
    payload = torch.load(path, map_location="cpu", weights_only=True)
    if payload.get("format") != FORMAT:
        raise ValueError(f"expert weights {path} have format {payload.get('format')!r}, expected {FORMAT!r}")
    if (payload["obs_size"], payload["act_size"]) != (OBS_SIZE, ACT_SIZE):
        raise ValueError(
            f"expert weights {path} map {payload['obs_size']} -> {payload['act_size']}, "
            f"expected {OBS_SIZE} -> {ACT_SIZE} for half_cheetah"
        )
    policy = MLPPolicy(payload["obs_size"], payload["act_size"], payload["hidden"], **payload.get("options", {}))
    policy.load_state_dict(payload["state_dict"])
    policy.eval()
    return policy, sidecar


class HalfCheetahExpert(Expert):
    """Labels HalfCheetah states from the clean ``state`` observation."""

    domain = "half_cheetah"
    observation_shapes = {"state": (OBS_SIZE,)}
    action_shape = (ACT_SIZE,)

    def __init__(self, policy: MLPPolicy, record: Mapping | None = None) -> None:
        self.policy = policy.eval()
        self.record = dict(record or {})

    @classmethod
    def load(cls, path: Path | None = None, frame_skip: int = 1) -> "HalfCheetahExpert":
        """The shipped expert for `frame_skip` (or the weights at `path`)."""
        if path is None:
            path = weights_path(frame_skip)
            if not path.exists():
                shipped = sorted(int(p.stem.rpartition("_fs")[2]) if "_fs" in p.stem else 1
                                 for p in DATA_DIR.glob("half_cheetah_expert*.pt"))
                raise ValueError(f"no HalfCheetah expert shipped for frame_skip={frame_skip}; experts ship for "
                                 f"frame_skip in {shipped} (train one with `dropdagger train-expert half_cheetah "
                                 f"--frame-skip {frame_skip}`, or pass its weights' path)")
        policy, record = load_policy(path)
        trained = record.get("config", {}).get("frame_skip", 1)
        if trained != frame_skip:
            raise ValueError(f"expert weights {path} were trained with frame_skip={trained}, not {frame_skip}")
        return cls(policy, record)

    def _act(self, observations: Mapping[str, np.ndarray]) -> np.ndarray:
        with torch.no_grad():
            obs = torch.as_tensor(observations["state"], dtype=torch.float32)
            return self.policy(obs).double().numpy()
