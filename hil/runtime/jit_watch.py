"""The numba compilations made while a loop runs, by name: each is a stall of 10-500 ms (a warm-up that missed a
kernel, or a call on argument types it was not warmed on), so a real-time run reports them instead of hiding them
in its missed deadlines.

A cache hit counts too (numba's "numba:compile" event wraps the cache load): a loaded kernel still costs
milliseconds at its first call.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

from numba.core import event


class _Names(event.Listener):
    """Appends the qualified name of every function called from Python whose compilation starts, once (not the ones
    its compilation compiles in turn: numba's overloads, the kernels it calls)."""

    def __init__(self, names: list[str]):
        self.names, self.depth = names, 0

    def on_start(self, ev: event.Event) -> None:
        if self.depth == 0:
            dispatcher = (ev.data or {}).get("dispatcher")
            name = getattr(getattr(dispatcher, "py_func", None), "__qualname__", repr(dispatcher))
            if name not in self.names:
                self.names.append(name)
        self.depth += 1

    def on_end(self, ev: event.Event) -> None:
        self.depth -= 1


@contextmanager
def compiles_watched() -> Iterator[list[str]]:
    """Within the block, the list yielded gets the name of each function numba compiles (or loads from its cache)
    at a call from Python, in order of the first time, each once; the listener is removed on exit."""
    names: list[str] = []
    listener = _Names(names)
    event.register("numba:compile", listener)
    try:
        yield names
    finally:
        event.unregister("numba:compile", listener)

