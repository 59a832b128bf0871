"""Torch's thread count for one block of work, restored afterwards, so that a run started from
a notebook or a user's script leaves that process's setting as it found it."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator


@contextlib.contextmanager
def torch_threads(threads: int | None) -> Iterator[None]:
    """Sets torch's intra-op threads to `threads` (None: leaves them) for the block, then restores them."""
    import torch

    previous = torch.get_num_threads()
    if threads is not None:
        torch.set_num_threads(int(threads))
    try:
        yield
    finally:
        torch.set_num_threads(previous)
