"""Imported once by each trusted trial server (the forkserver's preload) before
it forks trial processes.

Warming the numba kernels here (:func:`.kernels.warm`) means every forked trial
starts with them already loaded, instead of paying ~0.2 s for them per trial,
and the built-in suites are loaded once, not by each trial.  Only the built-ins
are loaded, and the process-wide registry is restricted to them: the
forkserver of trusted trial kinds must never import a plugin.

Nothing here may raise: multiprocessing would swallow an ImportError and die
of anything else, printing a traceback.  A failure is kept in :data:`FAILURE`
(one line) instead, and each trial process reports it before running
(:func:`~topobench.harness.isolation.preload_failure`).
"""

from __future__ import annotations

#: why the preload failed (one line), or None
FAILURE: str | None = None


def _warm() -> None:
    from ..suites import builtin_suite_names, load_builtin_suite
    from .kernels import warm

    warm()
    for name in builtin_suite_names():
        load_builtin_suite(name)


try:
    _warm()
except BaseException as _exc:  # noqa: BLE001 - reported by every trial process instead
    from ..errors import one_line

    FAILURE = one_line(_exc)
