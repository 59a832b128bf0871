"""Test-suite settings shared by the tests and the notebooks nbmake runs."""

import os

# Notebooks (and anything else that reads it) run at smoke size under the test suite.
os.environ["DROPDAGGER_QUICK"] = "1"
# MUJOCO_GL is left unset, as on Colab or JupyterHub: the package picks a headless renderer itself.
# Two test workers share two cores: keep each to one thread.
os.environ.setdefault("OMP_NUM_THREADS", "1")
