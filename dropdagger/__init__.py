"""dropdagger: safe interactive imitation learning (DropoutDAgger and its baselines).

The package's folders are its layers (docs: Architecture): `util` (leaf helpers), `novice`,
`experts`, `rules`, `loop` (the DAgger loop and a run's folder), `presets`, `results` (tables,
claims and figures, without torch), `experiments` (running presets), and the front ends `cli`,
`teaching` and `bridge`; the tasks install as `dropdagger.tasks`. `dropdagger.dagger` is the
loop's module (`dropdagger.loop.dagger`), and the flat paths of earlier versions
(`dropdagger.plotting`, `dropdagger.tutorial`, ...) name the same modules as their folders' (`MOVED`).
"""

import importlib
import importlib.abc
import importlib.util
import os
import sys
from importlib.metadata import PackageNotFoundError, version

# Headless by default, whichever of dropdagger, tasks or dm_control's users is imported first
# here: MuJoCo renders offscreen through EGL unless the user chose a backend.
os.environ.setdefault("MUJOCO_GL", "egl")

try:
    __version__ = version("dropdagger")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0+unknown"

MOVED = {
    "dagger": "loop.dagger", "dagger_config": "loop.config", "identity": "loop.identity",
    "environments": "loop.environments", "rollout": "loop.rollout", "runs": "loop.runs",
    "checks": "util.checks", "files": "util.files", "tables": "util.tables", "extras": "util.extras",
    "threads": "util.threads", "names": "util.names", "progress": "util.progress", "outputs": "presets.outputs",
    "curves": "results.curves", "claims": "results.claims", "report": "results.report", "seeds": "results.seeds",
    "tradeoff": "results.tradeoff", "styles": "results.styles", "plotting": "results.plotting",
    "fans": "results.fans", "frontier": "results.frontier", "drawing": "results.drawing",
    "animation": "results.animation", "demo": "teaching.demo", "tutorial": "teaching.tutorial",
    "checkers": "teaching.checkers", "task_checker": "teaching.task_checker", "settings": "cli.options",
    "train_expert": "cli.train_expert", "gym_adapter": "bridge.gym_adapter",
}
"""A flat module path of earlier versions -> the module in its layer's folder (imported as the
same module object, on first use: importing dropdagger imports none of them)."""


class _MovedModules(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    """Imports `dropdagger.<old>` as the module `MOVED` names (the same object, not a copy)."""

    def find_spec(self, name: str, path: object = None, target: object = None):
        old = name.removeprefix(__name__ + ".")
        return importlib.util.spec_from_loader(name, self) if old != name and old in MOVED else None

    def __init__(self) -> None:
        self._specs: dict = {}

    def create_module(self, spec):
        module = importlib.import_module(f"{__name__}.{MOVED[spec.name.removeprefix(__name__ + '.')]}")
        self._specs[module.__name__] = module.__spec__
        return module

    def exec_module(self, module) -> None:
        """Executed under its own name already; gives back the spec importing it as an alias replaced."""
        module.__spec__ = self._specs.pop(module.__name__)


sys.meta_path.append(_MovedModules())
