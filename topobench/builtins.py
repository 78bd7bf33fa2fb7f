"""The built-in entries, registered through the same hooks as any plugin.

Registering them imports no engine: the managers' options models live in
:mod:`.mapping.options` and a manager's engine (numba and its compiled kernels)
is imported when one is first built.  Every CLI start and every sandboxed plugin
discovery loads the built-ins, so this keeps ``topobench list`` and discovery
light (about a second less CPU per plugin discovered)."""

from __future__ import annotations

from functools import partial
from typing import Any

from .hookspecs import hookimpl
from .mapping.options import MANAGER_OPTIONS
from .strategies import BUILTIN_STRATEGIES
from .suites import builtin_suite_names, load_builtin_suite

_STRATEGY_DOCS = {
    "bft": "breadth-first traversal of non-backtracking traces (paper §III-A)",
    "bfet": "breadth-first traversal with ear exploration (paper §III-B)",
    "lbe": "loop-based exploration: r=1 with probability p at degree >= 3 (paper §III-C)",
}
_MANAGER_DOCS = {
    "full": "the whole exploration tree, up to a cap",
    "dst": "D-size threshold: drop models larger than gamma*s + c",
    "hma": "top-N hypotheses by h_w = W1/x + W2/(y+1), optionally with feature agreement (Algorithm 1)",
}


@hookimpl
def register_strategies(register: Any) -> None:
    for name, cls in BUILTIN_STRATEGIES.items():
        register(name, cls, options=cls.Options, description=_STRATEGY_DOCS[name])


def _make_manager(name: str, options: Any) -> Any:
    """Build manager ``name``: the engines are imported here, on first use."""
    from .mapping.managers import make_manager

    return make_manager(name, options)


@hookimpl
def register_managers(register: Any) -> None:
    for name, model in MANAGER_OPTIONS.items():
        register(name, partial(_make_manager, name), options=model, description=_MANAGER_DOCS[name])


@hookimpl
def register_suites(register: Any) -> None:
    for name in builtin_suite_names():
        register(name, partial(load_builtin_suite, name), description="shipped suite")
