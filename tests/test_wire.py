"""The wire's waiting side: poll briefly, then sleep; adaptive to a slow peer."""

from __future__ import annotations

import os
import threading
import time

import pytest

from topobench import wire


def _reply_after(sock, delay_s: float, payload: bytes) -> threading.Thread:
    t = threading.Thread(target=lambda: (time.sleep(delay_s), sock.sendall(payload)))
    t.start()
    return t


def test_a_fast_reply_is_caught_while_spinning():
    mine, theirs = wire.socketpair()
    s = wire.Spinner(mine, window_s=0.5)
    t = _reply_after(theirs, 0.01, b"a")
    assert s.recv() == b"a"
    t.join()
    assert s.spinning  # caught inside the window: keeps spinning


def test_a_slow_reply_stops_the_spinning_and_a_fast_blocking_one_resumes_it():
    mine, theirs = wire.socketpair()
    s = wire.Spinner(mine, window_s=0.02)
    t = _reply_after(theirs, 0.2, b"slow")
    assert s.recv() == b"slow"
    t.join()
    assert not s.spinning  # outlasted the window: the next wait sleeps at once
    theirs.sendall(b"fast")  # already there: the blocking wait is far shorter than the window
    assert s.recv() == b"fast"
    assert s.spinning


def test_window_zero_never_spins_and_blocking_mode_and_timeouts_are_the_sockets():
    mine, theirs = wire.socketpair()
    s = wire.Spinner(mine, window_s=0.0)
    assert not s.spinning
    theirs.sendall(b"x")
    assert s.recv() == b"x" and not s.spinning
    mine.settimeout(0.05)
    with pytest.raises(TimeoutError):
        s.recv()
    theirs.close()
    assert s.recv() == b""  # the peer's end: an empty frame, as from recv


def test_spin_window_is_off_when_trials_outnumber_the_cpus():
    cpus = len(os.sched_getaffinity(0))
    assert wire.spin_window(cpus) == 0.0  # 2 processes per trial: more than the CPUs
    assert wire.spin_window(max(1, cpus // 2)) == (wire.SPIN_S if cpus >= 2 else 0.0)


def test_no_spin_in_the_environment_turns_spinning_off(monkeypatch):
    monkeypatch.setenv(wire.NO_SPIN_ENV, "1")
    assert wire.spin_window(1) == 0.0
    monkeypatch.delenv(wire.NO_SPIN_ENV)
    assert wire.spin_window(1) == (wire.SPIN_S if len(os.sched_getaffinity(0)) >= 2 else 0.0)
