"""Competitions: versioned pydantic files shipped in the package.

A competition names its tracks; each track runs the entries it lists
(``entries``) of one kind against fixed suites, with everything else held fixed:

* ``strategies`` — the listed strategies with the reference manager;
* ``managers`` — the listed managers (default options) with one strategy
  (LBE p = 0.99); memory matters most here.

Entries are explicit: installing a package enrols nothing.  A track without
``entries`` runs the built-in entries of its kind; ``compete --entry NAME``
runs the named entries instead and ``--all-installed`` every installed one
(the plugin author's local loop).

Trials are the first ``worlds`` worlds of each suite times ``repeats`` seeds.
Trial seeds are common to all entries of a track (common random numbers): the
seed of world ``i``, repeat ``k`` of suite ``s`` is drawn from
``SeedSequence([competition seed, crc32(s), i, k])``.
"""

from __future__ import annotations

import json
import zlib
from importlib import resources
from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from ..errors import OptionError
from ..protocols import FeatureSettings, TrialSpec


class SuitePlan(BaseModel):
    model_config = ConfigDict(extra="forbid")
    suite: str
    worlds: int | None = Field(None, ge=1, description="the first K worlds (all when null)")
    repeats: int = Field(1, ge=1, description="seeds per world")


class Track(BaseModel):
    model_config = ConfigDict(extra="forbid")
    name: Literal["strategies", "managers", "halting"]
    suites: list[SuitePlan]
    strategy: str = "lbe"
    strategy_options: dict[str, Any] = Field(default_factory=lambda: {"p": 0.99})
    manager: str = "hma"
    manager_options: dict[str, Any] = Field(default_factory=lambda: {"n": 100})
    stop: str = "cover:20000"
    features: FeatureSettings | None = None
    exclude: list[str] = Field(default_factory=list, description="entry names left out of this track")
    entries: list[str] | None = Field(None, description="the entries this track runs (strategies, or managers in "
                                      "the managers track); null: the built-in ones, never an installed plugin "
                                      "unless named here, by --entry or by --all-installed")


class Competition(BaseModel):
    model_config = ConfigDict(extra="forbid")
    name: str
    version: str
    description: str
    seed: int = Field(ge=0)
    time_limit_s: float = Field(120.0, gt=0)
    step_time_limit_s: float | None = Field(None, gt=0, description="wall time per step (the referee waits no "
                                            "longer for one action); null: the trial's limit")
    memory_mb: int = Field(2048, ge=64)
    tracks: list[Track]


def trial_seed(base: int, suite: str, world: int, repeat: int) -> int:
    ss = np.random.SeedSequence([base, zlib.crc32(suite.encode()), world, repeat])
    return int(ss.generate_state(1)[0])


def shipped_names() -> list[str]:
    folder = resources.files(__package__)
    return sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith(".json"))


def load_competition(name_or_path: str) -> Competition:
    p = Path(name_or_path)
    if p.suffix == ".json" and p.is_file():
        text, source = p.read_text(), str(p)
    elif name_or_path in shipped_names():
        text = resources.files(__package__).joinpath(f"{name_or_path}.json").read_text()
        source = f"competition {name_or_path!r}"
    else:
        raise OptionError(f"unknown competition {name_or_path!r}; shipped: {', '.join(shipped_names())}, "
                          "or give a .json file")
    try:
        return Competition.model_validate(json.loads(text))
    except json.JSONDecodeError as exc:
        raise OptionError(f"{source}: not valid JSON: {exc.msg} (line {exc.lineno})") from None
    except ValidationError as exc:
        err = exc.errors()[0]
        raise OptionError(f"{source}: {'.'.join(map(str, err['loc']))}: {err['msg']}") from None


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


__all__ = ["Competition", "SuitePlan", "Task", "Track", "load_competition", "shipped_names", "trial_seed"]
