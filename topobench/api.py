"""The Python API: one trial, a competition, a results file as a table.

``import topobench`` exposes :func:`run`, :func:`compete` and
:func:`load_results` (imported lazily, so ``import topobench`` stays light: the
contestant process imports it too).

Decisions:

* :func:`run` runs the trial **in this process**, not refereed: it is for your
  own experiments in a notebook, where you may hand it your own strategy or
  manager *object* (anything with the protocol's methods) as well as a
  registered name.  The harness scores it the same way a competition does;
  ``topobench run`` on the command line is the refereed, sandboxed version.
* :func:`compete` is ``topobench compete``: discovery, referees and
  contestants run in their own sandboxed processes exactly as on the command
  line, and nothing of a plugin is imported here.  It returns the planned
  trials' records (every one, including those already in the results file);
  it writes the board files only when ``out`` is given.
* A world is a ``SUITE:INDEX`` string, a world file's path, a
  :class:`~topobench.worlds.world.World` or a networkx graph (its rotation
  from port attributes, node positions or a planar embedding, as a GraphML
  file's would be: :mod:`topobench.worlds.interop`).
"""

from __future__ import annotations

import io
import os
from pathlib import Path
from typing import Any

from .protocols import FeatureSettings, TrialResult, TrialSpec
from .worlds.world import World


def as_world(world: Any) -> tuple[str, World | None]:
    """``(reference for the spec, World or None)``: a string or path is resolved by the
    harness; a World or networkx graph is used as it is."""
    if isinstance(world, World):
        return world.name, world
    if isinstance(world, (str, os.PathLike)):
        return str(world), None
    import networkx as nx

    if isinstance(world, nx.Graph):
        from .worlds.interop import from_networkx

        w = from_networkx(world, source="the networkx graph")
        return w.name, w
    from .errors import WorldError

    raise WorldError(f"world: give SUITE:INDEX, a world file, a World or a networkx graph, not {type(world).__name__}")


def run(world: Any, strategy: Any = "lbe", manager: Any = "hma", *, strategy_options: dict[str, Any] | None = None,
        manager_options: dict[str, Any] | None = None, stop: str = "cover", features: dict[str, Any] | None = None,
        seed: int = 0) -> TrialResult:
    """Run one trial in this process and score it.

    ``strategy`` and ``manager`` are registered names (with their ``*_options``)
    or objects implementing :class:`~topobench.protocols.Strategy` /
    :class:`~topobench.protocols.HypothesisManager`; ``stop`` is a stop rule
    (``cover[:CAP]``, ``steps:T``, ``halt[:CAP]``); ``features`` e.g.
    ``{"sigma": 1.0, "m": 4}``.  The same arguments give the same result.

    >>> import topobench
    >>> topobench.run("paper-10-1.6:3", "lbe", "hma", manager_options={"n": 100}).solved
    True
    """
    from .harness.trial import run_trial
    from .plugins import registry

    ref, w = as_world(world)
    spec = TrialSpec(world=ref, strategy=_name(strategy), strategy_options=strategy_options or {},
                     manager=_name(manager), manager_options=manager_options or {}, stop=stop,
                     features=None if features is None else FeatureSettings(**features), seed=seed)
    if isinstance(strategy, str) and isinstance(manager, str):
        return run_trial(spec, world=w).result
    reg = registry()
    return run_trial(spec, world=w, agents=lambda _stop, _robot: (
        _agent(reg, "strategy", strategy, spec.strategy_options),
        _agent(reg, "manager", manager, spec.manager_options))).result


def _name(agent: Any) -> str:
    """What the spec (and error messages) call a strategy or manager: its name, or its class's."""
    return agent if isinstance(agent, str) else type(agent).__name__


def _agent(reg: Any, kind: str, agent: Any, options: dict[str, Any]) -> Any:
    """The object itself, or the registered entry ``agent`` built with ``options`` (as
    :func:`~topobench.harness.trial.prepare` builds it)."""
    if not isinstance(agent, str):
        return agent
    entry = reg.get(kind, agent)
    return entry.create(entry.make_options(options))


def compete(competition: str | Path, *, results: str | Path | None = None, out: str | Path | None = None,
            workers: int | None = None, executor: str = "local", scheduler: str | None = None,
            tracks: list[str] | None = None, entries: list[str] | None = None, only: bool = False,
            all_installed: bool = False, force: bool = False, sandbox: str = "auto", batch: int | None = None,
            progress: bool = False) -> list[dict[str, Any]]:
    """Run a competition (a shipped name or a ``.json`` file) as ``topobench compete``
    does, and return the records of its planned trials, in plan order.

    ``results`` defaults to ``results/<name>.jsonl`` (resumable: trials already
    there are not rerun); the board files are written into ``out`` when given.
    ``progress=True`` prints the progress lines on stderr."""
    import sys
    import warnings

    from rich.console import Console

    from .competitions import load_competition
    from .harness.catalog import discover
    from .harness.compete import compete as run_compete
    from .harness.plan import validation_requests

    comp = load_competition(str(competition))
    cat = discover(validation_requests(comp), sandbox)
    for name, reason in cat.failures:
        warnings.warn(f"plugin {name!r} not loaded: {reason}", stacklevel=2)
    console = Console(file=sys.stderr if progress else io.StringIO())
    outcome = run_compete(comp, cat, Path(results) if results else Path("results") / f"{comp.name}.jsonl",
                          Path(out) if out is not None else None, console, executor, workers, scheduler, force,
                          tracks, entries, all_installed=all_installed, sandbox=sandbox, batch=batch, only=only)
    return outcome.records


def load_results(path: str | Path, backend: str = "auto") -> Any:
    """A results file as a flat table: one row per trial, the same columns for every
    record (:mod:`topobench.results_table`).

    ``backend``: ``auto`` (pandas when installed, else a list of dicts),
    ``pandas``, ``polars`` or ``records`` (the list of dicts)."""
    from .results_table import load_table

    return load_table(Path(path), backend)
