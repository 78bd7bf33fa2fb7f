"""What is installed, as data: the entries the referee may pit against each other.

The trusted processes (the CLI, the compete process, the referee) never import
a plugin.  They learn each plugin's entries from a *discovery* run of the
contestant (``python -P -m topobench.contestant --discover PLUGIN``), one
sandboxed interpreter per plugin, run in parallel, whose answer is JSON
validated here.  What the trusted side can learn without running plugin code
it reads itself: the entry points and their distributions (name, version) from
``importlib.metadata``, and the content hash of each distribution's files
(:func:`topobench.plugins.content_hash`), so a plugin cannot misreport them.
The built-in entries are trusted code and are read in-process.

A plugin's suites come back as worlds in the native JSON format; each is
checked by the world model and hashed here (the plugin's own hash is not
trusted).  Option dicts a caller names are validated in the plugin's discovery
process, which returns the normalised options or a one-line error.

A plugin whose discovery hangs (past ``$TOPOBENCH_DISCOVERY_TIMEOUT``, 120 s
by default), dies or answers garbage is *not loaded*, with a warning naming
why, like one whose import raises; only a discovery process that cannot start
at all is an infrastructure failure.
"""

from __future__ import annotations

import os
import socket
import sys
import tempfile
from collections.abc import Iterable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from functools import cached_property, lru_cache
from importlib import metadata
from typing import Any, ClassVar

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from .. import wire
from . import discovery_cache
from ..errors import InfrastructureError, OptionError, TopobenchError, one_line
from ..hookspecs import PROJECT
from ..plugins import BUILTIN, KINDS, EntryLookup, PluginConflictError, _allowlist, builtin_registry, content_hash

START_TIMEOUT_S = 60.0  #: the discovery process starting, before any plugin code runs
DISCOVERY_TIMEOUT_S = 120.0  #: default time for a plugin's import and answers (a first run may compile numba code)
DISCOVERY_TIMEOUT_ENV = "TOPOBENCH_DISCOVERY_TIMEOUT"


def discovery_timeout() -> float:
    """Seconds a plugin's import and answers may take (``$TOPOBENCH_DISCOVERY_TIMEOUT``, else 120)."""
    raw = os.environ.get(DISCOVERY_TIMEOUT_ENV)
    if raw is None:
        return DISCOVERY_TIMEOUT_S
    try:
        value = float(raw)
    except ValueError:
        value = float("nan")
    if not 0 < value < 86400:
        raise OptionError(f"${DISCOVERY_TIMEOUT_ENV} must be a number of seconds in (0, 86400), not {raw!r}")
    return value
MAX_DISCOVERY_BYTES = 256 * 2**20
_STATE = "strategy", "manager"


class _EntryDoc(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True)
    kind: str = Field(pattern="^(strategy|manager)$")
    name: str = Field(min_length=1, max_length=100)
    plugin: str
    version: str
    description: str = Field(max_length=10_000)
    options: dict[str, Any]


class _SuiteDoc(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True)
    name: str = Field(min_length=1, max_length=100)
    version: str = Field(max_length=100)
    description: str = Field(max_length=10_000)
    worlds: list[dict[str, Any]] = Field(max_length=100_000)


class _DiscoveryDoc(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True)
    plugin: str
    entries: list[_EntryDoc] = Field(max_length=10_000)
    failures: list[tuple[str, str]]
    validated: list[tuple[str, str, dict[str, Any], dict[str, Any] | None, str | None]]
    suites: list[_SuiteDoc]
    conflict: str | None = None


@dataclass(frozen=True)
class Distribution:
    """The installed code an entry comes from; ``content_hash`` is part of every trial key."""

    name: str
    version: str
    content_hash: str


@dataclass(frozen=True)
class EntryInfo:
    kind: str
    name: str
    plugin: str
    dist: Distribution
    description: str
    options: dict[str, Any]

    @property
    def version(self) -> str:
        return self.dist.version

    def describe(self) -> dict[str, Any]:
        return {"kind": self.kind, "name": self.name, "plugin": self.plugin, "version": self.dist.version,
                "distribution": self.dist.name, "content_hash": self.dist.content_hash,
                "description": self.description, "options": self.options}


@dataclass
class Catalog(EntryLookup[EntryInfo]):
    known_as: ClassVar[str] = "installed"
    entries: dict[str, dict[str, EntryInfo]] = field(default_factory=lambda: {k: {} for k in KINDS})
    failures: list[tuple[str, str]] = field(default_factory=list)
    plugins: dict[str, str] = field(default_factory=dict)  #: plugin (entry point) name -> version
    dists: dict[str, Distribution] = field(default_factory=dict)  #: plugin name -> its distribution
    suites: dict[str, Any] = field(default_factory=dict)  #: a plugin's suites, as data
    validated: dict[tuple[str, str, str], tuple[dict[str, Any] | None, str | None]] = field(default_factory=dict)

    def plugins_for(self, strategy: str, manager: str) -> tuple[str, ...]:
        """The plugins a contestant must load to build this strategy and manager."""
        used = {self.get("strategy", strategy).plugin, self.get("manager", manager).plugin}
        return tuple(sorted(used - {BUILTIN}))

    def check_options(self, kind: str, name: str, options: dict[str, Any]) -> dict[str, Any]:
        """The normalised options, or an :class:`OptionError` (one line)."""
        entry = self.get(kind, name)
        if entry.plugin == BUILTIN:
            return builtin_registry().get(kind, name).make_options(options).model_dump(mode="json")
        found = self.validated.get((kind, name, _canon(options)))
        if found is None:
            raise OptionError(f"{kind} {name!r}: options {options!r} were not validated by its plugin")
        normal, error = found
        if error is not None:
            raise OptionError(error)
        return normal or {}

    def option_names(self, kind: str, name: str) -> list[str]:
        """The option keys of an entry, read from its options' JSON Schema (built-in or discovered)."""
        return list(self.get(kind, name).options.get("properties", {}))

    def fingerprints(self, plugins: Iterable[str]) -> dict[str, str]:
        return {p: self.dists[p].content_hash for p in plugins}


def _canon(options: dict[str, Any]) -> str:
    import json

    return json.dumps(options, sort_keys=True, separators=(",", ":"))


@lru_cache(maxsize=None)
def builtin_distribution() -> Distribution:
    dist = metadata.distribution("topobench")
    return Distribution(dist.metadata["Name"], dist.version, content_hash(dist, ["topobench"]))


def installed_plugins() -> tuple[dict[str, Distribution], list[tuple[str, str]]]:
    """Entry points of group ``topobench`` this process would load (after
    ``TOPOBENCH_PLUGINS``), each with its distribution — read from metadata
    only — and the ones refused, with why."""
    allow = _allowlist()
    found: dict[str, Distribution] = {}
    refused: list[tuple[str, str]] = []
    for ep in sorted(metadata.entry_points(group=PROJECT), key=lambda e: e.name):
        if allow is not None and ep.name not in allow:
            continue
        if ep.name == BUILTIN or ep.name in found:
            refused.append((ep.name, "a plugin of that name is already loaded"))
            continue
        d = ep.dist
        if d is None:
            refused.append((ep.name, "no distribution metadata"))
            continue
        found[ep.name] = Distribution(d.metadata["Name"], d.version, content_hash(d, [ep.value.split(":")[0]]))
    return found, refused


def plugin_fingerprints(plugins: Iterable[str]) -> dict[str, str]:
    """This machine's content hash of each named plugin (``missing`` if absent): a
    Dask worker compares it with the client's before running a trial."""
    found, _ = installed_plugins()
    return {p: found[p].content_hash if p in found else "missing" for p in plugins}


def contestant_argv(*args: str) -> list[str]:
    return [sys.executable, "-P", "-m", "topobench.contestant", *args]


def contestant_env() -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k != "TOPOBENCH_PLUGINS"}
    env["PYTHONDONTWRITEBYTECODE"] = "1"
    return env


def _run_discovery(plugin: str, request: dict[str, Any], sandbox: str, timeout_s: float) -> _DiscoveryDoc:
    """One plugin's entries, read in a sandboxed contestant process.

    Two phases, so that a fault lands on the right side: until the process says
    it has started (before any plugin code runs) a failure is infrastructure;
    after that, a hang past ``timeout_s``, a death or a broken answer is the
    plugin's own — it is not loaded, with a warning that says why, and the rest
    of the catalog stands.
    """
    from .sandbox import SandboxSpec, launch

    mine, theirs = wire.socketpair()
    out = tempfile.NamedTemporaryFile(prefix=f"topobench-discover-{plugin}-", suffix=".out", delete=False)
    out.close()
    box = None
    try:
        try:
            box = launch(contestant_argv("--discover", plugin, "--fd", str(theirs.fileno())),
                         SandboxSpec(mode=sandbox, memory_mb=4096), env=contestant_env(),
                         pass_fds=(theirs.fileno(),), output_path=out.name)
        except (OSError, TopobenchError) as exc:
            raise InfrastructureError("sandbox", f"cannot start the contestant to discover plugin {plugin!r}: "
                                      f"{exc}") from None
        theirs.close()
        mine.settimeout(START_TIMEOUT_S)
        try:
            wire.send_blob(mine, request)
            started = mine.recv(wire.MAX_FRAME)
        except OSError as exc:
            started = b""
            why = f"{type(exc).__name__}: {exc}"
        else:
            why = "it exited"
        if started != wire.DONE:
            tail = _tail(out.name)
            raise InfrastructureError("sandbox", f"the contestant to discover plugin {plugin!r} did not start ({why})"
                                      + (f"; its output ends: {tail}" if tail else "")) from None
        mine.settimeout(timeout_s)
        try:
            frame = mine.recv(wire.MAX_FRAME)
            if not frame:
                raise EOFError("no answer")
            raw = wire.recv_blob(mine, frame, MAX_DISCOVERY_BYTES)
            return _DiscoveryDoc.model_validate_json(raw)
        except (OSError, EOFError, wire.WireError, ValidationError) as exc:
            budget = None if isinstance(exc, socket.timeout) else box.over_budget(now=True)
            if isinstance(exc, socket.timeout):
                reason = (f"its import and entries did not finish within {timeout_s:g} s "
                          f"(${DISCOVERY_TIMEOUT_ENV} sets the limit)")
            elif budget:
                reason = f"its discovery process exceeded its budget: {budget}"
            elif isinstance(exc, EOFError):
                reason = "its discovery process died"
            else:
                reason = f"its discovery answer was malformed ({type(exc).__name__}: {one_line(exc)})"
            tail = _tail(out.name)
            return _DiscoveryDoc(plugin=plugin, entries=[], validated=[], suites=[],
                                 failures=[(plugin, reason + (f"; its output ends: {tail}" if tail else ""))])
    finally:
        mine.close()
        if box is not None:
            box.kill()
        os.unlink(out.name)


def _storable(doc: _DiscoveryDoc) -> bool:
    """A clean answer: no failure, no conflict (only these are kept, or served, from the cache)."""
    return not doc.failures and doc.conflict is None


def _cached_discovery(plugin: str, dist: Distribution, request: dict[str, Any], sandbox: str,
                      timeout_s: float) -> _DiscoveryDoc:
    """:func:`_run_discovery`, or its stored answer when nothing it depends on has
    changed (:mod:`topobench.harness.discovery_cache`: bwrap only, successes only)."""
    folder = discovery_cache.cache_dir(sandbox)
    if folder is None:
        return _run_discovery(plugin, request, sandbox, timeout_s)
    key = discovery_cache.cache_key(plugin, dist, builtin_distribution().content_hash, request, sandbox,
                                    contestant_env())
    raw = discovery_cache.load(folder, key)
    if raw is not None:
        try:
            doc = _DiscoveryDoc.model_validate_json(raw)
        except ValidationError:
            doc = None
        if doc is not None and doc.plugin == plugin and _storable(doc):
            return doc
    doc = _run_discovery(plugin, request, sandbox, timeout_s)
    if _storable(doc):
        discovery_cache.store(folder, key, doc.model_dump_json().encode())
    return doc


def _tail(path: str, n: int = 300) -> str:
    try:
        with open(path, "rb") as f:
            data = f.read()[-n:]
    except OSError:
        return ""
    return " | ".join(data.decode("utf-8", "replace").strip().splitlines()[-3:])


def discover(validate: Iterable[tuple[str, str, dict[str, Any]]] = (), sandbox: str = "auto",
             plugins: bool = True) -> Catalog:
    """The catalog of the built-ins and every installed plugin (see the module docstring).

    ``validate`` names ``(kind, name, options)`` triples to check, whichever
    plugin provides them; :meth:`Catalog.check_options` answers for them.
    ``plugins=False``: the built-ins alone, no contestant started.
    """
    from ..suites import Suite, suite_hash
    from ..worlds.world import World, WorldSpec
    from .sandbox import resolve

    mode = resolve(sandbox)
    cat = Catalog()
    reg = builtin_registry()
    cat.plugins[BUILTIN] = builtin_distribution().version
    cat.dists[BUILTIN] = builtin_distribution()
    for e in reg.all():
        if e.kind in _STATE:
            cat.entries[e.kind][e.name] = EntryInfo(e.kind, e.name, BUILTIN, builtin_distribution(), e.description,
                                                    e.options.model_json_schema())
    found, refused = installed_plugins() if plugins else ({}, [])
    cat.failures += refused
    # a built-in's options are checked here (Catalog.check_options), and no plugin may own a
    # built-in's name: the plugins are asked only about the rest, so a request (part of the
    # discovery cache's key) naming built-ins alone is the same as one naming none
    request = {"validate": [list(v) for v in validate if v[1] not in reg.entries.get(v[0], {})]}
    timeout_s = discovery_timeout()
    if found:
        with ThreadPoolExecutor(max_workers=min(4, len(found))) as pool:
            docs = list(pool.map(lambda p: _cached_discovery(p, found[p], request, mode, timeout_s), sorted(found)))
    else:
        docs = []
    for doc in docs:
        plugin = doc.plugin
        if doc.conflict:
            raise PluginConflictError(doc.conflict)
        own = [f for f in doc.failures if f[0] == plugin]
        cat.failures += own
        if own and not doc.entries:
            continue
        cat.plugins[plugin] = found[plugin].version
        cat.dists[plugin] = found[plugin]
        for ed in doc.entries:
            if ed.plugin != plugin:
                continue
            other = cat.entries[ed.kind].get(ed.name)
            if other is not None:
                raise PluginConflictError(f"{ed.kind} {ed.name!r} is registered by both plugin {other.plugin!r} "
                                          f"and plugin {plugin!r}")
            cat.entries[ed.kind][ed.name] = EntryInfo(ed.kind, ed.name, plugin, found[plugin], ed.description,
                                                      ed.options)
        for kind, name, options, normal, error in doc.validated:
            if cat.entries.get(kind, {}).get(name) is not None and cat.entries[kind][name].plugin == plugin:
                cat.validated[(kind, name, _canon(options))] = (normal, error)
        for sd in doc.suites:
            if sd.name in cat.suites or sd.name in reg.names("suite"):
                cat.failures.append((plugin, f"suite {sd.name!r} is already registered"))
                continue
            try:
                specs = [WorldSpec.model_validate(w) for w in sd.worlds]
                worlds = tuple(World.from_spec(s) for s in specs)
            except (ValidationError, TopobenchError) as exc:
                cat.failures.append((plugin, f"suite {sd.name!r}: a world is malformed ({str(exc).splitlines()[0]})"))
                continue
            cat.suites[sd.name] = (Suite(sd.name, sd.version, suite_hash(specs), worlds, source=plugin), sd.description)
    return cat


def referee_registry(cat: Catalog) -> Any:
    """The built-in registry plus the catalog's plugin suites (data, not code): what
    the referee resolves a trial's ``SUITE:INDEX`` against."""
    from ..plugins import load_registry

    reg = load_registry(entry_points=())
    for name, (suite, description) in cat.suites.items():
        reg._add("suite", suite.source, cat.plugins.get(suite.source, "unknown"), name, lambda s=suite: s,
                 description=description)
    return reg


@dataclass(frozen=True)
class CatalogEntries:
    """A discovered :class:`Catalog` as the
    :class:`~topobench.competitions.validate.EntryCatalog` that competition
    validation reads: strategies and managers from discovery, suites from the
    referee's registry (built-ins plus the plugins' suites as data).  Built-in
    options are checked strictly here (JSON types); a plugin's were checked by
    its own discovery run."""

    cat: Catalog

    @cached_property
    def _suites(self) -> Any:
        """The referee's registry, built once: validation asks it about every suite."""
        return referee_registry(self.cat)

    def names(self, kind: str) -> list[str]:
        if kind == "suite":
            return list(self._suites.names("suite"))
        return self.cat.names(kind)

    def builtin_names(self, kind: str) -> list[str]:
        return [n for n in self.names(kind) if kind == "suite" or self.cat.get(kind, n).plugin == BUILTIN]

    def suite_size(self, name: str) -> int:
        return len(self._suites.get("suite", name).create())

    def suite_planarity(self, name: str) -> tuple[bool, ...]:
        from ..suites import planarity

        return planarity(self._suites.get("suite", name).create())

    def option_names(self, kind: str, name: str) -> list[str]:
        return self.cat.option_names(kind, name)

    def check_options(self, kind: str, name: str, values: dict[str, Any], where: str) -> None:
        from ..options import build_options

        if self.cat.get(kind, name).plugin == BUILTIN:
            build_options(builtin_registry().get(kind, name).options, values, f"{where}: {kind} {name!r}", strict=True)
            return
        try:
            self.cat.check_options(kind, name, values)
        except OptionError as exc:
            raise OptionError(f"{where}: {exc}") from None
