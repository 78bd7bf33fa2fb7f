"""The results line: what one line of a results file (``results/*.jsonl``) holds.

``compete`` and ``reproduce`` append one JSON object per finished trial
(:mod:`.store`).  Both carry the record's ``key`` (the sha256 of the rest of
its identity, see :mod:`.plan`) and the trial's ``result``; they differ in the
identity: a competition names its track, suite and entry, an experiment of
``topobench reproduce`` its name, labels and the whole trial spec.

These models are the documentation of that format (``topobench schema
result``) and what tests check the records written and committed against; the
store itself reads lines as plain JSON, so a line from an older release with
fewer result fields still loads.
"""

from __future__ import annotations

from typing import Any

from pydantic import BaseModel, ConfigDict, Field, RootModel

from ..protocols import FeatureSettings, TrialResult, TrialSpec


class RecordedResult(TrialResult):
    """A trial's result as an isolated trial process reports it."""

    peak_rss: int | None = Field(None, description="peak resident memory of the trial process in bytes "
                                                    "(None when the process died before reporting)")


class CompetitionRecord(BaseModel):
    """One trial of ``topobench compete``."""

    model_config = ConfigDict(extra="forbid")

    key: str = Field(description="sha256 of the canonical JSON of every other field but result")
    competition: str
    competition_version: str
    track: str
    suite: str
    suite_version: str
    suite_hash: str = Field(description="sha256 of the suite's content (topobench suites)")
    world: int = Field(ge=0, description="index of the world in the suite")
    repeat: int = Field(ge=0, description="which of the track's seeds per world")
    entry: str = Field(description="the strategy (or, in the managers track, the manager) ranked, as its row "
                       "label: its name, or name[k=v,...] for a variant of a grid entry run with those options")
    plugin: str
    plugin_version: str
    distribution: str | None = Field(None, description="the installed distribution the entry comes from "
                                     "(absent in results written before entries were pinned)")
    content_hash: str | None = Field(None, description="sha256 over the entry's installed files (part of the key)")
    code: dict[str, str] | None = Field(None, description="distribution -> content hash of every distribution the "
                                        "trial runs (the entry's, its fixed counterpart's, topobench's)")
    strategy: str
    strategy_options: dict[str, Any]
    manager: str
    manager_options: dict[str, Any]
    stop: str
    features: FeatureSettings | None
    seed: int = Field(ge=0)
    result: RecordedResult


class ReproduceRecord(BaseModel):
    """One trial of ``topobench reproduce``."""

    model_config = ConfigDict(extra="forbid")

    key: str = Field(description="sha256 of the canonical JSON of every other field but result")
    experiment: str
    quick: bool
    labels: dict[str, Any] = Field(description="the values the experiment's report groups this trial by")
    spec: TrialSpec
    topobench: str = Field(description="the topobench version that ran it")
    result: RecordedResult


class ResultLine(RootModel[CompetitionRecord | ReproduceRecord]):
    """One line of a results file."""


__all__ = ["CompetitionRecord", "RecordedResult", "ReproduceRecord", "ResultLine"]
