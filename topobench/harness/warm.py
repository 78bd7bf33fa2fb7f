"""Imported once by each isolation server before it forks trial processes.

Loading the plugins and running one tiny trial here means every forked trial
starts with the registry built and the numba kernels already loaded, instead
of paying ~0.2 s for them per trial.
"""

from __future__ import annotations

from ..plugins import registry
from ..protocols import TrialSpec
from .trial import run_trial

registry()
run_trial(TrialSpec(world="ci-tiny:2", strategy="lbe", manager="hma", manager_options={"n": 4}, stop="steps:30"))
run_trial(TrialSpec(world="ci-tiny:2", strategy="lbe", manager="hma", stop="steps:30", features={"sigma": 4.0},
                    manager_options={"n": 4, "use_features": True}))

from ..suites import builtin_suite_names, load_builtin_suite  # noqa: E402

for _name in builtin_suite_names():
    load_builtin_suite(_name)
