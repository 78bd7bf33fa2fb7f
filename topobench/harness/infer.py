"""Offline inference over a recorded observation log (``topobench infer``).

``--double`` is the paper's offline variant (§IV-C): run HMA with N = 1, 2, 4,
... on the whole log until the returned set holds at least one closed model
(or the set survives and N reaches ``max_n``).  An exhausted run also doubles.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from ..errors import LogError, OptionError
from ..jsonio import first_error, parse_json, read_text
from ..plugins import Registry, registry
from ..protocols import ObservationLog

DEFAULT_MAX_N = 1 << 16


def parse_log(text: str, source: str) -> ObservationLog:
    """Parse and check a log: JSON, schema, one more observation than actions,
    every action in range for the degree it was taken at."""
    raw = parse_json(text, f"log {source}", LogError)
    try:
        log = ObservationLog.model_validate(raw)
    except ValidationError as exc:
        raise LogError(f"log {source}: {first_error(exc)}") from None
    n_obs, n_act = len(log.observations), len(log.actions)
    if n_obs != n_act + 1:
        raise LogError(f"log {source}: {n_obs} observations and {n_act} actions; a log has one more observation "
                       "than actions")
    for t, (a, o) in enumerate(zip(log.actions, log.observations)):
        if not 0 <= a < o.degree:
            raise LogError(f"log {source}: action {a} at step {t} is out of range for degree {o.degree} "
                           f"(valid 0..{o.degree - 1})")
    m = {len(o.features) for o in log.observations if o.features is not None}
    if len(m) > 1:
        raise LogError(f"log {source}: feature vectors of different lengths {sorted(m)}")
    bare = [t for t, o in enumerate(log.observations) if o.features is None]
    if m and bare:
        raise LogError(f"log {source}: observation {bare[0]} has no feature vector but others have; "
                       "a log has features at every observation or at none")
    return log


def read_log(path: str | Path) -> ObservationLog:
    p = Path(path)
    return parse_log(read_text(p, LogError, "log"), str(p))


def write_log(log: ObservationLog, path: str | Path) -> None:
    try:
        Path(path).write_text(log.model_dump_json(indent=None) + "\n")
    except OSError as exc:
        raise LogError(f"cannot write the log to {path}: {exc.strerror or exc}") from None


@dataclass
class InferResult:
    manager: Any
    n: int | None
    attempts: list[int]

    def to_json(self, top: int | None = None) -> dict[str, Any]:
        """The ``infer --json`` document (docs/formats.md); ``planar_pruned`` (per level, the
        candidates the planar option dropped) only from managers that count them."""
        m = self.manager
        pruned = getattr(m, "planar_pruned", None)
        return {"level_sizes": list(m.level_sizes), "n": self.n, "status": m.status, "wall_s": m.wall_s,
                "attempts": self.attempts, **({} if pruned is None else {"planar_pruned": list(pruned)}),
                "hypotheses": m.ranked(top)}


def _run(entry: Any, options: Any, log: ObservationLog) -> Any:
    """The manager over the whole log: a built-in one in one go (``TreeManager.run_log``), any other
    observation by observation."""
    from ..mapping.managers import TreeManager

    mgr = entry.create(options)
    if isinstance(mgr, TreeManager):
        mgr.run_log(log.observations, log.actions)
        return mgr
    mgr.start(log.observations[0])
    for a, o in zip(log.actions, log.observations[1:]):
        mgr.update(a, o)
    return mgr


def infer(log: ObservationLog, manager: str = "hma", options: dict[str, Any] | None = None, n: int | None = None,
          double: bool = False, max_n: int = DEFAULT_MAX_N, reg: Registry | None = None) -> InferResult:
    reg = reg or registry()
    entry = reg.get("manager", manager)
    values = dict(options or {})
    has_n = "n" in entry.options.model_fields
    if (n is not None or double) and not has_n:
        raise OptionError(f"manager {manager!r} has no n option; -n and --double need a top-N manager such as hma")
    if n is not None:
        values["n"] = n
    if not double:
        opts = entry.make_options(values)
        return InferResult(_run(entry, opts, log), getattr(opts, "n", None), [])
    attempts: list[int] = []
    k = 1
    total_wall = 0.0
    while True:
        values["n"] = k
        opts = entry.make_options(values)
        mgr = _run(entry, opts, log)
        total_wall += mgr.wall_s
        attempts.append(k)
        if mgr.status == "ok" and any(h["closed"] for h in mgr.ranked()):
            break
        if k >= max_n:
            break
        k *= 2
    mgr.wall_s = total_wall
    return InferResult(mgr, k, attempts)
