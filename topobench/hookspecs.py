"""The plugin API: pluggy hook specifications of the ``topobench`` project.

A plugin is a module (or object) exposed under the entry point group
``topobench`` that implements some of these hooks, each decorated with
:data:`hookimpl`.  Hooks take keyword arguments only.  The built-in strategies,
managers and suites register through exactly these hooks
(:mod:`topobench.builtins`).

Every hook receives one argument, ``register``, a callable the plugin calls
once per entry it provides.  The registry records which plugin (entry point
name) and which distribution version each entry came from; two entries of one
kind with one name are an error naming both plugins.
"""

from __future__ import annotations

from typing import Any

import pluggy

PROJECT = "topobench"
hookspec = pluggy.HookspecMarker(PROJECT)
hookimpl = pluggy.HookimplMarker(PROJECT)


# --- strategies ---------------------------------------------------------------

@hookspec
def register_strategies(register: Any) -> None:
    """Register exploration strategies.

    Call ``register(name, factory, options=OptionsModel, description="...")``:
    ``factory(options)`` returns a fresh object with ``reset(seed)`` and
    ``act(observation, belief) -> int | HALT`` (:class:`topobench.protocols.Strategy`);
    ``options`` is a pydantic model with ``extra="forbid"`` whose fields are the
    strategy's ``--strategy-option`` keys (omit it for a strategy without
    options).  docs/strategies.md is the full contract.
    """


# --- hypothesis managers ------------------------------------------------------

@hookspec
def register_managers(register: Any) -> None:
    """Register hypothesis managers.

    Call ``register(name, factory, options=OptionsModel, description="...")``:
    ``factory(options)`` returns a fresh
    :class:`topobench.protocols.HypothesisManager` (``start``, ``update``,
    ``ranked``, ``held`` and the reporting attributes; docs/managers.md).
    """


# --- world suites -------------------------------------------------------------

@hookspec
def register_suites(register: Any) -> None:
    """Register world suites.

    Call ``register(name, loader, description="...")``: ``loader()`` returns a
    :class:`topobench.protocols.WorldSource` — ``name``, ``version``, ``sha256``
    of its content, ``len()`` and ``[i]`` giving a
    :class:`topobench.worlds.world.World` — and is only called when the suite is
    used.
    """
