"""Compiling or loading the built-in numba kernels before any trial needs them.

Called by each contestant zygote before it forks trial children, and by
:mod:`.warm`, the trusted forkserver's preload: every forked process then
starts with the kernels loaded instead of paying ~0.2 s for them itself.  Only
the built-ins are loaded, and the process-wide registry is restricted to them
(a zygote loads its one plugin afterwards, explicitly).  A zygote needs no
world (the referee holds them all), so the suites are :mod:`.warm`'s alone.
"""

from __future__ import annotations


def warm() -> None:
    """Run two tiny trials (without and with features) through the fast engine."""
    from ..plugins import restrict_to_builtins
    from ..protocols import TrialSpec
    from .trial import run_trial

    restrict_to_builtins()
    run_trial(TrialSpec(world="ci-tiny:2", strategy="lbe", manager="hma", manager_options={"n": 4}, stop="steps:30"))
    run_trial(TrialSpec(world="ci-tiny:2", strategy="lbe", manager="hma", stop="steps:30", features={"sigma": 4.0},
                        manager_options={"n": 4, "use_features": True}))
