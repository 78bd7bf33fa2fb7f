"""Resolving a loaded competition against the installed entries, before anything runs.

:func:`~topobench.competitions.load_competition` checks what a file says on its
own (structure, strict types, bounds, stop rules, names).  What it *refers to*
is checked here: every suite, strategy and manager name, every option value
(with the ``planar`` a declared-planar suite adds), every suite declared planar
against its worlds, ``--track`` and ``--entry``, and the number of trials — so a competition with
an unknown manager or ``n=-1`` fails with one line and exit status 2 instead of
running every trial as ``error`` and writing a board.

The installed entries are seen through an :class:`EntryCatalog` — names,
suite sizes and an option check, as data — not through plugin objects, so the
same resolution runs on whatever discovery step lists the entries (today the
in-process :class:`~topobench.plugins.Registry`, via :class:`RegistryCatalog`).
:func:`resolve_entries` (which entries each track runs) is the one function a
change to how tracks name their entries replaces.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

from ..errors import OptionError, clip
from ..options import build_options
from . import Competition, SuitePlan, Track, Variant, knowledge_options

#: most trials one ``compete`` may plan (entries x worlds x repeats, summed over tracks)
MAX_TRIALS = 1_000_000


class EntryCatalog(Protocol):
    """What resolution needs to know about the installed entries."""

    def names(self, kind: str) -> list[str]:
        """The registered names of ``kind`` (``strategy``, ``manager``, ``suite``), sorted."""
        ...

    def builtin_names(self, kind: str) -> list[str]:
        """The names of ``kind`` that topobench itself ships, sorted."""
        ...

    def suite_size(self, name: str) -> int:
        """How many worlds suite ``name`` holds."""
        ...

    def suite_planarity(self, name: str) -> tuple[bool, ...]:
        """Per world of suite ``name``: whether its rotation system is planar."""
        ...

    def option_names(self, kind: str, name: str) -> list[str]:
        """The option keys entry ``name`` of ``kind`` accepts."""
        ...

    def check_options(self, kind: str, name: str, values: dict[str, Any], where: str) -> None:
        """Raise :class:`OptionError` (naming ``where``) unless ``values`` are valid
        options of entry ``name``, with JSON's strict types."""
        ...


@dataclass(frozen=True)
class RegistryCatalog:
    """An :class:`EntryCatalog` over an in-process registry."""

    reg: Any

    def names(self, kind: str) -> list[str]:
        return list(self.reg.names(kind))

    def builtin_names(self, kind: str) -> list[str]:
        from ..plugins import BUILTIN

        return [n for n in self.reg.names(kind) if self.reg.get(kind, n).plugin == BUILTIN]

    def suite_size(self, name: str) -> int:
        return len(self.reg.get("suite", name).create())

    def suite_planarity(self, name: str) -> tuple[bool, ...]:
        from ..suites import planarity

        return planarity(self.reg.get("suite", name).create())

    def option_names(self, kind: str, name: str) -> list[str]:
        return list(self.reg.get(kind, name).options.model_fields)

    def check_options(self, kind: str, name: str, values: dict[str, Any], where: str) -> None:
        entry = self.reg.get(kind, name)
        build_options(entry.options, values, f"{where}: {kind} {name!r}", strict=True)


def _known(catalog: EntryCatalog, kind: str, name: str, where: str) -> None:
    names = catalog.names(kind)
    if name not in names:
        raise OptionError(f"{where}: unknown {kind} {clip(name)}; registered: {', '.join(names) or '(none)'}")


def track_kind(track: Track) -> str:
    """The kind of entry a track compares (the other one is held fixed)."""
    return "manager" if track.name == "managers" else "strategy"


def resolve_entries(comp: Competition, catalog: EntryCatalog, entries: list[str] | None = None,
                    all_installed: bool = False, only: bool = False) -> dict[str, list[Variant]]:
    """Track name -> the variants (rows) it runs.

    The track's own: its ``entries`` list (grids expanded), else the built-in
    entries of its kind — never a plugin nobody named.  ``entries``
    (``--entry``) of the track's kind are added to those (a name the track lists
    keeps the track's variants of it, else runs with its defaults), or with
    ``only`` replace them; ``all_installed`` adds every installed entry.
    Excluded names are left out; every excluded or listed name must exist."""
    out = {}
    for track in comp.tracks:
        kind = track_kind(track)
        where = f"competition {comp.name!r}, track {track.name!r}"
        for name in track.exclude:
            _known(catalog, kind, name, f"{where}, exclude")
        own = track.variants() if track.entries is not None else [Variant.of(n) for n in catalog.builtin_names(kind)]
        for v in own:
            _known(catalog, kind, v.name, f"{where}, entries")
        named = [n for n in entries or [] if n in catalog.names(kind)]
        if all_installed:
            named += catalog.names(kind)
        added = [v for n in named for v in ([w for w in own if w.name == n] or [Variant.of(n)])]
        chosen = added if only else own + added
        out[track.name] = [v for v in dict.fromkeys(chosen) if v.name not in track.exclude]
    return out


def _check_planar(where: str, sp: SuitePlan, count: int, catalog: EntryCatalog) -> None:
    """A suite declared planar must be: each of the ``count`` planned worlds."""
    if not sp.planar:
        return
    bad = [i for i, flat in enumerate(catalog.suite_planarity(sp.suite)[:count]) if not flat]
    if bad:
        raise OptionError(f"{where}: suite {sp.suite!r} is declared planar, but its world {bad[0]} is not (its "
                          "rotation system has positive genus)")


def _check_managers(where: str, sp: SuitePlan, managers: list[tuple[str, dict[str, Any]]],
                    catalog: EntryCatalog) -> None:
    """The options each manager runs with on ``sp``'s suite: valid, and ``planar=true``
    only where the competition declares the suite planar."""
    for name, options in managers:
        values = knowledge_options(options, sp, catalog.option_names("manager", name))
        if values.get("planar") is True and not sp.planar:
            raise OptionError(f"{where}: manager {name!r} would run with planar=true on suite {sp.suite!r}, which "
                              "the competition does not declare planar (set \"planar\": true on the suite if "
                              "every world of it is)")
        if values != options:
            catalog.check_options("manager", name, values, f"{where}, suite {sp.suite!r}")


def _check_track(comp: Competition, track: Track, catalog: EntryCatalog, entries: list[Variant]) -> int:
    """Check one track's fixed entries, options and suites (``entries``: the
    variants it runs, each with its options); its worlds x repeats."""
    where = f"competition {comp.name!r}, track {track.name!r}"
    for v in entries:
        if v.options:
            catalog.check_options(track_kind(track), v.name, v.options, f"{where}, entry {v.label!r}")
    for kind, name, values in (("strategy", track.strategy, track.strategy_options),
                               ("manager", track.manager, track.manager_options)):
        if kind == track_kind(track):
            continue  # the compared kind: each entry runs with its default options
        _known(catalog, kind, name, where)
        catalog.check_options(kind, name, values, where)
    managers = ([(v.name, v.options) for v in entries] if track_kind(track) == "manager"
                else [(track.manager, dict(track.manager_options))])
    runs = 0
    for sp in track.suites:
        _known(catalog, "suite", sp.suite, where)
        size = catalog.suite_size(sp.suite)
        if sp.worlds is not None and sp.worlds > size:
            raise OptionError(f"{where}: suite {sp.suite!r} has {size} worlds, fewer than the {sp.worlds} asked for")
        count = size if sp.worlds is None else sp.worlds
        _check_planar(where, sp, count, catalog)
        _check_managers(where, sp, managers, catalog)
        runs += count * sp.repeats
    return runs


def check_competition(comp: Competition, catalog: EntryCatalog, tracks: list[str] | None = None,
                      entries: list[str] | None = None, all_installed: bool = False, only: bool = False) -> int:
    """Resolve and validate everything ``comp`` names, restricted to ``tracks``
    when given, with ``entries`` (``--entry``; each must name something that would
    run) added or, with ``only``, alone.  Returns the number of trials; raises
    :class:`OptionError`."""
    if only and not entries:
        raise OptionError("--only runs the --entry entries alone: name at least one with --entry")
    known_tracks = [t.name for t in comp.tracks]
    for name in tracks or []:
        if name not in known_tracks:
            raise OptionError(f"--track {clip(name)}: competition {comp.name!r} has tracks {', '.join(known_tracks)}")
    chosen = [t for t in comp.tracks if not tracks or t.name in tracks]
    by_track = resolve_entries(comp, catalog, entries, all_installed, only)
    kinds = sorted({track_kind(t) for t in chosen})
    for name in entries or []:
        if not any(name in catalog.names(k) for k in kinds):
            run = ", ".join(t.name for t in chosen)
            installed = sorted({n for k in kinds for n in catalog.names(k)})
            raise OptionError(f"--entry {clip(name)} is not an installed {' or '.join(kinds)} of the tracks run "
                              f"({run}); installed: {', '.join(installed) or '(none)'}")
    total = 0
    for track in chosen:
        runs = _check_track(comp, track, catalog, by_track[track.name])
        total += runs * len(by_track[track.name])
    if total > MAX_TRIALS:
        raise OptionError(f"competition {comp.name!r} plans {total} trials, over the limit of {MAX_TRIALS} "
                          "(MAX_TRIALS); lower worlds or repeats")
    return total

