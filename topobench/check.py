"""``topobench check``: conformance checks a plugin author runs before publishing.

Modelled on Gymnasium's ``check_env``.  For a strategy: it implements the
protocol; its options model forbids unknown keys and its defaults validate;
on every ``ci-tiny`` world and the ``hard-tree`` and ``hard-prism`` families
(degree-1 dead ends and all-equal degrees) it returns only valid actions or
HALT for ``STEPS`` steps, fed a real belief from an HMA manager; the same seed
gives the same actions twice, also after a second ``reset`` of the same
object; per-step time and any exception are reported.  For a manager: the
protocol; options; on the same worlds, under an LBE walk, it keeps at least
one hypothesis in the export format and gives the same ranked set twice.

Every walk is a refereed trial (:mod:`topobench.harness.referee`): the plugin
runs in a sandboxed contestant under the same limits as in a competition, so
a step that takes longer than ``STEP_TIMEOUT`` seconds (even a numba loop that
never returns to Python) is killed and reported as a hang, and a memory hog
meets the ``MEMORY_MB`` budget.  The options checks run in the plugin's
discovery process; nothing of the plugin runs in this one.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from .contestant import UNKNOWN_OPTION
from .errors import OptionError, TopobenchError
from .harness.catalog import Catalog, EntryInfo, referee_registry
from .harness.isolation import Limits
from .harness.referee import ContestantPool, Refereed, referee_walks
from .plugins import BUILTIN
from .protocols import TrialSpec
from .suites import load_builtin_suite

STEPS = 300
MANAGER_STEPS = 40
STEP_TIMEOUT = 5.0
MEMORY_MB = 2048
CHECK_SUITES = ("ci-tiny", "hard-tree", "hard-prism")
EXPORT_KEYS = {"vertices", "pending", "closed", "degrees", "edges", "pending_ports", "position", "theta"}


@dataclass
class Check:
    name: str
    ok: bool
    detail: str = ""


@dataclass
class Report:
    entry: str
    kind: str
    plugin: str
    checks: list[Check] = field(default_factory=list)
    step_us_mean: float = 0.0
    step_us_max: float = 0.0

    @property
    def ok(self) -> bool:
        return all(c.ok for c in self.checks)

    def add(self, name: str, ok: bool, detail: str = "") -> bool:
        self.checks.append(Check(name, ok, detail))
        return ok

    def timing(self, clocks: list[tuple[float, float, float]]) -> None:
        """Mean and max per call of the timed method, the max leaving out each
        walk's first call (a warm-up, not a step)."""
        calls = sum(c[0] for c in clocks)
        if calls:
            self.step_us_mean = 1e6 * sum(c[1] for c in clocks) / calls
            self.step_us_max = 1e6 * max(c[2] for c in clocks)

    def to_json(self) -> dict[str, Any]:
        return {"entry": self.entry, "kind": self.kind, "plugin": self.plugin, "ok": self.ok,
                "step_us_mean": self.step_us_mean, "step_us_max": self.step_us_max,
                "checks": [c.__dict__ for c in self.checks]}


def _check_options(rep: Report, entry: EntryInfo, cat: Catalog) -> bool:
    try:
        cat.check_options(entry.kind, entry.name, {})
    except TopobenchError as e:
        rep.add("default options validate", False, str(e))
        return False
    rep.add("default options validate", True)
    if entry.plugin == BUILTIN:
        from .plugins import builtin_registry

        model = builtin_registry().get(entry.kind, entry.name).options
        refused = model.model_config.get("extra") == "forbid"
    else:
        try:
            cat.check_options(entry.kind, entry.name, UNKNOWN_OPTION)
            refused = False
        except OptionError:
            refused = True
    rep.add("options forbid unknown keys", refused, "" if refused else "set model_config = ConfigDict(extra='forbid')")
    return True


def _worlds() -> list[str]:
    out = []
    for name in CHECK_SUITES:
        n = len(load_builtin_suite(name))
        out += [f"{name}:{i}" for i in range(n)][: 8 if name == "ci-tiny" else 4]
    return out


class _Runner:
    """Refereed walks of one entry, under the check's limits."""

    def __init__(self, cat: Catalog, pool: ContestantPool, steps: int) -> None:
        self.cat, self.pool = cat, pool
        self.reg = referee_registry(cat)
        self.limits = Limits(time_limit_s=STEP_TIMEOUT * (steps + 10), memory_mb=MEMORY_MB,
                             step_limit_s=STEP_TIMEOUT, sandbox=pool.sandbox)

    def walks(self, spec: TrialSpec, walks: int = 1) -> list[Refereed]:
        plugins = self.cat.plugins_for(spec.strategy, spec.manager)
        return referee_walks(spec, self.limits, plugins, self.pool, self.reg, walks=walks)


def _built(rep: Report, entry: EntryInfo, first: Refereed) -> bool:
    """The factory and protocol checks, read off the first walk's start."""
    res = first.outcome.result
    reason = res.reason or ""
    if res.status != "ok" and first.outcome.log.actions == [] and ("building" in reason or "does not implement" in reason):
        protocol = "does not implement" in reason
        rep.add(f"factory builds a {entry.kind}", protocol, "" if protocol else reason)
        if protocol:
            rep.add(f"implements {'reset(seed) and act(observation, belief)' if entry.kind == 'strategy' else 'start, update, ranked and held'}",
                    False, reason)
        return False
    rep.add(f"factory builds a {entry.kind}", True)
    rep.add("implements " + ("reset(seed) and act(observation, belief)" if entry.kind == "strategy"
                             else "start, update, ranked and held"), True)
    return True


def _walk_failure(r: Refereed) -> str | None:
    res, steps = r.outcome.result, len(r.outcome.log.actions)
    if res.status in ("ok", "exhausted"):
        return None
    if res.status == "timeout":
        return f"hangs at step {steps}: {res.reason}"
    if res.status == "invalid":
        return f"invalid action at step {steps}: {res.reason}"
    if res.status == "oom":
        return f"over budget (found at step {steps}): {res.reason}"
    return f"raised at step {steps}: {res.reason}"


def _actions(r: Refereed) -> list[Any]:
    return list(r.outcome.log.actions) + (["HALT"] if r.outcome.result.halted else [])


def check_strategy(entry: EntryInfo, cat: Catalog, pool: ContestantPool) -> Report:
    rep = Report(entry.name, entry.kind, entry.plugin)
    if not _check_options(rep, entry, cat):
        return rep
    run = _Runner(cat, pool, STEPS)
    clocks: list[tuple[float, float, float]] = []
    failures, nondet = [], []
    for k, ref in enumerate(_worlds()):
        spec = TrialSpec(world=ref, strategy=entry.name, manager="hma", manager_options={"n": 20},
                         stop=f"steps:{STEPS}", seed=7)
        same = run.walks(spec, walks=2)  # the second: the same object after a second reset
        if k == 0 and not _built(rep, entry, same[0]):
            return rep
        clocks += [r.stats.act for r in same if r.stats is not None and r.stats.act is not None]
        f1 = _walk_failure(same[0])
        if f1:
            failures.append(f"{ref}: {f1}")
            if same[0].outcome.result.status in ("timeout", "oom") or "the contestant" in f1:
                break  # killed: every further walk would cost its time limit or a new contestant
            continue
        fresh = run.walks(spec)[0]
        walks = [_actions(same[0])] + [_actions(r) for r in same[1:]] + [_actions(fresh)]
        if len(walks) < 3 or any(w != walks[0] for w in walks):
            other = next((w for w in walks[1:] if w != walks[0]), [])
            a1 = walks[0]
            i = next((j for j, (x, y) in enumerate(zip(a1, other)) if x != y), min(len(a1), len(other)))
            nondet.append(f"{ref}: walks with seed 7 differ from step {i}")
    rep.add("valid actions on ci-tiny, hard-tree and hard-prism", not failures, "; ".join(failures[:3]))
    rep.add("same seed gives the same actions (fresh object and after a second reset)", not nondet,
            "; ".join(nondet[:3]))
    rep.timing(clocks)
    return rep


def check_manager(entry: EntryInfo, cat: Catalog, pool: ContestantPool) -> Report:
    rep = Report(entry.name, entry.kind, entry.plugin)
    if not _check_options(rep, entry, cat):
        return rep
    run = _Runner(cat, pool, MANAGER_STEPS)
    problems: list[str] = []
    refused: list[str] = []
    clocks: list[tuple[float, float, float]] = []
    for k, ref in enumerate(_worlds()[:10]):
        spec = TrialSpec(world=ref, strategy="lbe", strategy_options={"p": 0.95}, manager=entry.name,
                         stop=f"steps:{MANAGER_STEPS}", seed=3)
        outs = []
        for _ in range(2):
            r = run.walks(spec)[0]
            if k == 0 and not outs and not _built(rep, entry, r):
                return rep
            if r.stats is not None and r.stats.update is not None:
                clocks.append(r.stats.update)
            res = r.outcome.result
            if res.status == "error" and r.exc == "TreeTooLargeError":
                refused.append(ref)  # an unpruned manager refusing past its cap, with the documented error
                break
            if res.status not in ("ok", "exhausted"):
                problems.append(f"{ref}: {_walk_failure(r)}")
                break
            if not r.outcome.ranked:
                problems.append(f"{ref}: ranked() is empty or lacks {sorted(EXPORT_KEYS)}")
                break
            outs.append(r.outcome.ranked)
        if len(outs) == 2 and outs[0] != outs[1]:
            problems.append(f"{ref}: two runs on the same log rank differently")
    rep.add("keeps hypotheses in the export format, deterministically", not problems, "; ".join(problems[:3]))
    if refused:
        rep.add("refuses past its cap with TreeTooLargeError (allowed)", True, ", ".join(refused))
    rep.timing(clocks)
    return rep


def targets(name: str, cat: Catalog) -> list[EntryInfo]:
    """The strategy or manager ``name``, or every entry of plugin ``name``."""
    found = [e for e in cat.all() if e.kind in ("strategy", "manager") and e.name == name]
    if not found:
        found = [e for e in cat.all() if e.kind in ("strategy", "manager") and e.plugin == name]
    if not found:
        known = sorted({e.name for e in cat.all() if e.kind != "suite"} | set(cat.plugins))
        raise TopobenchError(f"nothing to check called {name!r}; strategies, managers and plugins: {', '.join(known)}")
    return found


def run_checks(name: str, cat: Catalog, sandbox: str = "auto") -> list[Report]:
    """Check the strategy or manager ``name``, or every entry of plugin ``name``."""
    with ContestantPool(sandbox, MEMORY_MB) as pool:
        return [check_strategy(e, cat, pool) if e.kind == "strategy" else check_manager(e, cat, pool)
                for e in targets(name, cat)]
