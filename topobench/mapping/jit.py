"""The fast engine's numba kernels, compiled once per installation, at import.

numba compiles a kernel at its first call and caches the machine code on disk
(``cache=True``: beside the sources, or under ``NUMBA_CACHE_DIR``).  Left to
itself that first call — about a minute of CPU (66-76 s on the 2-core
development machine, 2026-12-17) — would happen inside the first trial, be
reported as its ``inference`` time, and keep a new user waiting in silence.
So importing the engine calls every kernel once on a tiny workload: from a
warm cache that only loads them (a fraction of a second, paid once per process
and never inside a timed section); from a cold one it compiles them and says
so once on stderr, with a spinner on a terminal.  Compiling at ``pip install``
instead would need a custom build step, and an editable install's cache would
still go stale with every edit of the sources.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

MESSAGE = "topobench: compiling the engine's kernels, once per installation, about a minute"


def cached(kernels: Sequence[Any]) -> bool:
    """Whether numba's on-disk cache holds every kernel for the current sources.

    Reads numba's cache index (a private interface): if that ever changes, the
    kernels count as cached — the compile then runs without its note, never
    inside a timed section."""
    try:
        return all(bool(k._cache._cache_file._load_index()) for k in kernels)
    except Exception:  # noqa: BLE001 - see above
        return True


def ensure_compiled(kernels: Sequence[Any], exercise: Callable[[], None]) -> None:
    """Compile (or load) ``kernels`` by running ``exercise``; say so on a cold cache."""
    if cached(kernels):
        exercise()
        return
    from rich.console import Console

    console = Console(stderr=True)
    console.print(MESSAGE, markup=False, highlight=False)
    if console.is_terminal:
        with console.status("compiling", spinner="dots"):
            exercise()
    else:
        exercise()


def entry_point(kernel: Any, args: Sequence[Any]) -> Callable[..., Any]:
    """The compiled function ``kernel``'s dispatcher runs for ``args``, to be called directly.

    numba's dispatcher resolves the types of every argument at every call:
    ~0.25 us of a 1.4 us step at N = 1 (eight arrays).  The compiled entry point
    skips that, and does not check the types either, so it is only for
    arguments whose types cannot change between calls (the engine's own
    buffers, taken again whenever one is replaced).  ``kernel`` must have been
    compiled for them.  If numba's private interface (``overloads``,
    ``entry_point``) ever changes, this returns the dispatcher itself: slower,
    never wrong."""
    try:
        from numba import typeof

        return kernel.overloads[tuple(typeof(a) for a in args)].entry_point
    except Exception:  # noqa: BLE001 - see above
        return kernel
