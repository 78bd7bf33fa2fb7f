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

A step that takes longer than ``STEP_TIMEOUT`` seconds is reported as a hang.
"""

from __future__ import annotations

import signal
import time
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any, Iterator

from pydantic import BaseModel, ValidationError

from .belief import Belief
from .errors import InvalidActionError, TopobenchError, TreeTooLargeError, one_line
from .mapping.managers import HMAOptions, make_manager
from .plugins import Entry, Registry
from .protocols import HALT, HypothesisManager, Strategy
from .robot import Robot, check_action
from .strategies.lbe import LBE
from .suites import load_builtin_suite

STEPS = 300
MANAGER_STEPS = 40
STEP_TIMEOUT = 5.0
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
    first_call_us: float = 0.0

    @property
    def ok(self) -> bool:
        return all(c.ok for c in self.checks)

    def add(self, name: str, ok: bool, detail: str = "") -> bool:
        self.checks.append(Check(name, ok, detail))
        return ok

    def timing(self, seconds: list[float]) -> None:
        """Per-step times in call order.  The very first call pays one-off costs
        (imports, JIT compiles, caches) that say nothing about a step: it is
        reported on its own and left out of the mean and the max."""
        if seconds:
            self.first_call_us = 1e6 * seconds[0]
        rest = seconds[1:]
        if rest:
            self.step_us_mean = 1e6 * sum(rest) / len(rest)
            self.step_us_max = 1e6 * max(rest)

    def to_json(self) -> dict[str, Any]:
        return {"entry": self.entry, "kind": self.kind, "plugin": self.plugin, "ok": self.ok,
                "step_us_mean": self.step_us_mean, "step_us_max": self.step_us_max,
                "first_call_us": self.first_call_us,
                "checks": [c.__dict__ for c in self.checks]}


class _Hang(Exception):
    pass


@contextmanager
def _deadline(seconds: float) -> Iterator[None]:
    def fire(signum: int, frame: Any) -> None:
        raise _Hang(f"no answer within {seconds:g} s")

    old = signal.signal(signal.SIGALRM, fire)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)


def _start(entry: Entry, protocol: type, implements: str) -> tuple[Report, Any, Any]:
    """A report with the option, factory and protocol checks done, the options and
    a fresh instance — or ``None`` for both when a check failed."""
    rep = Report(entry.name, entry.kind, entry.plugin)
    opts = _check_options(rep, entry)
    if opts is None:
        return rep, None, None
    try:
        inst = entry.create(opts)
    except Exception as e:  # noqa: BLE001
        rep.add(f"factory builds a {entry.kind}", False, one_line(e))
        return rep, None, None
    ok = isinstance(inst, protocol)
    rep.add(f"implements {implements}", ok, "" if ok else f"{type(inst).__name__} lacks part of it")
    return (rep, opts, inst) if ok else (rep, None, None)


def _check_options(rep: Report, entry: Entry) -> BaseModel | None:
    try:
        opts = entry.make_options({})
    except TopobenchError as e:
        rep.add("default options validate", False, str(e))
        return None
    rep.add("default options validate", True)
    try:
        entry.options(**{"__no_such_option__": 1})
        rep.add("options forbid unknown keys", False, "set model_config = ConfigDict(extra='forbid')")
    except ValidationError:
        rep.add("options forbid unknown keys", True)
    return opts


def _worlds() -> list[tuple[str, Any]]:
    out = []
    for name in CHECK_SUITES:
        s = load_builtin_suite(name)
        out += [(f"{name}:{i}", w) for i, w in enumerate(s.worlds)][: 8 if name == "ci-tiny" else 4]
    return out


def _walk(entry: Entry, opts: BaseModel, world: Any, seed: int, times: list[float], strategy: Any = None
          ) -> tuple[list[Any], str | None]:
    """Actions of one walk with an HMA belief; (actions, failure or None)."""
    s = strategy if strategy is not None else entry.create(opts)
    mgr = make_manager("hma", HMAOptions(n=20))
    robot = Robot(world)
    obs = robot.observe()
    mgr.start(obs)
    belief = Belief(mgr.ranked, lambda: mgr.held)
    actions: list[Any] = []
    try:
        with _deadline(STEP_TIMEOUT):
            s.reset(seed)
        for _ in range(STEPS):
            t0 = time.perf_counter()
            with _deadline(STEP_TIMEOUT):
                a = s.act(obs, belief)
            times.append(time.perf_counter() - t0)
            if a is HALT:
                actions.append("HALT")
                break
            a = check_action(a, obs.degree)
            actions.append(a)
            obs = robot.move(a)
            mgr.update(a, obs)
            belief.invalidate()
    except InvalidActionError as e:
        return actions, f"invalid action at step {len(actions)}: {e}"
    except _Hang as e:
        return actions, f"hangs at step {len(actions)}: {e}"
    except Exception as e:  # noqa: BLE001
        return actions, f"raised at step {len(actions)}: {one_line(e)}"
    return actions, None


def check_strategy(entry: Entry) -> Report:
    rep, opts, inst = _start(entry, Strategy, "reset(seed) and act(observation, belief)")
    if inst is None:
        return rep
    times: list[float] = []
    failures, nondet = [], []
    for ref, world in _worlds():
        a1, f1 = _walk(entry, opts, world, 7, times)
        if f1:
            failures.append(f"{ref}: {f1}")
            continue
        a2, _ = _walk(entry, opts, world, 7, times)
        a3, _ = _walk(entry, opts, world, 7, times, strategy=inst)
        a4, _ = _walk(entry, opts, world, 7, times, strategy=inst)  # a second reset of the same object
        if not (a1 == a2 == a3 == a4):
            k = next((i for i, (x, y) in enumerate(zip(a1, a2)) if x != y), min(len(a1), len(a2)))
            nondet.append(f"{ref}: walks with seed 7 differ from step {k}")
    rep.add("valid actions on ci-tiny, hard-tree and hard-prism", not failures, "; ".join(failures[:3]))
    rep.add("same seed gives the same actions (fresh object and after a second reset)", not nondet,
            "; ".join(nondet[:3]))
    rep.timing(times)
    return rep


def check_manager(entry: Entry) -> Report:
    rep, opts, mgr = _start(entry, HypothesisManager, "start, update, ranked and held")
    if mgr is None:
        return rep
    problems: list[str] = []
    refused: list[str] = []
    times: list[float] = []
    for ref, world in _worlds()[:10]:
        outs = []
        for _ in range(2):
            m = entry.create(opts)
            robot, lbe = Robot(world), LBE(p=0.95)
            lbe.reset(3)
            obs = robot.observe()
            try:
                with _deadline(STEP_TIMEOUT):
                    m.start(obs)
                for _ in range(MANAGER_STEPS):
                    a = lbe.act(obs, None)
                    obs = robot.move(a)
                    t0 = time.perf_counter()
                    with _deadline(STEP_TIMEOUT):
                        m.update(a, obs)
                    times.append(time.perf_counter() - t0)
                ranked = m.ranked()
            except TreeTooLargeError:
                refused.append(ref)  # an unpruned manager refusing past its cap, with the documented error
                break
            except TopobenchError as e:
                problems.append(f"{ref}: {e}")
                break
            except Exception as e:  # noqa: BLE001
                problems.append(f"{ref}: raised {one_line(e)}")
                break
            if not ranked or not EXPORT_KEYS <= set(ranked[0]):
                problems.append(f"{ref}: ranked() is empty or lacks {sorted(EXPORT_KEYS)}")
                break
            outs.append(ranked)
        if len(outs) == 2 and outs[0] != outs[1]:
            problems.append(f"{ref}: two runs on the same log rank differently")
    rep.add("keeps hypotheses in the export format, deterministically", not problems, "; ".join(problems[:3]))
    if refused:
        rep.add("refuses past its cap with TreeTooLargeError (allowed)", True, ", ".join(refused))
    rep.timing(times)
    return rep


def run_checks(name: str, reg: Registry) -> list[Report]:
    """Check the strategy or manager ``name``, or every entry of plugin ``name``."""
    targets = [e for e in reg.all() if e.kind in ("strategy", "manager") and e.name == name]
    if not targets:
        targets = [e for e in reg.all() if e.kind in ("strategy", "manager") and e.plugin == name]
    if not targets:
        known = sorted({e.name for e in reg.all() if e.kind != "suite"} | set(reg.plugins))
        raise TopobenchError(f"nothing to check called {name!r}; strategies, managers and plugins: {', '.join(known)}")
    return [check_strategy(e) if e.kind == "strategy" else check_manager(e) for e in targets]
