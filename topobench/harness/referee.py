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
loaded only the plugins of one entry, and forks children that run trials.
Forking and setting up a child costs ~20 ms, as much as a short trial, so a
child runs a *batch* of trials of one entry (:class:`Batch`), each with a
fresh strategy and manager, its own limits, status and peak memory.  Each
step is one round trip: the referee knows, when it sends an observation,
whether the walk goes on (:func:`~topobench.harness.trial.continues`), so the
contestant updates its manager and asks its strategy for the next action in
one go; when the walk ends it sends the final hypotheses unasked.  After
every trial every process of the sandbox but the zygote and the batch's child
is killed, so nothing a trial starts outlives it.

Batches.  A child goes on to the batch's next trial only after a trial that
ended ``ok`` or ``exhausted`` within the sandbox's budget; any other ending —
a failure, a timeout, a death, ``oom`` — ends the child as it ends a trial
today, and the rest of the batch runs in a fresh child (never lost, never run
twice).  What trials of one batch share is the child's process: a plugin
could carry state from one trial to the next in module globals (it sees
nothing of the truth either way, and everything it could learn so is in the
installed suites it can read anyway); for an honest plugin — one whose every
choice comes from ``reset(seed)``, as ``topobench check`` tests — the records
are those of one child per trial, and ``compete --batch 1`` runs exactly that.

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

import itertools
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
from ..stop import StopRule, parse_stop
from ..worlds.world import World
from .catalog import contestant_argv, contestant_env
from .isolation import STDERR_TAIL, Limits
from .trial import TrialObserver, TrialOutcome, continues, run_trial
from .worlds import resolve_world

ZYGOTE_START_S = 300.0  #: a first run on a machine compiles the kernels (about a minute), under load more
ZYGOTE_OVERHEAD_MB = 512  #: the zygote's own interpreter, inside the sandbox's one budget
MAX_HYPOTHESES = 1 << 20
MAX_VERTICES = 1 << 20
MAX_BLOB_BYTES = 512 * 2**20
ZYGOTES_PER_SLOT = 6
OK = ("ok", "exhausted")  #: the statuses after which a child may run the batch's next trial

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
        # every port an edge or a gateway names, in order: checked at once (a recorded run
        # validates the whole held set every step), and walked one by one only to name the
        # first one that is wrong
        ports = [q for v, p, w, s in self.edges for q in ((v, p), (w, s))]
        ports += self.pending_ports
        if not (all(v < n and p < deg[v] for v, p in ports) and len(set(ports)) == len(ports)):
            seen: set[tuple[int, int]] = set()
            for v, p in ports:
                if v >= n or p >= deg[v]:
                    raise ValueError(f"port ({v}, {p}) does not exist")
                if (v, p) in seen:
                    raise ValueError(f"port ({v}, {p}) is used twice")
                seen.add((v, p))
        if len(ports) != sum(deg):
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


_RANKED = TypeAdapter(list[Hypothesis])


def _dump(ranked: list[Hypothesis]) -> list[dict[str, Any]]:
    """The validated hypotheses as the scorer's dicts (one serializer call for the list:
    a sixth of the time of one per hypothesis, ~1 ms at N = 100)."""
    return _RANKED.dump_python(ranked, mode="json")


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
        self._greeted(self._recv())

    def next(self) -> bool:
        """Ask a child that ran the last trial of the batch for the next one: True when
        it is ready (or failed to be, kept in :attr:`fault` for the trial's first
        call), False when it retired and the trial needs a fresh child."""
        try:
            self._send(wire.NEXT)
            frame = self._recv()
        except TrialFault:
            return True
        if frame[:1] == wire.RETIRED:
            return False
        self._greeted(frame)
        return True

    def _greeted(self, frame: bytes) -> None:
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

    def rank_of(self, hyp: dict[str, Any]) -> int | None:
        """``lineage_rank(hyp, self.ranked())``, compared on the validated models instead of
        exporting the whole held set as dicts (a recording asks at every step: that export was
        a fifth of a recorded step's cost)."""
        key = (hyp["vertices"], hyp["pending"], list(hyp["degrees"]), [tuple(e) for e in hyp["edges"]],
               [tuple(q) for q in hyp["pending_ports"]], tuple(hyp["position"]))
        for i, h in enumerate(self._ranked()):
            if (h.vertices, h.pending, h.degrees, h.edges, h.pending_ports, h.position) == key:
                return i + 1
        return None

    def has_closed(self) -> bool:
        return any(h.closed for h in self._ranked())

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

    def __init__(self, plugins: tuple[str, ...], sandbox: str, memory_mb: int, cpu: int | None = None) -> None:
        from .sandbox import SandboxSpec, launch

        self.plugins = plugins
        self.folder = tempfile.mkdtemp(prefix="topobench-contestant-")
        self.out_path = os.path.join(self.folder, "output")
        self.ctl, theirs = wire.socketpair()
        argv = contestant_argv("--zygote", "--fd", str(theirs.fileno()), "--plugins", ",".join(plugins),
                               *(["--cpu", str(cpu)] if cpu is not None else []))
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
            tail = self.tail()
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
        self.pings = ready.get("pings") is True  #: it answers a ping while its child runs (batches need that)

    @property
    def alive(self) -> bool:
        return self.box is not None and self.box.poll() is None

    def tail(self) -> str | None:
        """The end of the output since the trial began."""
        try:
            with open(self.out_path, "rb") as f:
                f.seek(0, os.SEEK_END)
                size = f.tell()
                f.seek(max(0, size - STDERR_TAIL))
                text = f.read().decode("utf-8", "replace").strip()
        except OSError:
            return None
        return text or None

    def fresh_output(self) -> None:
        """Each trial's output starts afresh (the file is O_APPEND): one trial's prints
        never fill the size limit of the next, and the tail is this trial's alone."""
        try:
            os.truncate(self.out_path, 0)
        except OSError:
            pass

    def begin(self, request: dict[str, Any], limits: Limits) -> Contestant:
        """Fork a child for ``request``; its connection (the first trial's clock starts now)."""
        mine, theirs = wire.socketpair()
        self.fresh_output()
        self.child_exit = None
        try:
            socket.send_fds(self.ctl, [b"F" + json.dumps(request).encode()], [theirs.fileno()])
        except OSError:
            mine.close()
            raise
        finally:
            theirs.close()
        return Contestant(mine, limits, self, request)

    def next_trial(self, conn: Contestant, limits: Limits) -> Contestant | None:
        """The connection for the batch's next trial on the child that ran ``conn``'s
        (its clock starts now), or None when that child retired (then ended here)."""
        nxt = Contestant(conn.sock, limits, self, conn.request)
        self.fresh_output()
        if nxt.next():
            return nxt
        self.end(nxt)  # it exits by itself; whatever it might report now, no trial is running
        return None

    def _child_exit(self, timeout: float) -> int | None:
        if self.child_exit is None:
            self.ctl.settimeout(timeout)
            try:
                msg = self.ctl.recv(64)
            except (socket.timeout, OSError):
                return None
            self._exit_report(msg)
        return self.child_exit

    def _exit_report(self, msg: bytes) -> None:
        if msg[:1] == b"X":
            try:
                self.child_exit = int(msg[1:])
            except ValueError:
                self.child_exit = None

    def ping(self, timeout: float = 2.0) -> bool:
        """Whether the zygote answers while its child runs: it ran code after the
        trial, so no SIGKILL was pending on it (its exit can lag the signal by tens
        of milliseconds).  A child exit reported meanwhile is noted, and is a no."""
        if not self.pings:
            return False
        self.ctl.settimeout(timeout)
        try:
            self.ctl.sendall(wire.PING)
            msg = self.ctl.recv(64)
        except (socket.timeout, OSError):
            return False
        self._exit_report(msg)
        return msg == wire.PONG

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

    def between(self, conn: Contestant) -> tuple[bool, TrialFault | None]:
        """After a trial that ended well on a child that may run the batch's next one:
        the checks of :meth:`end` without ending the child.  Whether it goes on, and
        a fault that replaces the trial's result (as :meth:`end` returns it).

        The sandbox's budget is measured now, while the child lives, every process
        but the zygote and the child is killed, and then the zygote must answer a
        :meth:`ping`.  Over budget, the child gone or the zygote silent (a trial
        that killed its process group), it is :meth:`end` after all; when the
        trial's leftovers could only be stopped by killing the whole sandbox (a
        fork bomb racing the kills) the trial's result stands, as it does when
        :meth:`end` kills them after the child's exit, and the batch goes on in a
        fresh zygote.
        """
        box = self.box
        child = max(box.command_children(), key=lambda p: p.start, default=None) if box is not None else None
        if box is None or child is None or box.over_budget(now=True) is not None:
            return False, self.end(conn)
        if not box.kill_others(spare=child.pid):
            self.close()
            return False, None
        if not self.ping():
            return False, self.end(conn)
        return True, None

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


NO_PIN_ENV = "TOPOBENCH_NO_PIN"  #: set: never pin referees and their contestants to CPUs


def pin_cpus() -> list[int]:
    """The CPUs to pin referees and their contestants to, in turn: those this process
    may run on; none where that cannot be done or ``$TOPOBENCH_NO_PIN`` is set."""
    if os.environ.get(NO_PIN_ENV) is not None or not hasattr(os, "sched_setaffinity"):
        return []
    return sorted(os.sched_getaffinity(0))


class ContestantPool:
    """Zygotes per executor slot (thread) and plugin set, started on first use,
    replaced when one has died, closed together at the end.

    ``cpus``: each slot's thread and its zygotes (so the children that run its
    trials) share one CPU, the slots taking these CPUs in turn.  A trial's two
    sides take turns — one computes while the other waits — so they never
    compete for that CPU, and each wake-up of the other side is then a switch on
    the same CPU (a few microseconds) instead of waking an idle one (measured
    here: 4.5 us against 167 us per socket round trip, most of a cheap step's
    cost).  Neither side spins then.  :func:`pin_cpus` gives the CPUs to use.
    """

    def __init__(self, sandbox: str = "auto", memory_mb: int = 2048, concurrent: int = 1,
                 cpus: list[int] | None = None) -> None:
        """``concurrent``: how many trials may run at once through this pool
        (it decides whether the two sides spin while they wait, :func:`wire.spin_window`)."""
        from .sandbox import resolve

        self.sandbox = resolve(sandbox)
        self.memory_mb = memory_mb
        self.cpus = list(cpus or [])
        self.spin_s = 0.0 if self.cpus else wire.spin_window(concurrent)
        self._local = threading.local()
        self._all: list[Zygote] = []
        self._lock = threading.Lock()
        self._slots = 0
        self._described: dict[str, Any] | None = None

    def _cpu(self) -> int | None:
        """This slot's CPU, the calling thread pinned to it on first use (None: not pinning)."""
        if not self.cpus:
            return None
        cpu: int | None = getattr(self._local, "cpu", None)
        if cpu is None:
            with self._lock:
                cpu, self._slots = self.cpus[self._slots % len(self.cpus)], self._slots + 1
            try:
                os.sched_setaffinity(0, {cpu})  # Linux: 0 is the calling thread, not the process
            except OSError:
                pass
            self._local.cpu = cpu
        return cpu

    def zygote(self, plugins: tuple[str, ...]) -> Zygote:
        slot: OrderedDict[tuple[str, ...], Zygote] = getattr(self._local, "slot", None) or OrderedDict()
        self._local.slot = slot
        z = slot.get(plugins)
        if z is not None and not z.alive:
            z.close()
            z = None
        if z is None:
            z = Zygote(plugins, self.sandbox, self.memory_mb, self._cpu())
            with self._lock:
                self._all.append(z)
            slot[plugins] = z
            while len(slot) > ZYGOTES_PER_SLOT:
                _, old = slot.popitem(last=False)
                old.close()
        slot.move_to_end(plugins)
        return z

    def describe(self) -> dict[str, Any]:
        """The provenance of its sandboxes (or of those a referee process reported, :meth:`remember`)."""
        with self._lock:
            box = next((z.box for z in self._all if z.box is not None), None)
        if box is not None:
            return box.describe()
        return dict(self._described) if self._described is not None else {"mode": self.sandbox}

    def remember(self, described: dict[str, Any]) -> None:
        """Keep the provenance a pool in another process reported, for :meth:`describe`."""
        if "tool" in described or self._described is None:
            self._described = described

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


def _request(spec: TrialSpec, limits: Limits, pool: ContestantPool) -> dict[str, Any]:
    """What the zygote builds a child for: everything of the trial the contestant side holds."""
    return {"strategy": spec.strategy, "strategy_options": spec.strategy_options, "manager": spec.manager,
            "manager_options": spec.manager_options, "memory_mb": limits.memory_mb, "spin_s": pool.spin_s}


def _open(pool: ContestantPool, plugins: tuple[str, ...], request: dict[str, Any], limits: Limits
          ) -> tuple[Zygote, Contestant]:
    """A fresh child for ``request``, greeted (a failure to build is kept in its ``fault``,
    an option it refuses is an :class:`OptionError`, the child ended)."""
    zygote = pool.zygote(plugins)
    try:
        conn = zygote.begin(request, limits)
    except OSError:
        zygote.close()  # died between trials (e.g. a killpg of the last one): a fresh one
        zygote = pool.zygote(plugins)
        conn = zygote.begin(request, limits)
    try:
        conn.hello()
    except TrialFault:
        pass  # kept in conn.fault: the trial reports it at its first call
    except BaseException:
        zygote.end(conn)
        raise
    return zygote, conn


def _walk(spec: TrialSpec, conn: Contestant, reg: Any, observer: TrialObserver | None,
          world: World | None = None) -> Refereed:
    outcome = run_trial(spec, reg, world=world, observer=observer,
                        agents=lambda stop, robot: (RemoteStrategy(conn), RemoteManager(conn, stop, robot)))
    final = conn.final
    return Refereed(outcome, final.stats.peak_rss or None if final is not None else None, None,
                    final.stats if final is not None else None, conn.exc)


def _settle(zygote: Zygote, conn: Contestant, done: list[Refereed], reuse: bool) -> bool:
    """The end of a child's trial (``done``: its walks): the end-of-trial checks, a fault
    that replaces the results, the output's tail on failed ones.  True when the child
    goes on to the batch's next trial (only if ``reuse`` and every walk ended well)."""
    tail = zygote.tail()
    if reuse and conn.fault is None and all(r.outcome.result.status in OK for r in done):
        goes_on, broken = zygote.between(conn)
    else:
        goes_on, broken = False, zygote.end(conn)
    for r in done:
        if broken is not None:
            r.outcome.result = TrialResult(status=broken.status, reason=str(broken))
            r.peak_rss = None
        if r.outcome.result.status not in OK:
            r.stderr_tail = tail
    return goes_on


def referee_trial(spec: TrialSpec, limits: Limits, plugins: tuple[str, ...], pool: ContestantPool,
                  reg: Any = None, observer: TrialObserver | None = None, batch: "Batch | None" = None) -> Refereed:
    """Run ``spec`` against a contestant from ``pool`` that loads ``plugins``.

    ``reg`` resolves the world (the built-ins and plugin suites as data, see
    :func:`~topobench.harness.catalog.referee_registry`).  An option the
    contestant refuses is an :class:`~topobench.errors.OptionError`; a sandbox
    that cannot start, an :class:`~topobench.errors.InfrastructureError`.
    With ``batch`` the trial runs on the child that ran the batch's last trial
    when it may (:class:`Batch`), else on a fresh one.
    """
    if batch is None:
        return referee_walks(spec, limits, plugins, pool, reg, observer)[0]
    from ..plugins import builtin_registry

    zygote, conn = batch.child(pool, plugins, _request(spec, limits, pool), limits)
    try:
        refereed = _walk(spec, conn, reg or builtin_registry(), observer)
    except BaseException:
        zygote.end(conn)
        raise
    if _settle(zygote, conn, [refereed], reuse=True):
        batch.keep(zygote, conn)
    return refereed


def referee_walks(spec: TrialSpec, limits: Limits, plugins: tuple[str, ...], pool: ContestantPool,
                  reg: Any = None, observer: TrialObserver | None = None, walks: int = 1) -> list[Refereed]:
    """:func:`referee_trial`, and with ``walks > 1`` the same trial again on the same
    contestant child: a fresh manager, the same strategy object reset again
    (``topobench check``'s determinism test).  Each walk has its own limits."""
    from ..plugins import builtin_registry

    reg = reg or builtin_registry()
    # the trial's own input first (a bad stop rule or world is the caller's one-line error):
    # it costs no contestant, whose sandboxed interpreter loads the engine
    parse_stop(spec.stop)
    world = resolve_world(spec.world, reg)
    zygote, conn = _open(pool, plugins, _request(spec, limits, pool), limits)
    done: list[Refereed] = []
    try:
        for k in range(walks):
            if k:
                if conn.fault is not None:
                    break
                conn.deadline = time.monotonic() + limits.time_limit_s
                try:
                    conn.again()
                except TrialFault:
                    pass
            done.append(_walk(spec, conn, reg, observer if k == 0 else None, world))
    finally:
        _settle(zygote, conn, done, reuse=False)
    return done


class Batch:
    """Trials of one entry run one after another on as few contestant children as
    their endings allow: pass it to :func:`referee_trial` for each, from one
    thread, and close it at the end (a context manager).

    Each trial keeps its own wall-time limits (its clock starts when its child
    is asked for it: building its strategy and manager is part of it), status,
    peak memory and output tail.  The child that ran the last trial runs the
    next one when that trial ended ``ok`` or ``exhausted`` within budget, the
    request (strategy, manager, options, memory) is the same, and the child
    does not retire; otherwise the next trial gets a fresh child — so a trial
    that kills, hangs or overloads its child costs only itself.  The records are
    those of :func:`referee_trial` alone for a plugin whose every choice comes
    from ``reset(seed)``.
    """

    _serials = itertools.count()

    def __init__(self) -> None:
        self.serial = next(Batch._serials)  #: tells this batch from the next (for a referee in another process)
        self._zygote: Zygote | None = None
        self._last: Contestant | None = None  # the connection of a child that may run the next trial
        self._plugins: tuple[str, ...] = ()

    def child(self, pool: ContestantPool, plugins: tuple[str, ...], request: dict[str, Any], limits: Limits
              ) -> tuple[Zygote, Contestant]:
        """The zygote and connection for the next trial: the kept child asked for it, or a fresh one."""
        zygote, last, self._zygote, self._last = self._zygote, self._last, None, None
        if zygote is not None and last is not None:
            if zygote.alive and last.request == request and self._plugins == plugins:
                conn = zygote.next_trial(last, limits)
                if conn is not None:
                    return zygote, conn
            else:
                zygote.end(last)
        return _open(pool, plugins, request, limits)

    def keep(self, zygote: Zygote, conn: Contestant) -> None:
        self._zygote, self._last, self._plugins = zygote, conn, zygote.plugins

    def close(self) -> None:
        """End the kept child, if any (the zygote stays in its pool)."""
        zygote, last, self._zygote, self._last = self._zygote, self._last, None, None
        if zygote is not None and last is not None:
            zygote.end(last)

    def __enter__(self) -> "Batch":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()
