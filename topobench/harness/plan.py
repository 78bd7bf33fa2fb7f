"""Expanding a competition into trials, each with the identity its record is keyed by.

A record's key is the sha256 of its canonical identity: competition name and
version, track, suite name, version and content hash, world index and repeat,
the entry (name, plugin, plugin version, distribution and the content hash
of its installed files), the content hash of every distribution whose code the
trial runs (the entry's, its fixed counterpart's, topobench's own: harness and
scorer), and every setting of the trial (strategy and manager with options,
stop rule, features, seed).  Change any of them — a new plugin release, an
edited plugin file, a re-generated suite — and the trial is new, so changed
code never reuses stale results.  The hashes come from the catalog
(:mod:`.catalog`), read from the files on disk, never from plugin code.
"""

from __future__ import annotations

import hashlib
import json
from typing import Any

from ..competitions import Competition, Task, knowledge_options, trial_seed
from ..competitions.validate import resolve_entries, track_kind
from ..plugins import BUILTIN
from .catalog import Catalog, CatalogEntries, referee_registry
from ..protocols import TrialSpec


def _key(ident: dict[str, Any]) -> str:
    return hashlib.sha256(json.dumps(ident, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


def validation_requests(comp: Competition) -> list[tuple[str, str, dict[str, Any]]]:
    """The option dicts a plan may use, for the plugins' discovery to validate: the
    fixed entries' options, and with ``planar=true`` added where a suite is declared
    planar (for every manager of a managers track: any might have the option)."""
    out: list[tuple[str, str, dict[str, Any]]] = []
    for track in comp.tracks:
        planar = any(sp.planar for sp in track.suites)
        kind = track_kind(track)
        for v in track.variants():  # the options of every listed variant (a grid's combinations)
            if v.options:
                out.append((kind, v.name, v.options))
                if planar and kind == "manager" and "planar" not in v.options:
                    out.append((kind, v.name, {**v.options, "planar": True}))
        if track.name == "managers":
            out.append(("strategy", track.strategy, dict(track.strategy_options)))
            if planar:
                out.append(("manager", "*", {"planar": True}))
        else:
            out.append(("manager", track.manager, dict(track.manager_options)))
            if planar and "planar" not in track.manager_options:
                out.append(("manager", track.manager, {**track.manager_options, "planar": True}))
    return out


def plan(comp: Competition, cat: Catalog, tracks: list[str] | None = None,
         entries: list[str] | None = None, all_installed: bool = False, only: bool = False) -> list[Task]:
    """The trials of ``comp`` (restricted to ``tracks`` and ``entries``), each keyed
    by its identity; the entries resolved as
    :func:`~topobench.competitions.validate.resolve_entries` says."""
    reg = referee_registry(cat)
    tasks: list[Task] = []
    by_track = resolve_entries(comp, CatalogEntries(cat), entries, all_installed, only)
    for track in comp.tracks:
        if tracks and track.name not in tracks:
            continue
        chosen = [(v, cat.get(track_kind(track), v.name)) for v in by_track[track.name]]
        fixed_kind = "strategy" if track.name == "managers" else "manager"
        fixed_name = track.strategy if fixed_kind == "strategy" else track.manager
        fixed_opts = dict(track.strategy_options if fixed_kind == "strategy" else track.manager_options)
        fixed = cat.get(fixed_kind, fixed_name)
        cat.check_options(fixed_kind, fixed_name, fixed_opts)
        for v, e in chosen:
            cat.check_options(e.kind, e.name, v.options)
        for sp in track.suites:
            # the options each manager runs with on this suite: planar=true added where it is declared planar
            m_opts_of = {v.label: (m, knowledge_options(opts, sp, cat.option_names("manager", m)))
                         for v, m, opts in ([(v, fixed_name, fixed_opts) for v, _ in chosen] if fixed_kind == "manager"
                                            else [(v, v.name, v.options) for v, _ in chosen])}
            for m, opts in m_opts_of.values():
                cat.check_options("manager", m, opts)
            suite = reg.get("suite", sp.suite).create()
            count = len(suite) if sp.worlds is None else min(sp.worlds, len(suite))
            for i in range(count):
                for rep in range(sp.repeats):
                    seed = trial_seed(comp.seed, sp.suite, i, rep)
                    for v, e in chosen:
                        s_name, s_opts = (e.name, v.options) if e.kind == "strategy" else (track.strategy, fixed_opts)
                        m_name, m_opts = m_opts_of[v.label]
                        plugins = cat.plugins_for(s_name, m_name)
                        ident = {
                            "competition": comp.name, "competition_version": comp.version, "track": track.name,
                            "suite": sp.suite, "suite_version": suite.version, "suite_hash": suite.sha256,
                            "world": i, "repeat": rep, "entry": v.label, "plugin": e.plugin,
                            "plugin_version": e.version, "distribution": e.dist.name, "content_hash": e.dist.content_hash,
                            "code": {d.name: d.content_hash for d in (e.dist, fixed.dist, cat.dists[BUILTIN])},
                            "strategy": s_name, "strategy_options": s_opts,
                            "manager": m_name, "manager_options": m_opts, "stop": track.stop,
                            "features": None if track.features is None else track.features.model_dump(),
                            "seed": seed,
                        }
                        spec = TrialSpec(world=f"{sp.suite}:{i}", strategy=s_name, strategy_options=s_opts,
                                         manager=m_name, manager_options=m_opts, stop=track.stop,
                                         features=track.features, seed=seed)
                        tasks.append(Task(key=_key(ident), ident=ident, spec=spec,
                                          plugins=cat.fingerprints(plugins)))
    return tasks
