"""Results read back and drawn, without torch or MuJoCo: lines, means and the published curves
(`curves`), the paper's claims and their checks (`claims`, `report`, `seeds`), the trade-off's
conditions (`tradeoff`), figures (`plotting`, `fans`, `frontier`, `styles`), pictures of the room
(`drawing`) and videos of episodes (`animation`, which drives a rollout).
"""

import os
import tempfile


def _matplotlib_folder() -> None:
    """Where the home folder's matplotlib config cannot be made (no writable home: another
    user's, a read-only one, HOME naming a file), matplotlib warns in several lines and makes a new
    temporary folder in every process; point it at one of this user's own instead, once."""
    if "MPLCONFIGDIR" in os.environ:
        return
    base = os.environ.get("XDG_CONFIG_HOME") or os.path.join(os.path.expanduser("~"), ".config")
    try:
        os.makedirs(os.path.join(base, "matplotlib"), exist_ok=True)
        if os.access(os.path.join(base, "matplotlib"), os.W_OK):
            return
    except OSError:
        pass
    own = os.path.join(tempfile.gettempdir(), f"dropdagger-{os.getuid() if hasattr(os, 'getuid') else 'user'}",
                       "matplotlib")
    try:
        os.makedirs(own, mode=0o700, exist_ok=True)
    except OSError:
        return  # matplotlib's own warning then says what to do
    os.environ["MPLCONFIGDIR"] = own


_matplotlib_folder()
