"""The sandboxes' primed numba cache: primed once per interpreter and source state, whatever name
the interpreter is called by."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from topobench.harness import numba_cache


@pytest.fixture
def primes(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> list[list[str]]:
    """The priming subprocesses started (recorded, not run: each would load every kernel), in a
    cache folder of the test's own, as a new process (nothing primed yet) sees it."""
    monkeypatch.setenv("TOPOBENCH_NUMBA_CACHE", str(tmp_path / "cache"))
    monkeypatch.setattr(numba_cache, "_PRIMED", {})
    started: list[list[str]] = []

    def run(cmd: list[str], **kwargs: object) -> subprocess.CompletedProcess[str]:
        started.append(cmd)
        return subprocess.CompletedProcess(cmd, 0, "", "")

    monkeypatch.setattr(numba_cache.subprocess, "run", run)
    return started


def _venv(folder: Path) -> tuple[str, str]:
    """A venv's two names for its interpreter, as ``python -m venv`` makes them: ``python3`` a link
    to the base interpreter, ``python`` a link to ``python3``."""
    bin_ = folder / "bin"
    bin_.mkdir(parents=True)
    os.symlink(os.path.realpath(sys.executable), bin_ / "python3")
    os.symlink("python3", bin_ / "python")
    return str(bin_ / "python"), str(bin_ / "python3")


def test_a_venvs_python_and_python3_share_one_priming(primes, monkeypatch, tmp_path):
    python, python3 = _venv(tmp_path / "venv")
    numba_cache.prime_numba_cache(python)
    assert len(primes) == 1 and primes[0][0] == python
    for name in (python3, python, python3):  # each a new process, alternating as the test suite's do
        monkeypatch.setattr(numba_cache, "_PRIMED", {})
        numba_cache.prime_numba_cache(name)
    assert len(primes) == 1  # the stamp written for one name holds for the other


def test_another_venv_or_a_changed_source_primes_again(primes, monkeypatch, tmp_path):
    python, _ = _venv(tmp_path / "venv")
    other, _ = _venv(tmp_path / "other")
    numba_cache.prime_numba_cache(python)
    monkeypatch.setattr(numba_cache, "_PRIMED", {})
    numba_cache.prime_numba_cache(other)  # another venv (another site-packages): its own priming
    assert [cmd[0] for cmd in primes] == [python, other]
    monkeypatch.setattr(numba_cache, "_PRIMED", {})
    monkeypatch.setattr(numba_cache, "source_stamp", lambda: "edited")
    numba_cache.prime_numba_cache(other)
    assert [cmd[0] for cmd in primes] == [python, other, other]
