"""Imported once by each trusted trial server and each contestant zygote before
they fork trial processes.

Running one tiny trial here means every forked trial starts with the numba
kernels already loaded, instead of paying ~0.2 s for them per trial.  Only the
built-ins are loaded, and the process-wide registry is restricted to them: the
forkserver of trusted trial kinds must never import a plugin (a zygote loads
its one plugin afterwards, explicitly).

Nothing here may raise: multiprocessing would swallow an ImportError and die
of anything else, printing a traceback.  A failure is kept in :data:`FAILURE`
(one line) instead, and each trial process reports it before running
(:func:`~topobench.harness.isolation.preload_failure`).
"""

from __future__ import annotations

#: why the preload failed (one line), or None
FAILURE: str | None = None


def _warm() -> None:
    from ..plugins import restrict_to_builtins
    from ..protocols import TrialSpec
    from ..suites import builtin_suite_names, load_builtin_suite
    from .trial import run_trial

    restrict_to_builtins()
    run_trial(TrialSpec(world="ci-tiny:2", strategy="lbe", manager="hma", manager_options={"n": 4}, stop="steps:30"))
    run_trial(TrialSpec(world="ci-tiny:2", strategy="lbe", manager="hma", stop="steps:30", features={"sigma": 4.0},
                        manager_options={"n": 4, "use_features": True}))
    for name in builtin_suite_names():
        load_builtin_suite(name)


try:
    _warm()
except BaseException as _exc:  # noqa: BLE001 - reported by every trial process instead
    from ..errors import one_line

    FAILURE = one_line(_exc)
