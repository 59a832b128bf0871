"""One progress bar per command: what is running, episodes done, DAgger epochs done and the
time left, drawn once, whether the runs go in this process or in worker processes.

`dagger.run_group` draws its bar through `bar`. Alone (``dagger.run``) that is a tqdm bar of its
own; under `reporting_to`, which `experiments.execute` installs in this process and in each
worker, its updates go to one sink instead, and `Board` draws the bar of every group together
(workers send their updates through a queue). Nothing else draws, so a finished command prints
its bar once and an interrupted one leaves no bar to be redrawn after its last line.
"""

from __future__ import annotations

import contextlib
import sys
from collections.abc import Callable, Iterator

Sink = Callable[[tuple], None]
_SINK: list[Sink] = []  # where this process's bars report, innermost last


def interactive() -> bool:
    """Whether progress goes to a terminal (else bars refresh rarely, to keep logs short)."""
    return sys.stderr.isatty()


class _Forwarded:
    """The part of tqdm's interface `run_group` uses, sent to a sink as messages."""

    def __init__(self, sink: Sink, total: int, initial: int) -> None:
        self.sink = sink
        sink(("start", int(total), int(initial)))

    def set_postfix_str(self, text: str, refresh: bool = False) -> None:  # noqa: ARG002 - tqdm's signature
        self.sink(("status", text))

    def update(self, n: int = 1) -> None:
        self.sink(("epochs", int(n)))

    def close(self) -> None:
        self.sink(("close",))


def bar(total: int, initial: int = 0, disable: bool = False, desc: str = "DAgger epochs") -> object:
    """A bar of DAgger epochs: forwarded to the sink of `reporting_to`, or a tqdm bar of its own."""
    if _SINK and not disable:
        return _Forwarded(_SINK[-1], total, initial)
    from tqdm.auto import tqdm

    return tqdm(total=total, initial=initial, disable=disable, desc=desc,
                mininterval=1.0 if interactive() else 60.0)


@contextlib.contextmanager
def reporting_to(sink: Sink | None) -> Iterator[None]:
    """Within it, `bar` reports to `sink` (None: each bar draws itself, as outside it)."""
    if sink is None:
        yield
        return
    _SINK.append(sink)
    try:
        yield
    finally:
        _SINK.remove(sink)


class Board:
    """The one bar of a command running groups of runs: DAgger epochs done of all runs (tqdm's
    rate and time left), and what each running group is doing (its run, epoch, phase and
    episodes done). `sink(group)` is what a group's `bar` reports to."""

    def __init__(self, total: int, groups: int, enabled: bool) -> None:
        from tqdm.auto import tqdm

        self.groups, self.enabled = groups, enabled
        self.status: dict[int, str] = {}
        self.tqdm = tqdm(total=total, disable=not enabled, desc="DAgger epochs", dynamic_ncols=True,
                         mininterval=1.0 if interactive() else 60.0)
        self.finished = 0

    def sink(self, group: int) -> Sink:
        return lambda message: self.receive(group, message)

    def receive(self, group: int, message: tuple) -> None:
        """Applies one message of group `group`'s bar (see `_Forwarded`)."""
        kind = message[0]
        if kind == "start":  # epochs a resumed run had done count as done, not towards the rate
            self.tqdm.initial += message[2]
            self.tqdm.update(message[2])
        elif kind == "epochs":
            self.tqdm.update(message[1])
        elif kind == "status":
            self.status[group] = message[1]
        elif kind == "close":
            self.status.pop(group, None)
            self.finished += 1
        self._show()

    def _show(self) -> None:
        running = [f"[{g + 1}/{self.groups}] {_short(text)}" for g, text in sorted(self.status.items())]
        more = f"; {len(running) - 2} more" if len(running) > 2 else ""
        self.tqdm.set_postfix_str("; ".join(running[:2]) + more or f"{self.finished}/{self.groups} groups done",
                                  refresh=False)

    def close(self) -> None:
        self.tqdm.close()


def _short(text: str, width: int = 56) -> str:
    """A group's status cut to `width` characters, from the run's label (its end, the epoch and
    episodes, is what changes)."""
    return text if len(text) <= width else "..." + text[len(text) - width + 3:]


def close_all() -> None:
    """Closes every bar still open in this process, before a command prints its last line (an
    interrupted run's bars would otherwise be redrawn below it when they are collected)."""
    tqdm_module = sys.modules.get("tqdm.std")
    if tqdm_module is not None:
        for open_bar in list(getattr(tqdm_module.tqdm, "_instances", ())):
            open_bar.close()
