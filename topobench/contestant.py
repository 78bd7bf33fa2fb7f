"""The contestant: the only process that runs plugin code.

Started by the referee as a fresh interpreter, ``python -P -m
topobench.contestant`` (``-P``: nothing is imported from the working folder),
inside the sandbox (:mod:`topobench.harness.sandbox`); it is never forked from
a process that holds a world, a robot or results, so nothing of the ground
truth exists in its address space.  Two modes:

``--discover PLUGIN --fd N``
    Load the built-ins and the one plugin (entry point) ``PLUGIN``, and answer
    one request on socket ``N`` with data only: its entries (kind, name,
    description, options JSON schema), its load failure if any, its suites'
    worlds (native JSON), and, for each ``(kind, name, options)`` the request
    names, the validated options or a one-line error.  One process per plugin,
    so one plugin's import-time code cannot touch another's metadata.

``--zygote --fd N --plugins A,B [--cpu C]``
    Import the built-ins, warm the compiled kernels and load exactly the
    plugins ``A,B`` (those providing one trial's strategy and manager; none for
    the built-ins), then fork one child per trial on request.  A plugin's
    import-time code therefore runs only in the zygote of its own entry and
    reaches no other entry's trials.  The request carries a fresh socket (by
    ``SCM_RIGHTS``) on which the child speaks :mod:`topobench.wire` with the
    referee; the zygote reports the child's exit status when it ends.  With
    ``--cpu`` it and its children run on that CPU only (the referee's thread
    runs there too: see :class:`~topobench.harness.referee.ContestantPool`).

A child runs a *batch* of trials of one entry, one after another: after the
first, each ``NEXT`` frame drops the last trial's strategy and manager and
builds fresh ones from the same options (the strategy is then reset with the
trial's seed, as always).  What the trials of a batch share is the process —
module globals, class attributes, caches, threads a plugin started — and
nothing else; the referee kills every other process of the sandbox between
them.  A child retires (answers ``q`` and exits, and the referee forks a fresh
one) when it cannot give the next trial what a fresh child would: when it
holds more than :data:`RETIRE_GROWTH_MB` more memory than it did when it was
forked, or when its peak resident memory cannot be reset here.

The child caps its address space (``RLIMIT_AS``: its size at the trial's start
plus the trial's memory budget) so a memory hog meets ``MemoryError`` — status
``oom``; the sandbox's budget over all the contestant's processes is the real
bound.  Each trial reports its own peak resident memory: ``VmHWM``, reset
before every trial by writing ``5`` to ``/proc/self/clear_refs`` (Linux).
Everything the child reports is a claim: the referee validates it.
"""

from __future__ import annotations

import argparse
import json
import numbers
import os
import resource
import select
import socket
import sys
import time
import traceback
from typing import Any

from . import wire

MAX_REQUEST = 64 * 2**20
#: a child whose resident memory or address space grew by more than this since it was forked
#: retires before its next trial, so what earlier trials of a batch left behind (allocator
#: arenas, caches) never takes more than this from a later trial's memory budget
RETIRE_GROWTH_MB = 64
UNKNOWN_OPTION = {"__no_such_option__": 1}  #: ``topobench check``'s probe of an options model


def _registry(plugins: list[str]) -> Any:
    from importlib import metadata

    from .hookspecs import PROJECT
    from .plugins import load_registry

    eps = [ep for ep in metadata.entry_points(group=PROJECT) if ep.name in set(plugins)]
    return load_registry(entry_points=eps)


def _failure(who: str, exc: BaseException) -> dict[str, Any]:
    from .errors import OptionError, TopobenchError, one_line

    traceback.print_exception(exc)
    if isinstance(exc, MemoryError):
        return {"who": who, "status": "oom", "reason": f"{who} ran out of memory (MemoryError)"}
    if isinstance(exc, OptionError):
        return {"who": who, "status": "options", "reason": str(exc)}
    return {"who": who, "status": "error", "exc": type(exc).__name__,
            "reason": str(exc) if isinstance(exc, TopobenchError) else f"{who} raised {one_line(exc)}"}


# --- discovery -----------------------------------------------------------------------

def discover(plugin: str, sock: socket.socket) -> None:
    from .plugins import PluginConflictError

    frame = sock.recv(wire.MAX_FRAME)
    request = json.loads(wire.recv_blob(sock, frame, MAX_REQUEST)) if frame else {}
    sock.sendall(wire.DONE)  # started: from here on, a hang or a death is the plugin's doing
    doc: dict[str, Any] = {"plugin": plugin, "entries": [], "failures": [], "validated": [], "suites": []}
    try:
        reg = _registry([plugin])
    except PluginConflictError as exc:
        doc["conflict"] = str(exc)
        wire.send_blob(sock, doc)
        return
    doc["failures"] = [list(f) for f in reg.failures]
    if plugin not in reg.plugins and not any(f[0] == plugin for f in reg.failures):
        doc["failures"].append([plugin, "its entry point is not visible inside the contestant's sandbox (are its "
                                        "files readable there?)"])
    mine = [e for e in reg.all() if e.plugin == plugin]
    doc["entries"] = [e.describe() for e in mine if e.kind != "suite"]
    wanted = [[e.kind, e.name, {}] for e in mine if e.kind != "suite"]
    for kind, name, options in request.get("validate", []):
        wanted += [[kind, e.name, options] for e in mine if e.kind == kind and name in (e.name, "*")]
    for kind, name, options in wanted:
        entry = next(e for e in mine if e.kind == kind and e.name == name)
        try:
            if options == UNKNOWN_OPTION:  # the check's probe: does the model itself refuse unknown keys?
                normal = entry.options(**options).model_dump(mode="json")
            else:
                normal = entry.make_options(options).model_dump(mode="json")
            doc["validated"].append([kind, name, options, normal, None])
        except Exception as exc:  # noqa: BLE001 - a plugin's options model may raise anything
            doc["validated"].append([kind, name, options, None, _failure(f"{kind} {name!r}", exc)["reason"]])
    for e in mine:
        if e.kind != "suite":
            continue
        try:
            suite = e.create()
            worlds = [suite[i].to_spec().model_dump(mode="json") for i in range(len(suite))]
            doc["suites"].append({"name": e.name, "version": str(suite.version), "description": e.description,
                                  "worlds": worlds})
        except Exception as exc:  # noqa: BLE001
            doc["failures"].append([plugin, f"suite {e.name!r}: {_failure('suite', exc)['reason']}"])
    wire.send_blob(sock, doc)


# --- the zygote and its trial children -------------------------------------------------

def zygote(plugins: list[str], ctl: socket.socket, cpu: int | None = None) -> None:
    if cpu is not None:  # its children inherit it: each trial shares its referee's CPU
        try:
            os.sched_setaffinity(0, {cpu})
        except (AttributeError, OSError):
            pass
    import gc

    from .harness import kernels

    try:
        kernels.warm()  # the built-in kernels, compiled or loaded once here for every child
    except Exception:  # noqa: BLE001 - then each child loads what its trials use
        pass

    reg = _registry(plugins)
    gc.collect()
    gc.freeze()  # the children's collector then never writes to (and copies) the zygote's pages
    wire.send_blob(ctl, {"plugins": reg.plugins, "failures": [list(f) for f in reg.failures],
                         "pings": hasattr(os, "pidfd_open")})
    while True:
        try:
            msg, fds, _flags, _addr = socket.recv_fds(ctl, wire.MAX_FRAME, 1)
        except OSError:
            return
        if not msg:
            return
        if msg[:1] != b"F" or len(fds) != 1:
            for fd in fds:
                os.close(fd)
            continue
        request = json.loads(msg[1:])
        sys.stdout.flush()
        sys.stderr.flush()
        pid = os.fork()
        if pid == 0:
            ctl.close()
            code = 0
            try:
                child(socket.socket(fileno=fds[0]), request, reg)
            except BaseException:  # noqa: BLE001 - the child reports through its socket; nothing else
                code = 1
            finally:
                sys.stdout.flush()
                sys.stderr.flush()
                os._exit(code)
        os.close(fds[0])
        status = _await_child(ctl, pid)
        while True:  # orphans of the trial: reap them too
            try:
                if os.waitpid(-1, os.WNOHANG)[0] == 0:
                    break
            except ChildProcessError:
                break
        ctl.sendall(b"X" + str(os.waitstatus_to_exitcode(status)).encode())


def _await_child(ctl: socket.socket, pid: int) -> int:
    """Wait for the trial child to exit, answering the referee's pings (``?`` with ``!``)
    meanwhile: between two trials of a batch an answer proves that this zygote outlived
    the last one — a process with a SIGKILL pending (sent by a trial's ``killpg``) runs
    no more code, though its exit may take a while."""
    try:
        pidfd = os.pidfd_open(pid)
    except OSError:
        return os.waitpid(pid, 0)[1]
    try:
        while True:
            ready, _, _ = select.select([ctl, pidfd], [], [])
            if pidfd in ready:
                return os.waitpid(pid, 0)[1]
            if ctl.recv(64) == wire.PING:
                ctl.sendall(wire.PONG)
    finally:
        os.close(pidfd)


class _Clock:
    """Calls and seconds of one method, the first call (a warm-up) apart from the max."""

    def __init__(self) -> None:
        self.n, self.total, self.max = 0, 0.0, 0.0

    def add(self, seconds: float) -> None:
        self.n += 1
        self.total += seconds
        if self.n > 1 and seconds > self.max:
            self.max = seconds

    def doc(self) -> list[float]:
        return [self.n, self.total, self.max]


def _status_bytes(field: str) -> int | None:
    """A ``kB`` field of ``/proc/self/status`` (``VmHWM``, ``VmRSS``, ``VmSize``) in bytes, or None."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith(field + ":"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return None


def peak_rss() -> int:
    """This process's peak resident memory since it was forked or last reset (``VmHWM``;
    ``ru_maxrss`` where there is no ``/proc``)."""
    hwm = _status_bytes("VmHWM")
    return hwm if hwm is not None else resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024


def reset_peak_rss() -> bool:
    """Start the peak over at the current resident memory (``5`` to ``/proc/self/clear_refs``
    resets ``VmHWM``, and nothing else); whether that worked — then each trial of a
    batch measures its own peak."""
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
    except OSError:
        return False
    hwm, rss = _status_bytes("VmHWM"), _status_bytes("VmRSS")
    return hwm is not None and rss is not None and hwm <= rss + 2**20


class _Footprint:
    """The child's memory when it was forked, and the limits that give each trial of a
    batch the budget a fresh child would have (within :data:`RETIRE_GROWTH_MB`)."""

    def __init__(self, budget_mb: int) -> None:
        from .harness.isolation import _vm_size  # the same cap as a trusted trial process

        self.vm_size = _vm_size
        self.budget = budget_mb * 2**20
        self.slack = RETIRE_GROWTH_MB * 2**20
        self.vm0 = _vm_size()
        self.rss0 = _status_bytes("VmRSS") or 0
        inherited = resource.getrlimit(resource.RLIMIT_AS)[1]  # the sandbox's cap per process: never above it
        self.hard = self.vm0 + self.budget + self.slack
        if inherited != resource.RLIM_INFINITY:
            self.hard = min(self.hard, inherited)
        self._cap(self.vm0)
        self.resets = reset_peak_rss()

    def _cap(self, vm: int) -> None:
        limit = min(vm + self.budget, self.hard)
        try:
            resource.setrlimit(resource.RLIMIT_AS, (limit, self.hard))
        except (ValueError, OSError):
            pass

    def renew(self) -> bool:
        """Before another trial (the last one's objects collected): cap the address space
        afresh and reset the peak, or False when this child should retire instead."""
        vm, rss = self.vm_size(), _status_bytes("VmRSS")
        if not self.resets or rss is None or vm - self.vm0 > self.slack or rss - self.rss0 > self.slack:
            return False
        self._cap(vm)
        return reset_peak_rss()


def _stats(manager: Any, clocks: dict[str, _Clock] | None = None) -> dict[str, Any]:
    out: dict[str, Any] = {"peak_rss": peak_rss()}
    for name, clock in (clocks or {}).items():
        out[name] = clock.doc()
    for name, cast in (("max_held", int), ("peak_bytes", int), ("wall_s", float)):
        try:
            out[name] = cast(getattr(manager, name, 0))
        except Exception:  # noqa: BLE001 - a report the referee does without
            out[name] = 0
    return out


class _Session:
    """One child: the strategy and manager of a trial, driven frame by frame."""

    def __init__(self, sock: socket.socket, request: dict[str, Any], reg: Any) -> None:
        from .belief import Belief
        from .protocols import HALT, Observation, Strategy

        self.sock, self.request, self.reg = sock, request, reg
        self.HALT, self.Observation, self.Belief, self.Strategy = HALT, Observation, Belief, Strategy
        self.plain: dict[int, Any] = {}
        self.s_entry = reg.get("strategy", request["strategy"])
        self.m_entry = reg.get("manager", request["manager"])
        self.s_opts = self.s_entry.make_options(request["strategy_options"])
        self.m_opts = self.m_entry.make_options(request["manager_options"])
        self.build()

    def build(self) -> None:
        """A trial's own strategy and manager, and clocks."""
        self.strategy = self.s_entry.create(self.s_opts)
        if not isinstance(self.strategy, self.Strategy):
            raise TypeError(f"strategy {self.request['strategy']!r}: {type(self.strategy).__name__} does not "
                            "implement reset(seed) and act(observation, belief)")
        self.clocks = {"act": _Clock(), "update": _Clock()}
        self.new_manager()

    def next(self, footprint: _Footprint) -> bool:
        """The next trial of the batch: the last one's objects dropped and collected, then
        fresh ones built, or False (and nothing built) when the child should retire."""
        import gc

        self.strategy = self.manager = self.belief = None
        gc.collect()
        if not footprint.renew():
            return False
        self.build()
        return True

    def new_manager(self) -> None:
        from .protocols import HypothesisManager

        self.manager = self.m_entry.create(self.m_opts)
        if not isinstance(self.manager, HypothesisManager):
            raise TypeError(f"manager {self.request['manager']!r}: {type(self.manager).__name__} does not implement "
                            "start, update, ranked and held")
        self.belief = self.Belief(self.manager.ranked, lambda: self.manager.held)

    def obs(self, degree: int, features: tuple[float, ...] | None) -> Any:
        """The observation as the strategy and manager get it; one immutable object per
        degree when there are no features (building one costs more than a cheap step's update)."""
        if features is not None:
            return self.Observation.model_construct(degree=degree, features=features)
        obs = self.plain.get(degree)
        if obs is None:
            obs = self.plain[degree] = self.Observation.model_construct(degree=degree, features=None)
        return obs

    def fail(self, who: str, exc: BaseException, final: bool = True) -> None:
        wire.send_blob(self.sock, _failure(who, exc))
        if final:
            self.final(False)

    def final(self, with_ranked: bool) -> None:
        for stream in (sys.stdout, sys.stderr):  # the trial's output is all in the file before its tail is read
            try:
                stream.flush()
            except Exception:  # noqa: BLE001 - a plugin may have replaced the stream
                pass
        doc: dict[str, Any] = {"stats": _stats(self.manager, self.clocks)}
        if with_ranked:
            try:
                doc["ranked"] = self.manager.ranked()
            except BaseException as exc:  # noqa: BLE001
                doc["error"] = _failure(f"manager {self.request['manager']!r}", exc)
        wire.send_blob(self.sock, doc)

    def after(self, mode: int, obs: Any) -> None:
        sock = self.sock
        if mode == wire.FINISH_BARE:
            sock.sendall(wire.DONE)
            self.final(False)
            return
        if mode == wire.FINISH:
            sock.sendall(wire.DONE)
            self.final(True)
            return
        try:
            t0 = time.perf_counter()
            raw = self.strategy.act(obs, self.belief)
            self.clocks["act"].add(time.perf_counter() - t0)
        except BaseException as exc:  # noqa: BLE001
            sock.sendall(wire.FAILED)
            self.fail(f"strategy {self.request['strategy']!r}", exc)
            return
        if raw is self.HALT:
            sock.sendall(wire.HALTED)
            self.final(True)
        elif isinstance(raw, numbers.Integral) and not isinstance(raw, bool) and -2**63 <= int(raw) < 2**63:
            sock.sendall(wire.action(int(raw)))
        else:
            sock.sendall(wire.BAD + repr(raw)[:200].encode("utf-8", "replace"))
            self.final(False)

    def serve(self, footprint: _Footprint) -> None:
        sock = self.sock
        who_m = f"manager {self.request['manager']!r}"
        spinner = wire.Spinner(sock, float(self.request.get("spin_s", 0.0)))
        while True:
            frame = spinner.recv()
            if not frame:
                return
            tag = frame[:1]
            if tag == wire.UPDATE:
                mode, a, (degree, features) = wire.unpack_update(frame)
                obs = self.obs(degree, features)
                try:
                    t0 = time.perf_counter()
                    self.manager.update(a, obs)
                    self.clocks["update"].add(time.perf_counter() - t0)
                except BaseException as exc:  # noqa: BLE001
                    sock.sendall(wire.FAILED)
                    self.fail(who_m, exc)
                    continue
                self.belief.invalidate()
                if getattr(self.manager, "status", "ok") == "exhausted":
                    sock.sendall(wire.EXHAUSTED)
                    self.final(False)
                    continue
                self.after(mode, obs)
            elif tag == wire.RESET:
                try:
                    self.strategy.reset(wire.unpack_seed(frame))
                    sock.sendall(wire.DONE)
                except BaseException as exc:  # noqa: BLE001
                    sock.sendall(wire.FAILED)
                    self.fail(f"strategy {self.request['strategy']!r}", exc, final=False)
            elif tag == wire.START:
                mode, (degree, features) = wire.unpack_start(frame)
                obs = self.obs(degree, features)
                try:
                    self.manager.start(obs)
                except BaseException as exc:  # noqa: BLE001
                    sock.sendall(wire.FAILED)
                    self.fail(who_m, exc)
                    continue
                self.after(mode, obs)
            elif tag == wire.SNAP:
                try:
                    doc = {"held": int(self.manager.held), "ranked": self.manager.ranked(),
                           "status": str(getattr(self.manager, "status", "ok")),
                           "recoveries": [list(r) for r in getattr(self.manager, "recoveries", [])]}
                except BaseException as exc:  # noqa: BLE001
                    sock.sendall(wire.FAILED)
                    self.fail(who_m, exc, final=False)
                    continue
                sock.sendall(wire.DONE)
                wire.send_blob(sock, doc)
            elif tag == wire.AGAIN:
                try:
                    self.new_manager()
                    sock.sendall(wire.DONE)
                except BaseException as exc:  # noqa: BLE001
                    sock.sendall(wire.FAILED)
                    self.fail(who_m, exc, final=False)
            elif tag == wire.NEXT:
                try:
                    if not self.next(footprint):
                        sock.sendall(wire.RETIRED)
                        return
                    sock.sendall(wire.DONE)
                except BaseException as exc:  # noqa: BLE001
                    sock.sendall(wire.FAILED)
                    self.fail("building the strategy and manager", exc, final=False)


def child(sock: socket.socket, request: dict[str, Any], reg: Any) -> None:
    """Build the first trial's strategy and manager, say hello (``K``, or ``e`` and
    why not), then serve the referee's frames — the batch's trials, each after a
    ``NEXT`` — until it closes the socket or the child retires."""
    footprint = _Footprint(int(request["memory_mb"]))
    try:
        session = _Session(sock, request, reg)
    except BaseException as exc:  # noqa: BLE001
        sock.sendall(wire.FAILED)
        wire.send_blob(sock, _failure("building the strategy and manager", exc))
        return
    sock.sendall(wire.DONE)
    session.serve(footprint)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(prog="python -P -m topobench.contestant")
    ap.add_argument("--fd", type=int, required=True, help="the socket passed by the referee")
    group = ap.add_mutually_exclusive_group(required=True)
    group.add_argument("--discover", metavar="PLUGIN")
    group.add_argument("--zygote", action="store_true")
    ap.add_argument("--plugins", default="", help="comma-separated entry point names the zygote loads")
    ap.add_argument("--cpu", type=int, default=None, help="the CPU the zygote and its children run on")
    args = ap.parse_args(argv)
    sock = socket.socket(fileno=args.fd)
    if args.discover is not None:
        discover(args.discover, sock)
    else:
        zygote([p for p in args.plugins.split(",") if p], sock, args.cpu)


if __name__ == "__main__":
    main()
