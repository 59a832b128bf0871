"""Test-suite settings shared by the tests and the notebooks nbmake runs."""

import os

# Notebooks (and anything else that reads it) run at smoke size under the test suite.
os.environ["DROPDAGGER_QUICK"] = "1"
# MUJOCO_GL is left unset, as on Colab or JupyterHub: the package picks a headless renderer itself.
# Two test workers share two cores: keep each to one thread.
os.environ.setdefault("OMP_NUM_THREADS", "1")


def pytest_collection_modifyitems(config, items) -> None:
    """Tests of compiled code itself (marked `compiled`) skip where it is turned off, so that the
    rest of their files also runs on the Python and torch twins (make test's second pass)."""
    if os.environ.get("DROPDAGGER_COMPILED", "1") != "0":
        return
    import pytest

    skip = pytest.mark.skip(reason="compiled code is off (DROPDAGGER_COMPILED=0)")
    for item in items:
        if item.get_closest_marker("compiled") is not None:
            item.add_marker(skip)
