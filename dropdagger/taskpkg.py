"""The `tasks` package, imported once with a clear error where a module of the same name shadows it.

`tasks` is a top-level package (the layout the project asked for), so a ``tasks.py`` of the
user's own (invoke, celery and course code often have one) found earlier on ``sys.path``
would be imported instead; without this check dropdagger would fail later with messages such
as "'tasks' is not a package".
"""

from __future__ import annotations

import importlib

try:
    tasks = importlib.import_module("tasks")
    base = importlib.import_module("tasks.base")
except ModuleNotFoundError as err:  # a module `tasks` that is not a package
    import sys

    found = getattr(sys.modules.get("tasks"), "__file__", None)
    raise ImportError(
        f"dropdagger needs its own `tasks` package, but `import tasks` finds {found or 'another module'}; "
        "rename that module (or run from another folder) so that dropdagger's tasks package is found"
    ) from err
if not hasattr(tasks, "ALL_TASKS") or not hasattr(base, "ImitationTask"):
    raise ImportError(
        f"dropdagger needs its own `tasks` package, but `import tasks` finds {getattr(tasks, '__file__', tasks)!r}; "
        "rename that module (or run from another folder) so that dropdagger's tasks package is found"
    )

ImitationTask = base.ImitationTask

__all__ = ["ImitationTask", "tasks"]
