"""Support for the tutorial notebooks: the quick-mode switch, output folders, widgets, videos,
and small analyses of result tables. It ships with the package, so a notebook downloaded from
the documentation site runs against a plain ``pip install 'dropdagger[notebooks]'``.

The notebooks run at the paper's size by default and at a smoke-test size when
``DROPDAGGER_QUICK=1`` is set (the test suite sets it)::

    from dropdagger.teaching import tutorial
    tutorial.setup()                       # one torch thread, prints the mode
    EPISODES = tutorial.size(8, 50)        # 8 in quick mode, the paper's 50 otherwise
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # headless rendering, whatever the notebook imports first

import dataclasses  # noqa: E402
import inspect  # noqa: E402
import threading  # noqa: E402
import tempfile  # noqa: E402
from collections.abc import Callable, Mapping, Sequence  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any, TypeVar  # noqa: E402

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.axes import Axes  # noqa: E402

from dropdagger.results import plotting  # noqa: E402
from dropdagger.results.drawing import (EXPERT_COLOR, NOVICE_COLOR, draw_lidar, draw_room, filmstrip,  # noqa: E402,F401
                                novice_share, p_hat_curve, plot_tau_ball, plot_trajectories, write_video)
from dropdagger.teaching.checkers import check_exercise_1, check_exercise_2, check_exercise_3  # noqa: E402,F401
from dropdagger.novice import Novice  # noqa: E402
from dropdagger.rules import DropoutDAgger  # noqa: E402

T = TypeVar("T")
_FALSE = ("", "0", "false", "no", "off")
_SOURCE = Path(__file__).resolve().parents[2]
CHECKOUT: Path | None = _SOURCE if (_SOURCE / "notebooks").is_dir() and (_SOURCE / "pyproject.toml").is_file() else None
"""The source checkout dropdagger runs from, if any (notebooks' outputs then go under its results/)."""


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


def output_dir(name: str, quick: bool | None = None, root: str | Path | None = None) -> Path:
    """Where a notebook writes its runs, videos and tables.

    In quick mode a fresh temporary folder (nothing is left in the checkout, and a quick run
    never resumes an older one); otherwise ``results/notebooks/<name>`` in the checkout
    (git-ignored; a full-size run that is interrupted resumes from its checkpoints there).
    `root` overrides the checkout.
    """
    if not name or Path(name).name != name:
        raise ValueError(f"name must be a plain folder name, got {name!r}")
    if QUICK if quick is None else quick:
        return Path(tempfile.mkdtemp(prefix=f"dropdagger-{name}-"))
    base = root if root is not None else (CHECKOUT or Path.cwd())
    out = Path(base) / "results" / "notebooks" / name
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


def show_video(path: str | Path, width: int = 480) -> Any:
    """An embedded, looping HTML5 video of `path` for a notebook (IPython.display.Video)."""
    from IPython.display import Video

    return Video(str(path), embed=True, width=width, html_attributes="controls loop autoplay muted")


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
    info = plotting.lines(rows)
    stats = {metric: plotting.aggregate(rows, metric) for metric in metrics}
    labels = list(stats[metrics[0]])
    width = max(len(info[label][1]) for label in labels) + 2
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
        lines.append(f"{info[label][1]:{width}s}" + "".join(f"{c:>24s}" for c in cells))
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


def plot_final(groups: Mapping[str, Sequence[Mapping]], metric: str = "learning_return", ax: Axes | None = None,
               legend: bool = True) -> Axes:
    """One bar per line (rule setting) and group (e.g. clean / noisy observations): `metric` at
    each group's last DAgger epoch, mean over seeds, error bar +-1 sd over seeds. `legend=False`
    leaves the legend to the caller (one for a row of narrow panels: `figure_legend`)."""
    ax = ax if ax is not None else plt.subplots(figsize=(7, 3.2))[1]
    names = {}
    for rows in groups.values():
        names.update({line: label for line, (_, label, _) in plotting.lines(rows).items()})
    stats = {name: {names[line]: v for line, v in plotting.aggregate(rows, metric).items()}
             for name, rows in groups.items()}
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
    if legend:
        _legend_above_bars(ax)
    ax.grid(alpha=0.3, axis="y")
    return ax


def figure_legend(fig: Any, ax: Axes) -> None:
    """One legend for a row of panels, `ax`'s entries in a row above all panels (outside the
    data and the titles), the panels laid out below it."""
    handles, labels = ax.get_legend_handles_labels()
    fig.legend(handles, labels, loc="upper center", ncol=len(labels), frameon=False, fontsize=9,
               bbox_to_anchor=(0.5, 1.0))
    fig.tight_layout(rect=(0, 0, 1, 0.9))


# --- a person as the expert ---------------------------------------------------------------------
@dataclasses.dataclass
class Drive:
    """A drive of notebook 7 running in its own thread (so the buttons stay responsive): `stop`
    asks it to end at its next step."""

    thread: threading.Thread
    stop: threading.Event

    @property
    def running(self) -> bool:
        return self.thread.is_alive()


_DRIVES: list[Drive] = []
"""The drive started last in this process (it outlives the notebook's rebound names)."""


def stop_drive(timeout: float = 120.0) -> bool:
    """Stops the drive still running from an earlier run of notebook 7's cells, if any, and
    waits for it (a round's training finishes first); returns whether one was running.

    Raises:
      RuntimeError: where it has not stopped after `timeout` seconds.
    """
    running = [drive for drive in _DRIVES if drive.running]
    for drive in running:
        print("stopping the drive still running from an earlier run of these cells...")
        drive.stop.set()
        drive.thread.join(timeout)
        if drive.running:
            raise RuntimeError(f"the earlier drive did not stop within {timeout:g} s; restart the kernel")
    _DRIVES.clear()
    return bool(running)


def start_drive(target: Callable[[threading.Event], None]) -> Drive:
    """Runs `target(stop)` in a daemon thread, after stopping any earlier drive: one drive at a
    time, however often the cells run."""
    stop_drive()
    stop = threading.Event()
    drive = Drive(threading.Thread(target=target, args=(stop,), daemon=True), stop)
    _DRIVES.append(drive)
    drive.thread.start()
    return drive


@dataclasses.dataclass
class SteeringControls:
    """The steering buttons and slider (`widget`, to display); `recentre` sets the slider, and
    so the command, back to straight ahead."""

    widget: Any
    slider: Any

    def recentre(self) -> None:
        self.slider.value = 0.0


def steering_controls(person: Any, levels: Sequence[float] = (1.0, 0.5, 0.0, -0.5, -1.0)) -> SteeringControls | None:
    """Buttons (and a slider) that set `person.command`, the angular velocity in rad/s:
    positive turns left. None without ipywidgets."""
    try:
        import ipywidgets
    except ImportError:
        return None
    names = {1.0: "hard left", 0.5: "left", 0.0: "straight", -0.5: "right", -1.0: "hard right"}
    slider = ipywidgets.FloatSlider(value=0.0, min=-1.0, max=1.0, step=0.05, description="steer",
                                    continuous_update=True)
    slider.observe(lambda change: setattr(person, "command", change["new"]), names="value")

    def press(value: float) -> Callable[[Any], None]:
        return lambda _: setattr(slider, "value", value)

    buttons = []
    for value in levels:
        button = ipywidgets.Button(description=names.get(value, f"{value:+.1f}"), layout={"width": "90px"})
        button.on_click(press(value))
        buttons.append(button)
    return SteeringControls(ipywidgets.VBox([ipywidgets.HBox(buttons), slider]), slider)


def room_view(physics: Any, seen: np.ndarray | None = None, size: int = 360, car: float = 3.0) -> np.ndarray:
    """The Dubins room from above for driving it by hand, RGB (size, size, 3): the walls, the
    exit (green), the car drawn with a radius of `car` metres (the real one, 1 m, is a few
    pixels) and its heading; where `seen` (the novice's lidar ranges) is given, the points
    the novice sees, in its colour."""
    from PIL import Image, ImageDraw

    cfg = physics.config
    scale = size / (1.1 * cfg.room_size)
    offset = 0.05 * cfg.room_size

    def px(x: float, y: float) -> tuple[float, float]:
        return scale * (x + offset), size - scale * (y + offset)

    image = Image.new("RGB", (size, size), (245, 245, 240))
    draw = ImageDraw.Draw(image)
    x, y, heading = (float(v) for v in physics.pose())
    if seen is not None:
        angles = heading + 2 * np.pi * np.arange(len(seen)) / len(seen)
        for r, angle in zip(np.asarray(seen, dtype=float), angles):
            u, v = px(x + r * np.cos(angle), y + r * np.sin(angle))
            draw.ellipse([u - 2, v - 2, u + 2, v + 2], fill=(255, 127, 14))
    width = max(2, round(scale * 1.5))
    for a, b in cfg.walls:
        draw.line([px(*a), px(*b)], fill=(40, 40, 40), width=width)
    low, high = cfg.exit_span
    draw.line([px(low, cfg.room_size), px(high, cfg.room_size)], fill=(60, 180, 75), width=2 * width)
    u, v = px(x, y)
    radius = scale * car
    draw.ellipse([u - radius, v - radius, u + radius, v + radius],
                 fill=(200, 30, 30) if physics.crashed() else (30, 90, 200))
    draw.line([(u, v), px(x + 2 * car * np.cos(heading), y + 2 * car * np.sin(heading))], fill=(20, 20, 20),
              width=max(2, round(radius / 3)))
    return np.asarray(image)


def live_frame(physics: Any, acted: str, step: int, total: float, p_hat: float | None, p: float | None,
               seen: np.ndarray | None = None, size: int = 360) -> np.ndarray:
    """`room_view` under a strip with the band of who acted, the step, the return and the
    p_hat gauge (`animation.annotate`), so that no caption covers the room or its exit."""
    from dropdagger.results import animation

    strip = animation.annotate(np.full((64, size, 3), 255, dtype=np.uint8), acted, step, total, p_hat, p)
    return np.concatenate([strip, room_view(physics, seen, size)])


def figure_png(figure: Any) -> bytes:
    """A matplotlib figure as PNG bytes (drawn without pyplot, so from any thread)."""
    import io

    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", dpi=90)
    return buffer.getvalue()


def png(frame: np.ndarray) -> bytes:
    """An RGB frame as PNG bytes (for an ipywidgets.Image)."""
    import io

    from PIL import Image

    buffer = io.BytesIO()
    Image.fromarray(np.asarray(frame, dtype=np.uint8)).save(buffer, format="png")
    return buffer.getvalue()
