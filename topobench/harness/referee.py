"""The referee: runs a trial against a contestant in another, sandboxed process.

The trust boundary of a competition.  The referee holds the world, the robot,
the stop rule, the recorder and the scorer; it runs the ordinary trial loop of
:func:`~topobench.harness.trial.run_trial` with two stand-ins,
:class:`RemoteStrategy` and :class:`RemoteManager`, that forward each call as a
:mod:`~topobench.wire` frame to the contestant (:mod:`topobench.contestant`),
which holds the real strategy and manager and every plugin import.  Only
observations go out; actions, the ranked hypotheses and statistics come back
as data and are validated here — an action through the robot's own check, the
hypotheses by :class:`Hypothesis`, strictly and with bounded sizes — and then
scored by the same code as an in-process trial.  So nothing of the ground
truth ever exists in the contestant's address space, and nothing the
contestant does reaches the scorer or the results.

The referee runs as a thread of the executor's process (the compete process,
or a Dask worker): it never imports plugin code, so it needs no protection
from the contestant beyond the socket between them.

Speed.  A per-trial interpreter start would cost ~1 s, so each executor slot
keeps one *zygote* per set of plugins (:class:`ContestantPool`): a sandboxed
contestant interpreter that has imported the built-ins, warmed the kernels and
loaded only the plugins of one entry, and forks one child per trial.  Each
step is one round trip: the referee knows, when it sends an observation,
whether the walk goes on (:func:`~topobench.harness.trial.continues`), so the
contestant updates its manager and asks its strategy for the next action in
one go; when the walk ends it sends the final hypotheses unasked.  Between
trials every process of the sandbox but the zygote is killed, so nothing a
trial starts outlives it.

Recording.  The recorder stays here; each step it asks the contestant for a
snapshot (how many hypotheses it holds, its whole ranking, its recoveries),
validated like the final ranking, and finds the true map's rank itself.

Limits.  Wall time per trial (``time_limit_s``) and per step
(``step_limit_s``; default the trial's) are the referee's clock: a contestant
that does not answer in time is killed, status ``timeout``.  Memory: the child
caps its own address space (``MemoryError`` -> ``oom``) and the sandbox holds
one budget for all its processes (``over_budget()`` -> ``oom``).  A contestant
that dies or breaks the protocol gets ``error`` / ``invalid``; a sandbox or
zygote that cannot start is an :class:`~topobench.errors.InfrastructureError`,
never a result.
"""

from __future__ import annotations

import json
import os
import shutil
import socket
import tempfile
import threading
import time
from collections import OrderedDict
from dataclasses import dataclass
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, TypeAdapter, ValidationError, model_validator

from .. import wire
from ..errors import InfrastructureError, OptionError, TrialFault
from ..protocols import HALT, Observation, TrialResult, TrialSpec
from ..robot import Robot
from ..stop import StopRule
from .catalog import contestant_argv, contestant_env
from .isolation import STDERR_TAIL, Limits
from .trial import TrialObserver, TrialOutcome, continues, run_trial

ZYGOTE_START_S = 300.0  #: a first run on a machine compiles the kernels (~20 s), under load more
ZYGOTE_OVERHEAD_MB = 512  #: the zygote's own interpreter, inside the sandbox's one budget
MAX_HYPOTHESES = 1 << 20
MAX_VERTICES = 1 << 20
MAX_BLOB_BYTES = 512 * 2**20
ZYGOTES_PER_SLOT = 6

_Int = Annotated[int, Field(strict=True, ge=0, le=MAX_VERTICES * 64)]


class Hypothesis(BaseModel):
    """One ranked hypothesis as a contestant returns it, checked strictly: types
    (``true`` is no int, ``"false"`` no bool), bounds, and internal consistency —
    every port of every vertex is in exactly one joined edge or one pending
    gateway, the counts agree, the robot's position exists — so the scorer
    never meets a malformed map."""

    model_config = ConfigDict(extra="ignore", strict=True, allow_inf_nan=False)

    vertices: Annotated[int, Field(strict=True, ge=1, le=MAX_VERTICES)]
    pending: _Int
    closed: bool
    degrees: list[Annotated[int, Field(strict=True, ge=1, le=1 << 20)]]
    edges: list[tuple[_Int, _Int, _Int, _Int]]
    pending_ports: list[tuple[_Int, _Int]]
    position: tuple[_Int, _Int]
    theta: float | None = None

    @model_validator(mode="after")
    def _consistent(self) -> "Hypothesis":
        n, deg = self.vertices, self.degrees
        if len(deg) != n:
            raise ValueError(f"{len(deg)} degrees for {n} vertices")
        seen: set[tuple[int, int]] = set()

        def port(v: int, p: int) -> None:
            if v >= n or p >= deg[v]:
                raise ValueError(f"port ({v}, {p}) does not exist")
            if (v, p) in seen:
                raise ValueError(f"port ({v}, {p}) is used twice")
            seen.add((v, p))

        for v, p, w, s in self.edges:
            port(v, p)
            port(w, s)
        for v, p in self.pending_ports:
            port(v, p)
        if len(seen) != sum(deg):
            raise ValueError("some port is neither joined nor pending")
        if self.pending != len(self.pending_ports) or self.closed != (self.pending == 0):
            raise ValueError("pending count or closed flag disagrees with the gateways")
        v, r = self.position
        if v >= n or r >= deg[v]:
            raise ValueError(f"position {self.position} does not exist")
        return self


Ranked = Annotated[list[Hypothesis], Field(max_length=MAX_HYPOTHESES)]


class _Stats(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False)
    max_held: _Int = 0
    peak_bytes: Annotated[int, Field(strict=True, ge=0)] = 0
    wall_s: Annotated[float, Field(ge=0)] = 0.0
    peak_rss: Annotated[int, Field(strict=True, ge=0)] = 0
    #: [calls, total seconds, max seconds after the first call] of the strategy's act and the manager's update
    act: tuple[Annotated[float, Field(ge=0)], Annotated[float, Field(ge=0)], Annotated[float, Field(ge=0)]] | None = None
    update: tuple[Annotated[float, Field(ge=0)], Annotated[float, Field(ge=0)], Annotated[float, Field(ge=0)]] | None = None


class _FailureDoc(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True)
    who: Annotated[str, Field(max_length=500)]
    status: Literal["error", "oom", "options"]
    reason: Annotated[str, Field(max_length=4000)]
    exc: Annotated[str, Field(max_length=200)] | None = None


class _Final(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True)
    stats: _Stats
    ranked: Ranked | None = None
    error: _FailureDoc | None = None


class _Snapshot(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True)
    held: _Int
    ranked: Ranked
    status: Annotated[str, Field(max_length=50)]
    recoveries: list[tuple[int, int]]


_FINAL = TypeAdapter(_Final)
_SNAP = TypeAdapter(_Snapshot)
_FAILURE = TypeAdapter(_FailureDoc)


def _dump(ranked: list[Hypothesis]) -> list[dict[str, Any]]:
    return [h.model_dump(mode="json") for h in ranked]


class _BadAction:
    """What a strategy returned that is not an int, as the robot's check reports it."""

    def __init__(self, text: str) -> None:
        self.text = text

    def __repr__(self) -> str:
        return self.text


class Contestant:
    """The referee's end of one trial's socket: sends frames, enforces the clock,
    validates replies, and remembers the first fault (every later call repeats it)."""

    def __init__(self, sock: socket.socket, limits: Limits, zygote: "Zygote", request: dict[str, Any]) -> None:
        self.sock, self.zygote, self.request = sock, zygote, request
        self.spinner = wire.Spinner(sock, request["spin_s"])
        self.step_limit = limits.step_limit_s or limits.time_limit_s
        self.time_limit = limits.time_limit_s
        self.deadline = time.monotonic() + limits.time_limit_s
        self.fault: TrialFault | None = None
        self.pending: Any = None  # the strategy's next action, HALT, a _BadAction or a TrialFault
        self.final: _Final | None = None
        self.snapshot: _Snapshot | None = None
        self.manager_status = "ok"
        self.steps = 0
        self.exc: str | None = None  #: the class name of the last exception the contestant reported
        self.who = ""  #: whose failure it was ("strategy 'x'", "manager 'y'")

    # -- transport ---------------------------------------------------------------------
    def _raise(self, fault: TrialFault) -> None:
        if self.fault is None:
            self.fault = fault
            if fault.status == "timeout":
                self.zygote.kill_trial()
        raise TrialFault(self.fault.status, str(self.fault))

    def _recv(self) -> bytes:
        left = self.deadline - time.monotonic()
        timeout = min(self.step_limit, left)
        if timeout <= 0:
            self._raise(TrialFault("timeout", f"no result within the {self.time_limit:g} s wall-time limit; "
                                              "the contestant was killed"))
        self.sock.settimeout(timeout)
        try:
            frame = self.spinner.recv()
        except socket.timeout:
            if timeout < left:
                self._raise(TrialFault("timeout", f"no answer within the {self.step_limit:g} s per-step limit at "
                                                  f"step {self.steps}; the contestant was killed"))
            self._raise(TrialFault("timeout", f"no result within the {self.time_limit:g} s wall-time limit; "
                                              "the contestant was killed"))
        except OSError as exc:
            self._raise(TrialFault("error", f"the contestant's socket failed ({exc})"))
        if not frame:
            self._raise(self.zygote.death_fault(self.steps))
        return frame

    def _blob(self, adapter: TypeAdapter[Any]) -> Any:
        first = self._recv()
        try:
            data = wire.recv_blob(self.sock, first, MAX_BLOB_BYTES)
            return adapter.validate_json(data)
        except socket.timeout:
            self._raise(TrialFault("timeout", f"the contestant's reply at step {self.steps} did not arrive in time"))
        except EOFError:
            self._raise(self.zygote.death_fault(self.steps))
        except wire.WireError as exc:
            self._raise(TrialFault("invalid", f"the contestant broke the protocol at step {self.steps}: {exc}"))
        except ValidationError as exc:
            e = exc.errors()[0]
            where = ".".join(str(x) for x in e["loc"])
            self._raise(TrialFault("invalid", f"the contestant's reply at step {self.steps} is malformed: "
                                              f"{where}: {e['msg']}"))

    def _send(self, frame: bytes) -> None:
        if self.fault is not None:
            self._raise(self.fault)
        try:
            self.sock.sendall(frame)
        except OSError:
            self._raise(self.zygote.death_fault(self.steps))

    def _failure(self) -> TrialFault:
        doc: _FailureDoc = self._blob(_FAILURE)
        self.exc, self.who = doc.exc, doc.who
        status = "error" if doc.status == "options" else doc.status
        return TrialFault(status, doc.reason)

    def _take_final(self) -> None:
        self.final = self._blob(_FINAL)
        if self.final.error is not None:
            self._raise(TrialFault("error" if self.final.error.status == "options" else self.final.error.status,
                                   self.final.error.reason))

    def hello(self) -> None:
        """The child's first word: built (``K``), or why not."""
        frame = self._recv()
        if frame[:1] == wire.FAILED:
            doc: _FailureDoc = self._blob(_FAILURE)
            self.exc = doc.exc
            if doc.status == "options":
                raise OptionError(doc.reason)
            self.fault = TrialFault(doc.status, doc.reason)
        elif frame[:1] != wire.DONE:
            self.fault = TrialFault("invalid", f"the contestant broke the protocol: greeted with {frame[:1]!r}")

    # -- the trial's calls ---------------------------------------------------------------
    def _after(self, frame: bytes) -> None:
        """Read the reply to START/UPDATE: manager state, the next action, the final blob."""
        tag = frame[:1]
        if tag == wire.ACTION and len(frame) == 9:
            self.pending = wire.unpack_action(frame)
        elif tag == wire.DONE:
            self._take_final()
        elif tag == wire.HALTED:
            self.pending = HALT
            self._take_final()
        elif tag == wire.BAD:
            self.pending = _BadAction(frame[1:201].decode("utf-8", "replace"))
            self._take_final()
        elif tag == wire.EXHAUSTED:
            self.manager_status = "exhausted"
            self._take_final()
        elif tag == wire.FAILED:
            fault = self._failure()
            self._take_final()
            if self.who.startswith("strategy"):
                self.pending = fault  # raised when the loop asks the strategy
            else:
                self._raise(fault)
        else:
            self._raise(TrialFault("invalid", f"the contestant broke the protocol at step {self.steps}: "
                                              f"unexpected frame {tag!r}"))

    def reset(self, seed: int) -> None:
        self._send(wire.reset(seed))
        frame = self._recv()
        if frame[:1] == wire.FAILED:
            self.pending = self._failure()
            raise TrialFault(self.pending.status, str(self.pending))
        if frame[:1] != wire.DONE:
            self._raise(TrialFault("invalid", f"the contestant broke the protocol: reset answered {frame[:1]!r}"))

    def mode(self, walk_on: bool) -> int:
        if isinstance(self.pending, TrialFault):
            return wire.FINISH_BARE
        return wire.ACT if walk_on else wire.FINISH

    def start(self, obs: Observation, walk_on: bool) -> None:
        self._send(wire.start(self.mode(walk_on), wire.pack_obs(obs.degree, obs.features)))
        self._after(self._recv())

    def update(self, action: int, obs: Observation, walk_on: bool) -> None:
        self.steps += 1
        self.snapshot = None
        self._send(wire.update(self.mode(walk_on), action, wire.pack_obs(obs.degree, obs.features)))
        self._after(self._recv())

    def act(self) -> Any:
        if self.fault is not None:
            self._raise(self.fault)
        got, self.pending = self.pending, None
        if isinstance(got, TrialFault):
            raise got
        if got is None:
            self._raise(TrialFault("invalid", "the contestant sent no action"))
        return got

    def snap(self) -> _Snapshot:
        if self.snapshot is None:
            self._send(wire.SNAP)
            frame = self._recv()
            if frame[:1] == wire.FAILED:
                self._raise(self._failure())
            if frame[:1] != wire.DONE:
                self._raise(TrialFault("invalid", f"the contestant broke the protocol: snapshot {frame[:1]!r}"))
            self.snapshot = self._blob(_SNAP)
        return self.snapshot

    def again(self) -> None:
        """A fresh manager, the same strategy object (``topobench check``)."""
        self.final, self.snapshot, self.pending, self.manager_status, self.steps = None, None, None, "ok", 0
        self._send(wire.AGAIN)
        frame = self._recv()
        if frame[:1] == wire.FAILED:
            self._raise(self._failure())


class RemoteStrategy:
    """The strategy's stand-in on the referee's side of the trial loop."""

    def __init__(self, contestant: Contestant) -> None:
        self._c = contestant

    def reset(self, seed: int) -> None:
        self._c.reset(seed)

    def act(self, observation: Observation, belief: Any) -> Any:
        return self._c.act()


class RemoteManager:
    """The manager's stand-in: forwards start/update, and answers ``ranked``/``held``
    from the validated final blob (or, when recording, a snapshot)."""

    def __init__(self, contestant: Contestant, stop: StopRule, robot: Robot) -> None:
        self._c, self._stop, self._robot = contestant, stop, robot

    def start(self, obs: Observation) -> None:
        self._c.start(obs, continues(self._stop, self._robot))

    def update(self, action: int, obs: Observation) -> None:
        self._c.update(action, obs, continues(self._stop, self._robot))

    @property
    def status(self) -> str:
        return self._c.manager_status

    def _ranked(self) -> list[Hypothesis]:
        final = self._c.final
        if final is not None and final.ranked is not None:
            return final.ranked
        return self._c.snap().ranked

    def ranked(self, limit: int | None = None) -> list[dict[str, Any]]:
        hyps = self._ranked()
        return _dump(hyps if limit is None else hyps[:limit])

    @property
    def held(self) -> int:
        final = self._c.final
        if final is not None and final.ranked is not None:
            return len(final.ranked)
        return self._c.snap().held

    @property
    def recoveries(self) -> list[tuple[int, int]]:
        return self._c.snap().recoveries if self._c.fault is None else []

    def _stat(self, name: str) -> Any:
        final = self._c.final
        return getattr(final.stats, name) if final is not None else 0

    @property
    def max_held(self) -> int:
        return self._stat("max_held")

    @property
    def peak_bytes(self) -> int:
        return self._stat("peak_bytes")

    @property
    def wall_s(self) -> float:
        return float(self._stat("wall_s"))


class Zygote:
    """One sandboxed contestant interpreter with a fixed set of plugins loaded."""

    def __init__(self, plugins: tuple[str, ...], sandbox: str, memory_mb: int) -> None:
        from .sandbox import SandboxSpec, launch

        self.plugins = plugins
        self.folder = tempfile.mkdtemp(prefix="topobench-contestant-")
        self.out_path = os.path.join(self.folder, "output")
        self.ctl, theirs = wire.socketpair()
        argv = contestant_argv("--zygote", "--fd", str(theirs.fileno()), "--plugins", ",".join(plugins))
        try:
            self.box = launch(argv, SandboxSpec(mode=sandbox, memory_mb=memory_mb + ZYGOTE_OVERHEAD_MB),
                              env=contestant_env(), pass_fds=(theirs.fileno(),), output_path=self.out_path)
        except Exception as exc:  # noqa: BLE001 - whatever stops the sandbox is infrastructure
            theirs.close()
            self.close()
            raise InfrastructureError("sandbox", f"cannot start a contestant ({type(exc).__name__}: {exc})") from None
        theirs.close()
        self.ctl.settimeout(ZYGOTE_START_S)
        try:
            frame = self.ctl.recv(wire.MAX_FRAME)
            ready = json.loads(wire.recv_blob(self.ctl, frame, 2**20)) if frame else None
        except (OSError, EOFError, wire.WireError, ValueError):
            ready = None
        if not isinstance(ready, dict):
            tail = self.tail(0)
            self.close()
            raise InfrastructureError("sandbox", "the contestant did not start"
                                      + (f"; its output ends: {tail[-300:]}" if tail else ""))
        loaded = ready.get("plugins", {})
        missing = [p for p in plugins if p not in loaded]
        if missing:
            why = {p: r for p, r in ready.get("failures", []) if p in missing}
            self.close()
            raise InfrastructureError("plugin-mismatch", f"plugin {missing[0]!r} did not load in the contestant"
                                      + (f": {why[missing[0]]}" if missing[0] in why else ""))
        self.child_exit: int | None = None

    @property
    def alive(self) -> bool:
        return self.box is not None and self.box.poll() is None

    def tail(self, offset: int) -> str | None:
        try:
            with open(self.out_path, "rb") as f:
                f.seek(0, os.SEEK_END)
                size = f.tell()
                f.seek(max(offset, size - STDERR_TAIL))
                text = f.read().decode("utf-8", "replace").strip()
        except OSError:
            return None
        return text or None

    def begin(self, request: dict[str, Any], limits: Limits) -> tuple[Contestant, int]:
        mine, theirs = wire.socketpair()
        try:  # each trial's output starts afresh (the file is O_APPEND): one trial's prints never fill the
            os.truncate(self.out_path, 0)  # size limit of the next, and the tail is this trial's alone
        except OSError:
            pass
        offset = 0
        self.child_exit = None
        try:
            socket.send_fds(self.ctl, [b"F" + json.dumps(request).encode()], [theirs.fileno()])
        except OSError:
            mine.close()
            raise
        finally:
            theirs.close()
        conn = Contestant(mine, limits, self, request)
        return conn, offset

    def _child_exit(self, timeout: float) -> int | None:
        if self.child_exit is None:
            self.ctl.settimeout(timeout)
            try:
                msg = self.ctl.recv(64)
            except (socket.timeout, OSError):
                return None
            if msg[:1] == b"X":
                try:
                    self.child_exit = int(msg[1:])
                except ValueError:
                    self.child_exit = None
        return self.child_exit

    def death_fault(self, step: int) -> TrialFault:
        """Why the child's socket closed: the sandbox's budget, a signal, an exit."""
        reason = self.box.over_budget() if self.box is not None else None
        if reason:
            return TrialFault("oom", f"the contestant exceeded its budget at step {step}: {reason}")
        code = self._child_exit(2.0)
        if code is None:
            return TrialFault("error", f"the contestant's processes were killed at step {step}")
        if code < 0:
            import signal

            name = signal.Signals(-code).name if -code in signal.valid_signals() else str(-code)
            return TrialFault("error", f"the contestant was killed by {name} at step {step}")
        return TrialFault("error", f"the contestant exited (status {code}) at step {step}")

    def kill_trial(self) -> None:
        if self.box is not None:
            self.box.kill_others()

    def end(self, conn: Contestant) -> TrialFault | None:
        """Close the trial: its child and everything it started die before the next.

        A fault when the zygote did not report the child's end: it is gone, which
        only the trial itself can have caused — its memory took the sandbox over
        budget (``oom``), or its processes killed their own group (``error``).
        It is ``oom`` too when the sandbox is over its budget at the trial's end,
        measured then, while the trial's child still lives (a fork bomb that
        filled the process budget and went on walking may end between two polls
        of the watcher; once the child has exited it holds one task fewer).
        The fault replaces the whole result: how far the walk got before the
        sandbox's teardown reached it is a race, and records must not depend on one.
        """
        budget = self.box.over_budget(now=True) if self.box is not None else None
        conn.sock.close()
        reported = self._child_exit(2.0) is not None
        if not reported and self.alive:
            self.kill_trial()
            reported = self._child_exit(5.0) is not None
        budget = budget or (self.box.over_budget() if self.box is not None else None)
        if reported and budget is None:
            if self.alive:
                self.kill_trial()
            return None
        self.close()
        if budget:
            return TrialFault("oom", f"the contestant exceeded its budget: {budget}")
        return TrialFault("error", "the contestant's processes were killed during the trial (its own zygote died)")

    def close(self) -> None:
        box, self.box = getattr(self, "box", None), None
        if box is not None:
            box.kill()
        self.ctl.close()
        shutil.rmtree(self.folder, ignore_errors=True)


class ContestantPool:
    """Zygotes per executor slot (thread) and plugin set, started on first use,
    replaced when one has died, closed together at the end."""

    def __init__(self, sandbox: str = "auto", memory_mb: int = 2048, concurrent: int = 1) -> None:
        """``concurrent``: how many trials may run at once through this pool
        (it decides whether the two sides spin while they wait, :func:`wire.spin_window`)."""
        from .sandbox import resolve

        self.sandbox = resolve(sandbox)
        self.memory_mb = memory_mb
        self.spin_s = wire.spin_window(concurrent)
        self._local = threading.local()
        self._all: list[Zygote] = []
        self._lock = threading.Lock()

    def zygote(self, plugins: tuple[str, ...]) -> Zygote:
        slot: OrderedDict[tuple[str, ...], Zygote] = getattr(self._local, "slot", None) or OrderedDict()
        self._local.slot = slot
        z = slot.get(plugins)
        if z is not None and not z.alive:
            z.close()
            z = None
        if z is None:
            z = Zygote(plugins, self.sandbox, self.memory_mb)
            with self._lock:
                self._all.append(z)
            slot[plugins] = z
            while len(slot) > ZYGOTES_PER_SLOT:
                _, old = slot.popitem(last=False)
                old.close()
        slot.move_to_end(plugins)
        return z

    def describe(self) -> dict[str, Any]:
        with self._lock:
            box = next((z.box for z in self._all if z.box is not None), None)
        return box.describe() if box is not None else {"mode": self.sandbox}

    def close(self) -> None:
        with self._lock:
            zs, self._all = self._all, []
        for z in zs:
            z.close()

    def __enter__(self) -> "ContestantPool":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


@dataclass
class Refereed:
    outcome: TrialOutcome
    peak_rss: int | None
    stderr_tail: str | None
    stats: _Stats | None = None
    exc: str | None = None  #: the class of the exception the contestant reported, if any

    def payload(self) -> dict[str, Any]:
        """TrialResult fields plus ``peak_rss``, as a results line stores them."""
        doc = self.outcome.result.model_dump(mode="json")
        if doc["status"] not in ("ok", "exhausted"):
            doc["stderr_tail"] = self.stderr_tail
        doc["peak_rss"] = self.peak_rss
        return doc


def referee_trial(spec: TrialSpec, limits: Limits, plugins: tuple[str, ...], pool: ContestantPool,
                  reg: Any = None, observer: TrialObserver | None = None) -> Refereed:
    """Run ``spec`` against a contestant from ``pool`` that loads ``plugins``.

    ``reg`` resolves the world (the built-ins and plugin suites as data, see
    :func:`~topobench.harness.catalog.referee_registry`).  An option the
    contestant refuses is an :class:`~topobench.errors.OptionError`; a sandbox
    that cannot start, an :class:`~topobench.errors.InfrastructureError`.
    """
    return referee_walks(spec, limits, plugins, pool, reg, observer)[0]


def referee_walks(spec: TrialSpec, limits: Limits, plugins: tuple[str, ...], pool: ContestantPool,
                  reg: Any = None, observer: TrialObserver | None = None, walks: int = 1) -> list[Refereed]:
    """:func:`referee_trial`, and with ``walks > 1`` the same trial again on the same
    contestant child: a fresh manager, the same strategy object reset again
    (``topobench check``'s determinism test).  Each walk has its own limits."""
    from ..plugins import builtin_registry

    zygote = pool.zygote(plugins)
    request = {"strategy": spec.strategy, "strategy_options": spec.strategy_options, "manager": spec.manager,
               "manager_options": spec.manager_options, "memory_mb": limits.memory_mb,
               "spin_s": pool.spin_s}
    try:
        conn, offset = zygote.begin(request, limits)
    except OSError:
        zygote.close()  # died between trials (e.g. a killpg of the last one): a fresh one
        zygote = pool.zygote(plugins)
        conn, offset = zygote.begin(request, limits)
    done: list[Refereed] = []
    try:
        try:
            conn.hello()
        except TrialFault:
            pass  # kept in conn.fault: the trial reports it at its first call
        for k in range(walks):
            if k:
                if conn.fault is not None:
                    break
                conn.deadline = time.monotonic() + limits.time_limit_s
                try:
                    conn.again()
                except TrialFault:
                    pass
            outcome = run_trial(spec, reg or builtin_registry(), observer=observer if k == 0 else None,
                                agents=lambda stop, robot: (RemoteStrategy(conn), RemoteManager(conn, stop, robot)))
            final = conn.final
            done.append(Refereed(outcome, final.stats.peak_rss or None if final is not None else None, None,
                                 final.stats if final is not None else None, conn.exc))
    finally:
        tail = zygote.tail(offset)
        broken = zygote.end(conn)
    for r in done:
        if broken is not None:
            r.outcome.result = TrialResult(status=broken.status, reason=str(broken))
            r.peak_rss = None
        if r.outcome.result.status not in ("ok", "exhausted"):
            r.stderr_tail = tail
    return done
