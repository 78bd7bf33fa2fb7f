"""Expanding a competition into trials, each with the identity its record is keyed by.

A record's key is the sha256 of its canonical identity: competition name and
version, track, suite name, version and content hash, world index and repeat,
the entry (name, plugin, plugin version) and every setting of the trial
(strategy and manager with options, stop rule, features, seed).  Change any of
them — a new plugin release, a re-generated suite — and the trial is new.
"""

from __future__ import annotations

import hashlib
import json
from typing import Any

from ..competitions import Competition, Task, trial_seed
from ..competitions.validate import RegistryCatalog, resolve_entries, track_kind
from ..plugins import Registry
from ..protocols import TrialSpec


def _key(ident: dict[str, Any]) -> str:
    return hashlib.sha256(json.dumps(ident, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


def plan(comp: Competition, reg: Registry, tracks: list[str] | None = None,
         entries: list[str] | None = None) -> list[Task]:
    tasks: list[Task] = []
    by_track = resolve_entries(comp, RegistryCatalog(reg))
    for track in comp.tracks:
        if tracks and track.name not in tracks:
            continue
        chosen = [reg.get(track_kind(track), n) for n in by_track[track.name]]
        if entries:
            chosen = [e for e in chosen if e.name in entries]
        for sp in track.suites:
            suite = reg.get("suite", sp.suite).create()
            count = len(suite) if sp.worlds is None else min(sp.worlds, len(suite))
            for i in range(count):
                for rep in range(sp.repeats):
                    seed = trial_seed(comp.seed, sp.suite, i, rep)
                    for e in chosen:
                        if e.kind == "strategy":
                            s_name, s_opts = e.name, {}
                            m_name, m_opts = track.manager, dict(track.manager_options)
                        else:
                            s_name, s_opts = track.strategy, dict(track.strategy_options)
                            m_name, m_opts = e.name, {}
                        ident = {
                            "competition": comp.name, "competition_version": comp.version, "track": track.name,
                            "suite": sp.suite, "suite_version": suite.version, "suite_hash": suite.sha256,
                            "world": i, "repeat": rep, "entry": e.name, "plugin": e.plugin,
                            "plugin_version": e.version, "strategy": s_name, "strategy_options": s_opts,
                            "manager": m_name, "manager_options": m_opts, "stop": track.stop,
                            "features": None if track.features is None else track.features.model_dump(),
                            "seed": seed,
                        }
                        spec = TrialSpec(world=f"{sp.suite}:{i}", strategy=s_name, strategy_options=s_opts,
                                         manager=m_name, manager_options=m_opts, stop=track.stop,
                                         features=track.features, seed=seed)
                        tasks.append(Task(key=_key(ident), ident=ident, spec=spec))
    return tasks
