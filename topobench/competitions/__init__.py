"""Competitions: versioned pydantic files shipped in the package.

A competition names its tracks; each track runs the entries it lists
(``entries``) of one kind against fixed suites, with everything else held fixed:

* ``strategies`` — the listed strategies with the reference manager;
* ``managers`` — the listed managers (default options) with one strategy
  (LBE p = 0.99); memory matters most here;
* ``halting`` — the listed strategies under a ``halt`` stop rule, scored only
  when they halt before the cap.

``rank_by`` is the measure the board ranks by (see :mod:`topobench.leaderboard`):
``solved``, the paper's, or ``top_equivalent``, which stays meaningful on worlds
a smaller map explains exactly.  It changes no trial, so it is not part of a
record's key.

Entries are explicit: installing a package enrols nothing.  A track without
``entries`` runs the built-in entries of its kind; ``compete --entry NAME``
runs the named entries instead and ``--all-installed`` every installed one
(the plugin author's local loop).

**Public knowledge.**  A suite plan may declare ``"planar": true``: every world
of the suite is planar (its rotation system has genus 0), which the suite's
manifest records and validation checks against each planned world.  A manager
whose options include ``planar`` then runs with ``planar=true`` on that suite
(unless the track sets ``planar`` itself); that option is part of the trial's
record and key, and the board marks the entries that used it.  A manager never
runs with ``planar=true`` on a suite the competition does not declare planar.

Trials are the first ``worlds`` worlds of each suite times ``repeats`` seeds.
Trial seeds are common to all entries of a track (common random numbers): the
seed of world ``i``, repeat ``k`` of suite ``s`` is drawn from
``SeedSequence([competition seed, crc32(s), i, k])``.
"""

from __future__ import annotations

import zlib
from importlib import resources
from pathlib import Path
from collections.abc import Collection
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from ..errors import OptionError
from ..jsonio import first_error, parse_json, read_text
from ..names import Name
from ..protocols import MAX_SEED, FeatureSettings, TrialSpec
from ..stop import parse_stop

#: most seeds per world in one suite plan
MAX_REPEATS = 1000
#: longest per-trial time limit, in seconds (a day)
MAX_TIME_LIMIT_S = 86_400.0
#: largest per-trial memory limit, in MB (1 TiB)
MAX_MEMORY_MB = 1 << 20


def _unique(values: list[str], what: str) -> list[str]:
    dup = sorted({v for v in values if values.count(v) > 1})
    if dup:
        raise ValueError(f"{what} {dup[0]!r} is listed twice")
    return values


class SuitePlan(BaseModel):
    model_config = ConfigDict(extra="forbid")
    suite: Name
    worlds: int | None = Field(None, ge=1, description="the first K worlds (all when null); at most the suite's size")
    repeats: int = Field(1, ge=1, le=MAX_REPEATS, description="seeds per world")
    planar: bool = Field(False, description="public knowledge: every world of the suite is planar (genus 0), so "
                         "managers with a planar option run with planar=true on it; checked against the worlds")


def knowledge_options(options: dict[str, Any], plan: SuitePlan, option_names: Collection[str]) -> dict[str, Any]:
    """The manager options a trial on ``plan``'s suite runs with: ``options`` plus
    ``planar=true`` when the competition declares the suite planar and the manager
    has a ``planar`` option that the track does not set itself."""
    if plan.planar and "planar" in option_names and "planar" not in options:
        return {**options, "planar": True}
    return dict(options)


class Track(BaseModel):
    model_config = ConfigDict(extra="forbid")
    name: Literal["strategies", "managers", "halting"]
    suites: list[SuitePlan] = Field(min_length=1)
    strategy: Name = "lbe"
    strategy_options: dict[str, Any] = Field(default_factory=lambda: {"p": 0.99})
    manager: Name = "hma"
    manager_options: dict[str, Any] = Field(default_factory=lambda: {"n": 100})
    stop: str = "cover:20000"
    features: FeatureSettings | None = None
    exclude: list[Name] = Field(default_factory=list, description="entry names left out of this track")
    entries: list[Name] | None = Field(None, description="the entries this track runs (strategies, or managers in "
                                       "the managers track); null: the built-in ones, never an installed plugin "
                                       "unless named here, by --entry or by --all-installed")

    @field_validator("stop")
    @classmethod
    def _stop_rule(cls, v: str) -> str:
        try:
            parse_stop(v)
        except OptionError as exc:  # pydantic reports ValueErrors with their location
            raise ValueError(str(exc)) from None
        return v

    @model_validator(mode="after")
    def _no_repeats(self) -> "Track":
        _unique([p.suite for p in self.suites], "suite")
        _unique(self.exclude, "excluded entry")
        _unique(self.entries or [], "entry")
        return self


class Competition(BaseModel):
    """A competition file.  Loading checks its structure, bounds and stop rules;
    :func:`~topobench.competitions.validate.check_competition` then resolves its
    names against the installed entries, before anything runs."""

    model_config = ConfigDict(extra="forbid")
    name: Name
    version: Name
    description: str = Field(max_length=10_000)
    seed: int = Field(ge=0, le=MAX_SEED)
    time_limit_s: float = Field(120.0, gt=0, le=MAX_TIME_LIMIT_S)
    step_time_limit_s: float | None = Field(None, gt=0, le=MAX_TIME_LIMIT_S, description="wall time per step (the "
                                            "referee waits no longer for one action); null: the trial's limit")
    memory_mb: int = Field(2048, ge=64, le=MAX_MEMORY_MB)
    rank_by: Literal["solved", "top_equivalent"] = Field(
        "solved", description="the measure the board ranks by: solved (the truth held, the paper's) or "
                              "top_equivalent (the top map predicts every observation; see topobench.leaderboard)")
    tracks: list[Track] = Field(min_length=1)

    @model_validator(mode="after")
    def _tracks_once(self) -> "Competition":
        _unique([t.name for t in self.tracks], "track")
        return self


def trial_seed(base: int, suite: str, world: int, repeat: int) -> int:
    ss = np.random.SeedSequence([base, zlib.crc32(suite.encode()), world, repeat])
    return int(ss.generate_state(1)[0])


def shipped_names() -> list[str]:
    folder = resources.files(__package__)
    return sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith(".json"))


def load_competition(name_or_path: str) -> Competition:
    """A shipped competition by name, or a ``.json`` file: bounded JSON, strict
    types (``"1"`` is not a number), every bound and stop rule checked."""
    p = Path(name_or_path)
    if p.suffix == ".json" and p.exists():
        text, source = read_text(p, OptionError, "competition file"), str(p)
    elif name_or_path in shipped_names():
        text = resources.files(__package__).joinpath(f"{name_or_path}.json").read_text()
        source = f"competition {name_or_path!r}"
    else:
        raise OptionError(f"unknown competition {name_or_path!r}; shipped: {', '.join(shipped_names())}, "
                          "or give a .json file")
    raw = parse_json(text, source, OptionError)
    try:
        return Competition.model_validate(raw, strict=True)
    except ValidationError as exc:
        raise OptionError(f"{source}: {first_error(exc)}") from None


class Task(BaseModel):
    """One trial of a competition, with the identity its record is keyed by.

    ``kind`` names the function that runs it, as ``"module:function"`` taking the
    :class:`TrialSpec` and returning a :class:`TrialResult`; None (every
    competition trial) is :func:`topobench.harness.trial.run_trial`.  Experiments
    whose unit is not a plain trial (``topobench reproduce``'s Table I, Fig. 13,
    Table III) use it to run under the same isolation, executors and store.
    """

    model_config = ConfigDict(frozen=True)
    key: str
    ident: dict[str, Any]
    spec: TrialSpec
    kind: str | None = None
    #: the plugins (entry point names) whose code the trial's contestant loads, with
    #: the content hash each must have on the machine that runs it
    plugins: dict[str, str] = {}


__all__ = ["Competition", "SuitePlan", "Task", "Track", "knowledge_options", "load_competition", "shipped_names",
           "trial_seed"]
