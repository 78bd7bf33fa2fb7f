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
``entries`` runs the built-in entries of its kind.  ``compete --entry NAME``
adds the named entries to every track of their kind, beside the track's own
(the baselines, so the board compares; those already in the results file are
not rerun), and ``--only`` runs the named ones alone; ``--all-installed`` adds
every installed one (the plugin author's local loop).

**Options and grids.**  An entry is a name (its default options) or an object
``{"name": "lbe", "options": {...}, "grid": {"p": [0.9, 0.99]}}``: one variant
per combination of the grid's values (with ``options`` in each), each its own
row, labelled ``lbe[p=0.9]`` (:func:`variant_label`: the options sorted by
key).  A variant with no options is labelled by its bare name, so a plain
entry keeps its record keys.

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

import itertools
import json
import zlib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from collections.abc import Collection
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import (BaseModel, ConfigDict, Discriminator, Field, Tag, ValidationError, field_validator,
                      model_validator)

from ..errors import OptionError
from ..jsonio import first_error, parse_json, read_text
from ..names import LABEL_RULE, Name, is_label
from ..protocols import MAX_SEED, FeatureSettings, TrialSpec
from ..stop import parse_stop

#: most seeds per world in one suite plan
MAX_REPEATS = 1000
#: most variants one grid entry expands to
MAX_VARIANTS = 256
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


def variant_label(name: str, options: dict[str, Any]) -> str:
    """The row name of ``name`` run with ``options``: ``name`` alone when there are
    none, else ``name[k=v,...]`` with the keys sorted and non-string values as JSON."""
    if not options:
        return name
    parts = [f"{k}={v if isinstance(v, str) else json.dumps(v, separators=(',', ':'))}"
             for k, v in sorted(options.items())]
    return f"{name}[{','.join(parts)}]"


def entry_name(label: str) -> str:
    """The registered entry a row label names (``lbe[p=0.9]`` -> ``lbe``)."""
    return label.split("[", 1)[0]


@dataclass(frozen=True)
class Variant:
    """One row of a track: an entry with the options it runs with."""

    name: str
    options_json: str = "{}"  #: the options as canonical JSON (hashable, immutable)

    @staticmethod
    def of(name: str, options: dict[str, Any] | None = None) -> "Variant":
        return Variant(name, json.dumps(options or {}, sort_keys=True, separators=(",", ":")))

    @property
    def options(self) -> dict[str, Any]:
        return json.loads(self.options_json)

    @property
    def label(self) -> str:
        return variant_label(self.name, self.options)


class EntrySpec(BaseModel):
    """An entry with options, or with a grid of them (one variant per combination)."""

    model_config = ConfigDict(extra="forbid")
    name: Name
    options: dict[str, Any] = Field(default_factory=dict, description="options every variant runs with")
    grid: dict[str, list[Any]] = Field(default_factory=dict, description="option -> the values to run, one "
                                       "variant per combination (each its own row, e.g. lbe[p=0.9])")

    @model_validator(mode="after")
    def _grid(self) -> "EntrySpec":
        for key, value in [*self.options.items(), *((k, v) for k, vs in self.grid.items() for v in vs)]:
            if value is not None and not isinstance(value, (bool, int, float, str)):
                raise ValueError(f"entry {self.name!r}: option {key!r} must be a number, true/false, null or a word "
                                 f"in a competition file (it names the row), not {type(value).__name__}")
        both = sorted(set(self.options) & set(self.grid))
        if both:
            raise ValueError(f"entry {self.name!r}: option {both[0]!r} is both fixed and in the grid")
        count = 1
        for key, values in self.grid.items():
            if not values:
                raise ValueError(f"entry {self.name!r}: the grid of {key!r} is empty")
            canon = [json.dumps(v, sort_keys=True) for v in values]
            if len(set(canon)) != len(canon):
                raise ValueError(f"entry {self.name!r}: the grid of {key!r} lists a value twice")
            count *= len(values)
        if count > MAX_VARIANTS:
            raise ValueError(f"entry {self.name!r}: its grid has {count} combinations, over {MAX_VARIANTS}")
        for v in self.variants():
            if not is_label(v.label):
                raise ValueError(f"entry {self.name!r}: its row {v.label!r} is not a label ({LABEL_RULE})")
        return self

    def variants(self) -> list[Variant]:
        keys = sorted(self.grid)
        return [Variant.of(self.name, {**self.options, **dict(zip(keys, combo, strict=True))})
                for combo in itertools.product(*(self.grid[k] for k in keys))]


#: an ``entries`` item: a name, or an object (told apart by type, so a bad object's
#: error is the object's own, not "Input should be a valid string")
EntryItem = Annotated[
    Annotated[Name, Tag("name")] | Annotated[EntrySpec, Tag("object")],
    Discriminator(lambda v: "name" if isinstance(v, str) else "object"),
]


def variants_of(entry: str | EntrySpec) -> list[Variant]:
    """The variants a track's ``entries`` item stands for."""
    return [Variant.of(entry)] if isinstance(entry, str) else entry.variants()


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
    entries: list[EntryItem] | None = Field(
        None, description="the entries this track runs (strategies, or managers in the managers track), each a name "
        "or {name, options, grid}; null: the built-in ones, never an installed plugin unless named here, by --entry "
        "or by --all-installed")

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
        _unique([v.label for e in self.entries or [] for v in variants_of(e)], "entry")
        return self

    def variants(self) -> list[Variant]:
        """The rows the track's own ``entries`` list stands for, in its order."""
        return [v for e in self.entries or [] for v in variants_of(e)]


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


__all__ = ["Competition", "EntrySpec", "SuitePlan", "Task", "Track", "Variant", "entry_name", "knowledge_options",
           "load_competition", "shipped_names", "trial_seed", "variant_label", "variants_of"]
