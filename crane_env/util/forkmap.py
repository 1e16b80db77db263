"""``[fn(shared, item) for item in items]`` in forked worker processes.

The workers are forked from the calling process, so ``shared`` (e.g. a
diagnosis with its campaign and caches) reaches them without pickling; only
the items and the results cross process boundaries. Results come back in input
order, so the outcome is the serial one whenever ``fn`` is deterministic.
Changes a task makes to ``shared`` stay in its worker. POSIX only (the ``fork``
start method); elsewhere the map runs serially.
"""

from __future__ import annotations

import multiprocessing as mp
from collections.abc import Callable, Iterator, Sequence
from typing import Any

#: The object shared with the forked workers of the running map (set in the parent).
_SHARED: Any = None


def _call(job: tuple[Callable, Any]) -> Any:
    fn, item = job
    return fn(_SHARED, item)


def fork_available() -> bool:
    """Whether worker processes can be forked on this platform."""
    return "fork" in mp.get_all_start_methods()


def fork_imap(fn: Callable, items: Sequence, shared: Any, workers: int,
              child_setup: Callable[[Any], None] | None = None) -> Iterator:  # fmt: skip
    """Results of ``fn(shared, item)`` for ``items``, in order, from ``workers`` processes.

    ``fn`` must be a module-level function (it is pickled by name).
    ``child_setup(shared)`` runs once in each worker before its first task (e.g. to
    make a task that maps again run serially there). With one worker, one item or
    no ``fork``, the items are mapped in this process.
    """
    global _SHARED
    items = list(items)
    n = min(int(workers), len(items))
    if n < 2 or not fork_available():
        for it in items:
            yield fn(shared, it)
        return
    _SHARED = shared
    try:
        ctx = mp.get_context("fork")
        with ctx.Pool(n, initializer=_setup, initargs=(child_setup,)) as pool:
            yield from pool.imap(_call, [(fn, it) for it in items], chunksize=1)
    finally:
        _SHARED = None


def _setup(child_setup: Callable[[Any], None] | None) -> None:
    if child_setup is not None:
        child_setup(_SHARED)


__all__ = ["fork_imap", "fork_available"]
