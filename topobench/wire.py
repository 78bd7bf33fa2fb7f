"""The referee-contestant wire format: small binary frames on a socket.

Both sides of a trial speak it over one ``AF_UNIX`` ``SOCK_SEQPACKET`` socket
pair made for that trial alone, so message boundaries are the kernel's (no
framing to get out of step) and nothing left over from one trial can be read in
the next.  It never uses stdout or stderr: a plugin's ``print`` goes to the
contestant's output file and breaks nothing.

A frame is one tag byte and a ``struct``-packed body.  The per-step frames
are fixed-size except for the feature vector, and cost a few microseconds to
pack and unpack; bulky data (the ranked hypotheses at the end, recording
snapshots, error reports) travels as a JSON *blob* split into chunks, which
the referee bounds and validates strictly (:mod:`topobench.harness.referee`).

Referee to contestant:

``R`` RESET(seed) | ``S`` START(mode, observation) | ``U`` UPDATE(mode, action,
observation) | ``P`` snapshot request | ``A`` AGAIN (a fresh manager, the same
strategy object: ``topobench check``'s second-reset test) | ``N`` NEXT (the
trial is over; build a fresh strategy and manager for the next trial of the
batch, answered ``K`` or ``q``)

``mode`` says what the contestant does after the manager has taken the
observation: :data:`ACT` (ask the strategy for the next action),
:data:`FINISH` (the walk is over: send the final blob with the ranked
hypotheses) or :data:`FINISH_BARE` (over after a failure: statistics only).

Contestant to referee:

``K`` done | ``a`` action | ``h`` HALT | ``b`` a value that is not an int (its
``repr``) | ``x`` the manager's set is exhausted | ``e`` a failure (a blob
follows: who, status, reason) | ``+``/``=`` blob chunks (``=`` is the last) |
``q`` retired (the answer to NEXT of a child that takes no more trials; it exits).
After every reply that ends the walk the contestant sends the final blob.

A zygote's control socket (not a trial's) carries ``F`` (fork a child for this
request, its socket attached), ``X`` (the child exited, with its status) and,
while a child runs, ``?`` and its answer ``!`` (:data:`PING`, :data:`PONG`).
"""

from __future__ import annotations

import json
import os
import select
import socket
import struct
import time
from typing import Any

RESET, START, UPDATE, SNAP, AGAIN, NEXT = b"R", b"S", b"U", b"P", b"A", b"N"
DONE, ACTION, HALTED, BAD, EXHAUSTED, FAILED, MORE, LAST, RETIRED = b"K", b"a", b"h", b"b", b"x", b"e", b"+", b"=", b"q"
ACT, FINISH, FINISH_BARE = 0, 1, 2
PING, PONG = b"?", b"!"  #: on a zygote's control socket: are you alive (your child still running)?

CHUNK = 32 * 1024  #: well under any AF_UNIX datagram limit
MAX_FRAME = CHUNK + 64

_SEED = struct.Struct("<Q")
_OBS = struct.Struct("<IH")  # degree, feature count; then that many doubles
_START = struct.Struct("<B")
_UPDATE = struct.Struct("<Bq")
_ACTION = struct.Struct("<q")


SPIN_S = 100e-6  #: how long a waiting side polls before it sleeps in the kernel
NO_SPIN_ENV = "TOPOBENCH_NO_SPIN"  #: set: never spin (the machine's CPUs are busy with other work)


def socketpair() -> tuple[socket.socket, socket.socket]:
    return socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)


def spin_window(concurrent: int) -> float:
    """The :class:`Spinner` window for ``concurrent`` trials at once in this process.

    Each trial is two processes (referee and contestant); when they outnumber
    the CPUs this process may use, a spinning side would take CPU from a
    working one (measured: ``compete standard`` with 2 workers on 2 CPUs ran
    15 % slower spinning), so it sleeps at once instead.
    """
    return SPIN_S if 2 * concurrent <= len(os.sched_getaffinity(0)) and os.environ.get(NO_SPIN_ENV) is None else 0.0


class Spinner:
    """Waits for a frame by polling for up to :data:`SPIN_S` before sleeping.

    Why: a process that blocks in ``recv`` gives its CPU up, and on a virtual
    machine an idle CPU halts; waking it again for the peer's reply costs tens
    of microseconds (measured here: a 60 us round trip between two idle
    processes, 5 us when either side keeps its CPU busy), several times the
    work of a cheap step.  So the waiting side first polls the socket for a
    short window.  It is adaptive, like an adaptive mutex: once a wait outlasts
    the window (a slow strategy or manager, a big N) it stops spinning, and it
    spins again only after a blocking wait that was shorter than the window —
    so a slow peer costs at most one window of CPU, not one per step.
    """

    def __init__(self, sock: socket.socket, window_s: float = SPIN_S) -> None:
        self.sock = sock
        self._poll = select.poll()
        self._poll.register(sock.fileno(), select.POLLIN)
        self.window = window_s
        self.spinning = window_s > 0

    def recv(self) -> bytes:
        """The next frame: ``sock.recv`` once the socket is readable, or after the
        window in the socket's own blocking or timeout mode."""
        if self.spinning:
            end = time.perf_counter() + self.window
            poll = self._poll.poll
            while not poll(0):
                if time.perf_counter() > end:
                    self.spinning = False
                    break
            else:
                return self.sock.recv(MAX_FRAME)
        t0 = time.perf_counter()
        frame = self.sock.recv(MAX_FRAME)
        self.spinning = time.perf_counter() - t0 < self.window  # never with a window of 0
        return frame


def pack_obs(degree: int, features: tuple[float, ...] | None) -> bytes:
    if features is None:
        return _OBS.pack(degree, 0xFFFF)
    return _OBS.pack(degree, len(features)) + struct.pack(f"<{len(features)}d", *features)


def unpack_obs(body: bytes, offset: int) -> tuple[int, tuple[float, ...] | None]:
    degree, n = _OBS.unpack_from(body, offset)
    if n == 0xFFFF:
        return degree, None
    return degree, struct.unpack_from(f"<{n}d", body, offset + _OBS.size)


def reset(seed: int) -> bytes:
    return RESET + _SEED.pack(seed)


def start(mode: int, obs: bytes) -> bytes:
    return START + _START.pack(mode) + obs


def update(mode: int, action: int, obs: bytes) -> bytes:
    return UPDATE + _UPDATE.pack(mode, action) + obs


def action(r: int) -> bytes:
    return ACTION + _ACTION.pack(r)


def unpack_seed(frame: bytes) -> int:
    return _SEED.unpack_from(frame, 1)[0]


def unpack_start(frame: bytes) -> tuple[int, tuple[int, tuple[float, ...] | None]]:
    return frame[1], unpack_obs(frame, 1 + _START.size)


def unpack_update(frame: bytes) -> tuple[int, int, tuple[int, tuple[float, ...] | None]]:
    mode, a = _UPDATE.unpack_from(frame, 1)
    return mode, a, unpack_obs(frame, 1 + _UPDATE.size)


def unpack_action(frame: bytes) -> int:
    return _ACTION.unpack_from(frame, 1)[0]


def send_blob(sock: socket.socket, doc: Any) -> None:
    """``doc`` as JSON in chunks; the last chunk's tag is ``=``."""
    data = json.dumps(doc, separators=(",", ":")).encode()
    for i in range(0, max(len(data), 1), CHUNK):
        part = data[i:i + CHUNK]
        sock.sendall((LAST if i + CHUNK >= len(data) else MORE) + part)


class WireError(Exception):
    """The peer broke the protocol (an unexpected frame, an oversized blob)."""


def recv_blob(sock: socket.socket, first: bytes, max_bytes: int) -> bytes:
    """The bytes of a blob whose first chunk frame is ``first``; at most ``max_bytes``
    (a larger blob is a :class:`WireError`, read no further)."""
    parts, size, frame = [], 0, first
    while True:
        tag = frame[:1]
        if tag not in (MORE, LAST):
            raise WireError(f"expected a blob chunk, got frame {tag!r}")
        size += len(frame) - 1
        if size > max_bytes:
            raise WireError(f"a blob larger than {max_bytes} bytes")
        parts.append(frame[1:])
        if tag == LAST:
            return b"".join(parts)
        frame = sock.recv(MAX_FRAME)
        if not frame:
            raise EOFError("the peer closed the socket inside a blob")
