"""Helpers for the tutorial notebooks: the quick-mode switch, output folders, and drawings.

The notebooks in ``notebooks/`` run at the paper's size by default and at a smoke-test size
when ``DROPDAGGER_QUICK=1`` is set (the test suite sets it)::

    from dropdagger import tutorial
    tutorial.setup()                       # one torch thread, prints the mode
    EPISODES = tutorial.size(8, 50)        # 8 in quick mode, the paper's 50 otherwise

In Jupyter, matplotlib draws inline; headless scripts fall back to its Agg backend.
"""

from __future__ import annotations

import inspect
import math
import os
import tempfile
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any, TypeVar

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.axes import Axes
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Circle, Rectangle

from dropdagger import demo, plotting  # noqa: F401  (both select the Agg backend: import them first)
from dropdagger.novice import Novice
from dropdagger.rules import DropoutDAgger, distance
from tasks.dubins_room import RoomConfig

T = TypeVar("T")

EXPERT_COLOR = "tab:blue"
NOVICE_COLOR = "tab:orange"
_FALSE = ("", "0", "false", "no", "off")


# --- quick mode -----------------------------------------------------------------------------
def quick_from_env(environ: Mapping[str, str] | None = None) -> bool:
    """Whether ``DROPDAGGER_QUICK`` asks for quick mode (any value but "", 0, false, no, off)."""
    value = (os.environ if environ is None else environ).get("DROPDAGGER_QUICK", "")
    return value.strip().lower() not in _FALSE


QUICK: bool = quick_from_env()
"""Quick (smoke-test) mode, read from ``DROPDAGGER_QUICK`` at import; assign to change it."""


def size(quick_value: T, full_value: T) -> T:
    """`quick_value` in quick mode, else `full_value` (the paper's setting)."""
    return quick_value if QUICK else full_value


def setup(threads: int | None = 1) -> None:
    """Limits torch to `threads` CPU threads (the novice's small MLPs run fastest on one,
    especially on a busy machine; None leaves torch's default) and prints the mode."""
    import torch

    if threads is not None:
        torch.set_num_threads(int(threads))
    mode = "QUICK (smoke-test sizes, DROPDAGGER_QUICK is set)" if QUICK else "FULL (the paper's sizes)"
    print(f"dropdagger tutorial: {mode}; torch threads: {torch.get_num_threads()}")


def repo_root(start: str | Path | None = None) -> Path | None:
    """The source checkout above `start` (default: the working directory), if there is one."""
    here = Path(start or Path.cwd()).resolve()
    for folder in (here, *here.parents):
        if (folder / "pyproject.toml").exists() and (folder / "dropdagger").is_dir():
            return folder
    return None


def output_dir(name: str, quick: bool | None = None, root: str | Path | None = None) -> Path:
    """Where a notebook writes its runs, videos and tables.

    In quick mode a fresh temporary folder (nothing is left in the checkout, and a quick run
    never resumes an older one); otherwise ``results/notebooks/<name>`` under the checkout
    (git-ignored; a full-size run that is interrupted resumes from its checkpoints there),
    or under the working directory outside a checkout. `root` overrides the checkout.
    """
    if not name or Path(name).name != name:
        raise ValueError(f"name must be a plain folder name, got {name!r}")
    if QUICK if quick is None else quick:
        return Path(tempfile.mkdtemp(prefix=f"dropdagger-{name}-"))
    base = Path(root) if root is not None else (repo_root() or Path.cwd())
    out = base / "results" / "notebooks" / name
    out.mkdir(parents=True, exist_ok=True)
    return out


def interact(function: Callable[..., Any], **options: Sequence[Any]) -> None:
    """Sliders over `options` (name -> values) with ipywidgets; in quick mode, or without
    ipywidgets installed, one static call with `function`'s defaults (so it runs headless).
    A default that is not among a parameter's values is replaced by its first value."""
    defaults = {}
    for name, values in options.items():
        values = list(values)
        if not values:
            raise ValueError(f"option {name!r} needs at least one value")
        default = inspect.signature(function).parameters[name].default
        defaults[name] = default if default in values else values[0]
    if not QUICK:
        try:
            import ipywidgets

            sliders = {name: ipywidgets.SelectionSlider(options=list(values), value=defaults[name],
                                                        description=name, continuous_update=False)
                       for name, values in options.items()}
            ipywidgets.interact(function, **sliders)
            return
        except ImportError:
            pass
    function(**defaults)


# --- policies, frames and videos ------------------------------------------------------------
def novice_policy(novice: Novice, keys: Sequence[str]) -> Callable[[Mapping[str, np.ndarray]], np.ndarray]:
    """The novice's deterministic action on one observation dict, reading `keys` in order
    (a task's ``novice_keys``), for `dropdagger.demo.rollout` and hand-written loops."""

    def act(observation: Mapping[str, np.ndarray]) -> np.ndarray:
        flat = np.concatenate([np.ravel(observation[k]) for k in keys])[None]
        return novice.act(flat)[0]

    return act


def filmstrip(frames: Sequence[np.ndarray], titles: Sequence[str] | None = None, height: float = 2.2) -> Figure:
    """The frames side by side, with optional titles."""
    if not len(frames):
        raise ValueError("filmstrip needs at least one frame")
    aspect = frames[0].shape[1] / frames[0].shape[0]
    fig, axes = plt.subplots(1, len(frames), figsize=(height * aspect * len(frames), height + 0.3), squeeze=False)
    for i, (ax, frame) in enumerate(zip(axes[0], frames)):
        ax.imshow(frame)
        ax.axis("off")
        if titles is not None:
            ax.set_title(titles[i], fontsize=8)
    fig.tight_layout()
    return fig


def write_video(frames: Sequence[np.ndarray], path: str | Path, fps: int = 25) -> Path:
    """Writes RGB frames (H, W, 3) as an mp4 (H.264 via imageio-ffmpeg); returns the path."""
    import imageio.v2 as imageio

    if not len(frames):
        raise ValueError("write_video needs at least one frame")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    # macro_block_size=1 keeps odd frame sizes as they are instead of resizing them.
    imageio.mimwrite(path, [np.asarray(f, dtype=np.uint8) for f in frames], fps=fps, macro_block_size=1)
    return path


def show_video(path: str | Path, width: int = 480) -> Any:
    """An embedded, looping HTML5 video of `path` for a notebook (IPython.display.Video)."""
    from IPython.display import Video

    return Video(str(path), embed=True, width=width, html_attributes="controls loop autoplay muted")


# --- the Dubins room --------------------------------------------------------------------------
def draw_room(ax: Axes | None = None, config: RoomConfig | None = None, start_box: bool = True) -> Axes:
    """The room in metres: walls (black), the exit (green), and the start square (dashed)."""
    ax = ax if ax is not None else plt.subplots(figsize=(4.5, 4.5))[1]
    cfg = config or RoomConfig()
    for (x0, y0), (x1, y1) in cfg.walls:
        ax.plot([x0, x1], [y0, y1], color="0.15", lw=2.5, solid_capstyle="butt", zorder=4)
    low, high = cfg.exit_span
    ax.plot([low, high], [cfg.room_size] * 2, color="tab:green", lw=4, zorder=4, label="exit")
    if start_box:
        a, b = cfg.start_box
        ax.add_patch(Rectangle((a, a), b - a, b - a, fill=False, ls="--", lw=0.8, ec="0.6", zorder=1))
    margin = 0.06 * cfg.room_size
    ax.set_xlim(-margin, cfg.room_size + margin)
    ax.set_ylim(-margin, cfg.room_size + margin)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    return ax


def draw_lidar(ax: Axes, pose: Sequence[float], ranges: np.ndarray, color: str = "tab:red",
               label: str | None = None, rays: bool = True) -> None:
    """A lidar scan from `pose` (x, y, heading) drawn in the room: ray 0 straight ahead,
    counter-clockwise over 360 degrees, as the task casts them; dots at the ranges."""
    x, y, heading = (float(v) for v in pose)
    ranges = np.asarray(ranges, dtype=float)
    angles = heading + 2 * np.pi * np.arange(len(ranges)) / len(ranges)
    ends = np.stack([x + ranges * np.cos(angles), y + ranges * np.sin(angles)], axis=-1)
    if rays:
        segments = np.stack([np.broadcast_to([x, y], ends.shape), ends], axis=1)
        ax.add_collection(LineCollection(segments, colors=color, linewidths=0.5, alpha=0.35, zorder=2))
    ax.scatter(ends[:, 0], ends[:, 1], s=6, color=color, label=label, zorder=3)
    ax.add_patch(Circle((x, y), 1.5, color="k", zorder=5))
    ax.plot([x, x + 5 * math.cos(heading)], [y, y + 5 * math.sin(heading)], color="k", lw=2, zorder=5)


def plot_trajectories(trajectories: Sequence[Sequence[tuple[Mapping[str, np.ndarray], bool]]],
                      ax: Axes | None = None, config: RoomConfig | None = None,
                      crashed: Sequence[bool] | None = None, title: str = "") -> Axes:
    """Dubins-room episodes (`dagger.rollout(...).trajectories`) drawn in the room, each step
    coloured by who acted: the expert (blue) or the novice (orange). Starts are circles;
    episodes that crashed (`crashed`, e.g. ``Rollouts.crashed``) end in a red cross."""
    ax = draw_room(ax, config)
    for i, episode in enumerate(trajectories):
        if not len(episode):
            continue
        poses = np.array([obs["pose"] for obs, _ in episode])
        acted = np.array([novice for _, novice in episode])
        if len(poses) > 1:
            segments = np.stack([poses[:-1, :2], poses[1:, :2]], axis=1)
            colors = np.where(acted[:-1], NOVICE_COLOR, EXPERT_COLOR)
            ax.add_collection(LineCollection(segments, colors=colors, linewidths=1.6, zorder=3))
        ax.plot(*poses[0, :2], "o", ms=4, mfc="white", mec="0.2", zorder=5)
        if crashed is not None and crashed[i]:
            ax.plot(*poses[-1, :2], "x", ms=8, mew=2, color="tab:red", zorder=6)
    handles = [Line2D([], [], color=EXPERT_COLOR, lw=2, label="expert acted"),
               Line2D([], [], color=NOVICE_COLOR, lw=2, label="novice acted")]
    if crashed is not None and any(crashed):
        handles.append(Line2D([], [], marker="x", ls="", color="tab:red", mew=2, label="crash"))
    ax.legend(handles=handles, loc="lower left", fontsize=7, framealpha=0.9)
    if title:
        ax.set_title(title, fontsize=10)
    return ax


def novice_share(trajectories: Sequence[Sequence[tuple[Mapping, bool]]]) -> float:
    """Fraction of all steps of the episodes on which the novice acted."""
    acted = [novice for episode in trajectories for _, novice in episode]
    return float(np.mean(acted)) if acted else 0.0


# --- the tau-ball test ------------------------------------------------------------------------
def p_hat_curve(samples: np.ndarray, expert_action: np.ndarray, taus: Sequence[float]) -> np.ndarray:
    """p_hat for each tau: the fraction of samples (N, A) within tau of the expert action (A,).

    As a function of tau it is the empirical CDF of the samples' distances to the expert
    action; DropoutDAgger lets the novice act where it is >= p."""
    d = distance(np.asarray(samples), np.asarray(expert_action)[None])
    return (d[:, None] <= np.asarray(taus, dtype=float)[None]).mean(0)


def plot_tau_ball(ax: Axes, samples: np.ndarray, expert_action: np.ndarray, tau: float,
                  p: float | None = None, title: str = "") -> float:
    """The paper's Figure 2 in a 2-D action space: MC-dropout samples (N, 2), their mean, the
    expert's action and the ball of radius tau around it. Returns p_hat; with `p`, the title
    says who acts."""
    samples, expert_action = np.asarray(samples, dtype=float), np.asarray(expert_action, dtype=float)
    if samples.ndim != 2 or samples.shape[1] != 2 or expert_action.shape != (2,):
        raise ValueError(f"need samples (N, 2) and an expert action (2,), got {samples.shape}, {expert_action.shape}")
    p_hat = float(DropoutDAgger.p_hat(samples[:, None], expert_action[None], tau)[0])
    inside = distance(samples, expert_action[None]) <= tau
    ax.scatter(*samples[inside].T, s=9, color=NOVICE_COLOR, alpha=0.7, label="samples inside")
    ax.scatter(*samples[~inside].T, s=9, color="0.55", alpha=0.7, label="samples outside")
    ax.add_patch(Circle(expert_action, tau, fill=False, ec=EXPERT_COLOR, lw=1.5, ls="--"))
    ax.plot(*expert_action, "*", ms=14, color=EXPERT_COLOR, mec="k", label="expert action")
    ax.plot(*samples.mean(0), "P", ms=10, color="tab:red", mec="k", label="mean of samples")
    points = np.concatenate([samples, expert_action[None] + [[tau, tau], [-tau, -tau]]])
    centre = (points.max(0) + points.min(0)) / 2
    half = 0.55 * max(float((points.max(0) - points.min(0)).max()), 4 * tau, 0.2)
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.set_aspect("equal")
    ax.set_xlabel("action 1")
    ax.set_ylabel("action 2")
    verdict = ""
    if p is not None:
        verdict = f" >= p={p:g}: novice acts" if p_hat >= p else f" < p={p:g}: expert acts"
    ax.set_title(f"{title}\n" * bool(title) + f"tau={tau:g}, p_hat={p_hat:.2f}{verdict}", fontsize=9)
    return p_hat


def decision_stability(novice: Novice, observations: np.ndarray, expert_actions: np.ndarray, tau: float,
                       p: float, ns: Sequence[int], repeats: int = 10, reference_n: int = 2000) -> dict[str, np.ndarray]:
    """How much DropoutDAgger's decision depends on the draw of N samples, for each N in `ns`.

    For every state, the decision is made `repeats` times with fresh samples; returned are,
    per N: ``p_hat_std`` (std of p_hat over repeats, averaged over states), ``flip_rate``
    (the share of decisions that differ from the decision with `reference_n` samples, a
    stand-in for the exact one) and ``flip_margin`` (the |p_ref - p| below which 90% of the
    flipped decisions' states lie; 0 where none flipped). Also ``n`` and ``p_ref`` (p_hat per
    state at `reference_n`).
    """
    observations = np.asarray(observations, dtype=np.float32)
    expert_actions = np.asarray(expert_actions, dtype=float)
    p_ref = DropoutDAgger.p_hat(novice.sample(observations, reference_n), expert_actions, tau)
    reference = p_ref >= p
    stds, flips, margins = [], [], []
    for n in ns:
        samples = novice.sample(observations, int(n) * repeats)  # (n * repeats, B, A)
        samples = samples.reshape(repeats, int(n), *samples.shape[1:])
        p_hat = np.stack([DropoutDAgger.p_hat(s, expert_actions, tau) for s in samples])  # (repeats, B)
        flipped = (p_hat >= p) != reference[None]
        stds.append(p_hat.std(0).mean())
        flips.append(flipped.mean())
        gaps = np.broadcast_to(np.abs(p_ref - p), flipped.shape)[flipped]
        margins.append(float(np.quantile(gaps, 0.9)) if len(gaps) else 0.0)
    return {"n": np.asarray(ns), "p_hat_std": np.asarray(stds), "flip_rate": np.asarray(flips),
            "flip_margin": np.asarray(margins), "p_ref": p_ref}


# --- result tables ----------------------------------------------------------------------------
def summarize(rows: Sequence[Mapping], metrics: Sequence[str] = ("safety_return", "learning_return", "novice_fraction"),
              epoch: int | None = None) -> str:
    """A text table of each line's (rule setting's) metrics at one DAgger epoch (default: the
    last), the mean over seeds (+- sd with several seeds), from result rows
    (`experiments.read_table`)."""
    if not rows:
        raise ValueError("summarize needs result rows")
    per_setting = plotting.by_setting(rows)
    stats = {metric: plotting.aggregate(rows, metric, per_setting) for metric in metrics}
    labels = list(stats[metrics[0]])
    width = max(len(label) for label in labels) + 2
    head = "".join(f"{m:>24s}" for m in metrics)
    seeds = min(stats[metrics[0]][label][3] for label in labels)
    which = ("last epoch" if epoch is None else f"epoch {epoch}") + (f", mean +- sd of {seeds} seeds" if seeds > 1 else "")
    lines = [f"{'(' + which + ')':{width}s}{head}"]
    for label in labels:
        cells = []
        for metric in metrics:
            epochs, mean, std, n = stats[metric][label]
            i = len(epochs) - 1 if epoch is None else int(np.flatnonzero(epochs == epoch)[0])
            cells.append(f"{mean[i]:.3g} +- {std[i]:.2g}" if n > 1 else f"{mean[i]:.3g}")
        lines.append(f"{label:{width}s}" + "".join(f"{c:>24s}" for c in cells))
    return "\n".join(lines)


def as_rows(records: Sequence[Mapping], figure: str = "custom") -> list[dict]:
    """The records `dagger.run` returns (which carry their rule, tau, p, dropout and seed) as
    rows of a results table, for `plotting.plot_figure`, `summarize` and `plot_final`."""
    return [{"figure": figure, **record} for record in records]


def setting_means(rows: Sequence[Mapping], metric: str = "novice_fraction",
                  first_epoch: int = 1) -> dict[tuple[float, float, float], float]:
    """DropoutDAgger's `metric` per (tau, p, d), averaged over epochs >= `first_epoch` and seeds."""
    values: dict[tuple[float, float, float], list[float]] = {}
    for row in rows:
        if row["rule"] == "dropout_dagger" and float(row["epoch"]) >= first_epoch:
            key = (float(row["tau"]), float(row["p"]), float(row["dropout"]))
            values.setdefault(key, []).append(float(row[metric]))
    if not values:
        raise ValueError(f"no DropoutDAgger rows from epoch {first_epoch} on")
    return {key: float(np.mean(v)) for key, v in sorted(values.items())}


def plot_by_setting(rows: Sequence[Mapping], metric: str = "novice_fraction", ax: Axes | None = None,
                    first_epoch: int = 1) -> Axes:
    """DropoutDAgger's `metric` averaged over epochs >= `first_epoch` (and seeds), one bar per
    (tau, p) and dropout d: which settings hand the novice more control (fig6 rows)."""
    ax = ax if ax is not None else plt.subplots(figsize=(6, 3.2))[1]
    means = setting_means(rows, metric, first_epoch)
    keys = sorted({(tau, p) for tau, p, _ in means})
    dropouts = sorted({d for *_, d in means})
    width = 0.8 / len(dropouts)
    for j, d in enumerate(dropouts):
        heights = [means.get((tau, p, d), np.nan) for tau, p in keys]
        ax.bar(np.arange(len(keys)) + (j - (len(dropouts) - 1) / 2) * width, heights, width, label=f"d={d:g}",
               color=plt.get_cmap("tab10").colors[j], alpha=0.85)
    ax.set_xticks(range(len(keys)), [f"tau={t:g}\np={p:g}" for t, p in keys], fontsize=8)
    panel = "novice_fraction" if metric == "novice_fraction" else metric.split("_")[0]
    ax.set_ylabel(plotting.PANEL_TITLES.get(panel, (metric, metric))[1])
    ax.set_title(f"{metric}, mean over DAgger epochs >= {first_epoch}", fontsize=9)
    _legend_above_bars(ax)
    ax.grid(alpha=0.3, axis="y")
    return ax


def _legend_above_bars(ax: Axes) -> None:
    """A one-row legend in headroom added above the tallest bar."""
    low, high = ax.get_ylim()
    ax.set_ylim(low, high + 0.22 * (high - low))
    ax.legend(fontsize=8, loc="upper left", ncol=4, frameon=False)


def plot_final(groups: Mapping[str, Sequence[Mapping]], metric: str = "learning_return", ax: Axes | None = None) -> Axes:
    """One bar per line (rule setting) and group (e.g. clean / noisy observations): `metric` at
    each group's last DAgger epoch, mean over seeds, error bar +-1 sd over seeds."""
    ax = ax if ax is not None else plt.subplots(figsize=(7, 3.2))[1]
    per_setting = any(plotting.by_setting(rows) for rows in groups.values())
    stats = {name: plotting.aggregate(rows, metric, per_setting) for name, rows in groups.items()}
    labels: list[str] = []
    for per_line in stats.values():
        labels += [label for label in per_line if label not in labels]
    if not labels:
        raise ValueError("plot_final needs result rows")
    width = 0.8 / len(groups)
    several = any(n > 1 for per_line in stats.values() for *_, n in per_line.values())
    for j, (name, per_line) in enumerate(stats.items()):
        means = [per_line[label][1][-1] if label in per_line else np.nan for label in labels]
        stds = [per_line[label][2][-1] if label in per_line else 0.0 for label in labels]
        ax.bar(np.arange(len(labels)) + (j - (len(groups) - 1) / 2) * width, means, width,
               yerr=stds if several else None, capsize=3, label=name, color=plt.get_cmap("tab10").colors[j], alpha=0.85)
    ax.set_xticks(range(len(labels)), labels, fontsize=8, rotation=15)
    panel = "novice_fraction" if metric == "novice_fraction" else metric.split("_")[0]
    ax.set_ylabel(plotting.PANEL_TITLES.get(panel, (metric, metric))[1])
    ax.set_title(f"{metric} at the last DAgger epoch", fontsize=9)
    ax.axhline(0, color="0.3", lw=0.8)
    _legend_above_bars(ax)
    ax.grid(alpha=0.3, axis="y")
    return ax
