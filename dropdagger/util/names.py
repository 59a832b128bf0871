"""The names the command line takes (tasks, rules, presets, expert loaders), checked before
anything heavy is imported: a mistyped name is refused in a fraction of a second rather than
after torch and MuJoCo have loaded. The lists are named here, not read from the registries
(which import them); a test checks them against `tasks.ALL_TASKS` and `rules.RULES`. Names this
process cannot know without importing them (installed packages' domains' tasks, and
``module:attribute`` names) pass here and are checked where they are loaded."""

from __future__ import annotations

from collections.abc import Sequence
from importlib import metadata
from pathlib import Path

from dropdagger.tasks.plugins import is_spec, unknown

BUILTIN_TASKS = ("dubins_room/exit", "dubins_room/exit_discrete", "half_cheetah/run", "half_cheetah/run_noisy")
BUILTIN_RULES = ("behavior_cloning", "dropout_dagger", "ensemble_dagger", "expert_labels_only", "hg_dagger",
                 "lazy_dagger", "safe_dagger", "safe_dagger_star", "thrifty_dagger", "vanilla_dagger")
FIGURES = ("fig3", "fig4", "fig5", "fig6")
PRESET_DIR = Path(__file__).resolve().parent.parent / "presets"


def installed(group: str) -> list[str]:
    """Names that installed packages register in an entry-point group (read without importing them)."""
    return sorted(ep.name for ep in metadata.entry_points(group=group))


def check_task(name: str) -> None:
    """Refuses a task name that is neither a built-in "domain/task", a task of an installed
    domain, nor "module:factory" (the message `tasks.parse_task` gives)."""
    if is_spec(name):
        return
    domains = installed("dropdagger.tasks")
    domain, sep, _ = str(name).partition("/")
    if name in BUILTIN_TASKS or (sep and domain in domains and domain not in {t.split("/")[0] for t in BUILTIN_TASKS}):
        return
    valid = [*BUILTIN_TASKS, *(f"{d}/..." for d in domains)]
    raise ValueError(f"unknown task {name!r}; valid tasks: {', '.join(valid)}, or 'module:factory'")


def check_rule(name: str) -> None:
    """Refuses a rule id that is neither built in, installed, nor "module:Class" (the rules'
    registry's message)."""
    names = sorted({*BUILTIN_RULES, *installed("dropdagger.rules")})
    if name not in names and not is_spec(name):
        raise ValueError(unknown("rule", name, names, "module:Class"))


def check_expert_loader(name: str | None) -> None:
    """Refuses an expert loader that is not "module:function" (what `experts.load(load=...)` imports)."""
    if name is not None and not is_spec(name):
        raise ValueError(f"expert loader {name!r} is not of the form 'module:function' (a loader "
                         "`function(env=None, **options) -> Expert` importable from the path)")


def preset_names() -> list[str]:
    """The presets shipped with the package: the paper's figures, then the experiments beyond."""
    return list(FIGURES) + sorted(p.stem for p in PRESET_DIR.glob("*.toml") if p.stem not in FIGURES)


def check_presets(names: Sequence[str]) -> None:
    """Refuses a figure that is neither a shipped preset, 'all', 'beyond' nor a .toml file (the
    message `presets.load_preset` gives)."""
    shipped = preset_names()
    for name in names:
        if name not in (*shipped, "all", "beyond") and not (Path(name).suffix == ".toml" and Path(name).is_file()):
            raise unknown_figure(name)


def unknown_figure(name: str) -> ValueError:
    """The error for a figure name that is no shipped preset and no preset file."""
    return ValueError(f"unknown figure {name!r}; valid: {preset_names()}, 'all' (the paper's figures), "
                      "'beyond' (the rest), or a preset .toml file")
