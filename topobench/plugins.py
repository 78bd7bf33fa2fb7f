"""Loading plugins: the built-ins plus every entry point of group ``topobench``.

Each plugin is loaded on its own (DEPENDENCY-NOTES: pluggy's
``load_setuptools_entrypoints`` stops at the first broken one).  A plugin that
fails to import, whose hooks do not match the specs, or whose hook raises is
recorded in :attr:`Registry.failures` with the reason — the CLI reports each
once on stderr — and every other plugin still loads.

``TOPOBENCH_PLUGINS=a,b`` loads only the entry points named ``a`` and ``b``;
set but empty, only the built-ins.  Two entries of one kind with one name are a
:class:`PluginConflictError` naming both plugins: a competition must never
silently pick one.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from importlib import metadata
from typing import Any, ClassVar, Generic, TypeVar

import pluggy
from pydantic import BaseModel

from . import __version__, builtins, hookspecs
from .errors import OptionError, TopobenchError, one_line
from .names import NAME_RULE, is_name
from .options import build_options
from .strategies.base import NoOptions

KINDS = ("strategy", "manager", "suite")
_HOOK_OF_KIND = {"strategy": "register_strategies", "manager": "register_managers", "suite": "register_suites"}
BUILTIN = "topobench"
ENV_ALLOW = "TOPOBENCH_PLUGINS"


class PluginConflictError(TopobenchError):
    """Two plugins registered an entry of the same kind under the same name."""


@dataclass(frozen=True)
class Entry:
    kind: str
    name: str
    factory: Callable[..., Any]
    options: type[BaseModel]
    description: str
    plugin: str
    version: str

    def make_options(self, values: dict[str, Any] | None = None) -> BaseModel:
        return build_options(self.options, dict(values or {}), f"{self.kind} {self.name!r}")

    def create(self, values: dict[str, Any] | BaseModel | None = None) -> Any:
        opts = values if isinstance(values, BaseModel) else self.make_options(values)
        if self.kind == "suite":
            return self.factory()
        return self.factory(opts)

    def describe(self) -> dict[str, Any]:
        return {"kind": self.kind, "name": self.name, "plugin": self.plugin, "version": self.version,
                "description": self.description, "options": self.options.model_json_schema()}


E = TypeVar("E")


class EntryLookup(Generic[E]):
    """Lookup by kind and name over ``entries`` (kind -> name -> entry), shared by
    the in-process :class:`Registry` and the discovered catalog of entries as data;
    ``known_as`` words the unknown-name error ("registered", "installed")."""

    entries: dict[str, dict[str, E]]
    known_as: ClassVar[str] = "registered"

    def get(self, kind: str, name: str) -> E:
        try:
            return self.entries[kind][name]
        except KeyError:
            known = ", ".join(sorted(self.entries[kind])) or "(none)"
            raise OptionError(f"unknown {kind} {name!r}; {self.known_as}: {known}") from None

    def names(self, kind: str) -> list[str]:
        return sorted(self.entries[kind])

    def all(self) -> Iterable[E]:
        for kind in KINDS:
            for name in sorted(self.entries[kind]):
                yield self.entries[kind][name]


@dataclass
class Registry(EntryLookup[Entry]):
    entries: dict[str, dict[str, Entry]] = field(default_factory=lambda: {k: {} for k in KINDS})
    failures: list[tuple[str, str]] = field(default_factory=list)
    plugins: dict[str, str] = field(default_factory=dict)  # plugin name -> distribution version

    def descriptions(self) -> dict[str, str]:
        """Every strategy's and manager's one-line description, by name: the board's data."""
        return {e.name: e.description for e in self.all() if e.kind != "suite"}

    def _add(self, kind: str, plugin: str, version: str, name: str, factory: Callable[..., Any],
             options: type[BaseModel] | None = None, description: str = "") -> None:
        if not is_name(name):  # names become parts of file names (recordings, boards)
            raise TypeError(f"{kind} name {name!r} is not a name: use {NAME_RULE}")
        if not callable(factory):
            raise TypeError(f"{kind} {name!r}: factory {factory!r} is not callable")
        opts = options or NoOptions
        if not (isinstance(opts, type) and issubclass(opts, BaseModel)):
            raise TypeError(f"{kind} {name!r}: options must be a pydantic model class")
        if name in self.entries[kind]:
            other = self.entries[kind][name].plugin
            raise PluginConflictError(f"{kind} {name!r} is registered by both plugin {other!r} and plugin {plugin!r}")
        self.entries[kind][name] = Entry(kind, name, factory, opts, description, plugin, version)


def _allowlist() -> set[str] | None:
    raw = os.environ.get(ENV_ALLOW)
    if raw is None:
        return None
    return {x.strip() for x in raw.split(",") if x.strip()}


def load_registry(entry_points: Iterable[metadata.EntryPoint] | None = None) -> Registry:
    """Build a fresh registry (see the module docstring for the rules)."""
    reg = Registry()
    pm = pluggy.PluginManager(hookspecs.PROJECT)
    pm.add_hookspecs(hookspecs)
    pm.register(builtins, name=BUILTIN)
    versions = {BUILTIN: __version__}
    allow = _allowlist()
    eps = entry_points if entry_points is not None else metadata.entry_points(group=hookspecs.PROJECT)
    for ep in sorted(eps, key=lambda e: e.name):
        if allow is not None and ep.name not in allow:
            continue
        if ep.name == BUILTIN or ep.name in versions:
            reg.failures.append((ep.name, "a plugin of that name is already loaded"))
            continue
        try:
            obj = ep.load()
            pm.register(obj, name=ep.name)
            try:
                pm.check_pending()
            except pluggy.PluginValidationError:
                pm.unregister(name=ep.name)
                raise
        except Exception as exc:  # noqa: BLE001 - a broken plugin must not stop the others
            reg.failures.append((ep.name, one_line(exc)))
            continue
        versions[ep.name] = ep.dist.version if ep.dist is not None else "unknown"
    reg.plugins = dict(versions)
    for kind in KINDS:
        hook = getattr(pm.hook, _HOOK_OF_KIND[kind])
        for impl in hook.get_hookimpls():  # registration order: built-ins first
            plugin = impl.plugin_name
            staged = Registry()

            def register(name: str, factory: Callable[..., Any], options: type[BaseModel] | None = None,
                         description: str = "", _k: str = kind, _p: str = plugin, _s: Registry = staged) -> None:
                _s._add(_k, _p, versions[_p], name, factory, options, description)

            try:
                impl.function(register=register)
            except Exception as exc:  # noqa: BLE001
                reg.failures.append((plugin, f"hook {hook.name} raised {one_line(exc)}"))
                continue
            for e in staged.entries[kind].values():
                reg._add(kind, e.plugin, e.version, e.name, e.factory, e.options, e.description)
    return reg


_REGISTRY: Registry | None = None


def registry() -> Registry:
    """The process-wide registry, loaded on first use."""
    global _REGISTRY
    if _REGISTRY is None:
        _REGISTRY = load_registry()
    return _REGISTRY


_BUILTINS: Registry | None = None


def builtin_registry() -> Registry:
    """A registry of the built-in entries only: no entry point is loaded, so no
    plugin code runs.  The trusted processes (the referee, the compete process,
    the forkserver of trusted trial kinds) use nothing else."""
    global _BUILTINS
    if _BUILTINS is None:
        _BUILTINS = load_registry(entry_points=())
    return _BUILTINS


def restrict_to_builtins() -> None:
    """Make :func:`registry` return :func:`builtin_registry` in this process, so no
    code path of a trusted process can import a plugin by accident."""
    global _REGISTRY
    _REGISTRY = builtin_registry()


def _top_level_names(dist: metadata.Distribution, modules: Iterable[str]) -> list[str]:
    names = {m.split(".")[0] for m in modules}
    text = dist.read_text("top_level.txt")
    if text:
        names |= {line.strip() for line in text.splitlines() if line.strip()}
    return sorted(names)


def content_hash(dist: metadata.Distribution, modules: Iterable[str] = ()) -> str:
    """sha256 over the files of a distribution's import packages (relative path and
    bytes of each, sorted; ``__pycache__`` left out), read from disk without
    importing anything.

    The packages are the distribution's ``top_level.txt`` names plus the modules
    its entry points name (``modules``).  Hashing the packages' folders rather
    than only the ``RECORD`` list covers editable installs, whose RECORD names a
    path hook and not the code; paths are relative to each package's parent, so
    one release hashes the same on every machine.
    """
    import hashlib
    from importlib.util import find_spec
    from pathlib import Path

    files: dict[str, Path] = {}
    for top in _top_level_names(dist, modules):
        try:
            spec = find_spec(top)
        except (ImportError, ValueError):
            spec = None
        if spec is None:
            continue
        if spec.submodule_search_locations:
            for folder in map(Path, spec.submodule_search_locations):
                for f in folder.rglob("*"):
                    if f.is_file() and "__pycache__" not in f.parts:
                        files[f"{top}/{f.relative_to(folder).as_posix()}"] = f
        elif spec.origin and Path(spec.origin).is_file():
            files[Path(spec.origin).name] = Path(spec.origin)
    h = hashlib.sha256()
    for rel in sorted(files):
        h.update(rel.encode() + b"\0" + hashlib.sha256(files[rel].read_bytes()).digest())
    return h.hexdigest()
