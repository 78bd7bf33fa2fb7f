"""The compiled numba kernels a sandboxed contestant loads.

numba refuses a read-only cache folder ("no locator available"), and a
sandbox sees the filesystem read-only, so each sandbox gets a writable copy,
in its scratch folder, of a cache compiled *outside* every sandbox by
:func:`prime_numba_cache` -- which imports no plugin, so no contestant can
poison what the others load.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import sys
import threading
from pathlib import Path

from ..errors import InfrastructureError
from ..paths import cache_home

#: single-threaded numeric libraries: threads count against a sandbox's task budget
#: (the kernel's RLIMIT_NPROC counts threads) and would share one CPU anyway
THREAD_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1",
              "NUMBA_NUM_THREADS": "1"}


def numba_cache_dir() -> Path:
    """Where this installation's compiled numba kernels are cached for sandboxes
    (``TOPOBENCH_NUMBA_CACHE`` overrides): outside every sandbox, written only by
    :func:`prime_numba_cache`, which imports no plugin, so no contestant can
    poison what the others load."""
    override = os.environ.get("TOPOBENCH_NUMBA_CACHE")
    if override:
        return Path(override)
    tag = hashlib.sha256(str(Path(__file__).resolve().parent.parent).encode()).hexdigest()[:12]
    return cache_home() / f"numba-{tag}"


def source_stamp() -> str:
    """Size and mtime of every topobench module: a changed kernel means a re-prime."""
    root = Path(__file__).resolve().parent.parent
    parts = []
    for path in sorted(root.rglob("*.py")):
        st = path.stat()
        parts.append(f"{path.relative_to(root)}:{st.st_size}:{st.st_mtime_ns}")
    return hashlib.sha256("\n".join(parts).encode()).hexdigest()


_PRIME_SCRIPT = """
from topobench.plugins import load_registry
from topobench.protocols import TrialSpec
from topobench.harness.trial import run_trial
reg = load_registry(entry_points=[])
run_trial(TrialSpec(world="ci-tiny:2", strategy="lbe", manager="hma", manager_options={"n": 4}, stop="steps:30"), reg)
run_trial(TrialSpec(world="ci-tiny:2", strategy="lbe", manager="hma", stop="steps:30", features={"sigma": 4.0},
                    manager_options={"n": 4, "use_features": True}), reg)
"""

def interpreter_key(python: str) -> str:
    """The interpreter ``python`` names, whichever of its names: its folder (a venv's ``bin``) and the
    file it resolves to.  A venv's ``python`` and ``python3`` (the console scripts' shebang) are one
    interpreter, and a stamp keyed on the name re-primed at every switch between them: ~3 s of CPU
    under the lock each time a ``topobench`` command followed a ``python -m`` one (the test suite
    switched all the time).  Another venv is another folder, so another key."""
    path = Path(python)
    return f"{path.parent.resolve()}:{path.resolve()}"


_PRIME_LOCK = threading.Lock()
_PRIMED: dict[str, Path] = {}


def prime_numba_cache(python: str = sys.executable) -> Path:
    """Compile topobench's kernels into :func:`numba_cache_dir` (built-ins only,
    no plugin imported) unless it is current; returns the folder.  Safe to call
    from concurrent processes (an ``fcntl`` lock) and cheap when current."""
    return _prime(python, interpreter_key(python))


def _prime(python: str, key: str) -> Path:
    """:func:`prime_numba_cache` for ``python``, whose :func:`interpreter_key` the caller has."""
    import fcntl

    cache = numba_cache_dir()
    with _PRIME_LOCK:
        if key in _PRIMED:
            return _PRIMED[key]
        stamp = source_stamp() + ":" + key
        cache.mkdir(parents=True, exist_ok=True)
        with open(cache / ".lock", "w") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)
            stamp_file = cache / ".stamp"
            if stamp_file.exists() and stamp_file.read_text() == stamp:
                _PRIMED[key] = cache
                return cache
            env = {**os.environ, "NUMBA_CACHE_DIR": str(cache), **THREAD_ENV}
            # -P: not the working folder first on the path, where a folder named topobench (a
            # clone) would be compiled instead of the installed one, leaving the cache cold
            done = subprocess.run([python, "-P", "-c", _PRIME_SCRIPT], env=env, capture_output=True, text=True)
            if done.returncode != 0:
                tail = (done.stderr.strip().splitlines() or ["no output"])[-1]
                raise InfrastructureError("sandbox", f"compiling the numba kernels for the sandbox failed: {tail}")
            stamp_file.write_text(stamp)
        _PRIMED[key] = cache
    return cache


_PRIME_FAILED: dict[str, str] = {}


def seed_numba_cache(scratch: Path, uid: int | None, python: str) -> tuple[Path, str]:
    """A writable copy of the primed cache inside the scratch folder (numba
    refuses a read-only cache folder: "no locator available"), and how it went.
    If priming fails (say, ``python`` has no topobench) the folder starts empty
    -- numba then compiles inside the sandbox, slowly but correctly -- and the
    failure is not retried in this process."""
    target = scratch / ".numba-cache"
    key = interpreter_key(python)  # (a failure is one for every name of the interpreter, as a priming is)
    note = _PRIME_FAILED.get(key)
    if note is None:
        try:
            source = _prime(python, key)
            shutil.copytree(source, target, ignore=shutil.ignore_patterns(".lock", ".stamp"), dirs_exist_ok=True)
            note = "primed"
        except (InfrastructureError, OSError) as exc:
            note = _PRIME_FAILED[key] = f"empty: {exc}"
    target.mkdir(exist_ok=True)
    chown_tree(target, uid)
    return target, note


def chown_tree(path: Path, uid: int | None) -> None:
    """Give ``path`` and everything below it to ``uid`` (None: leave as is)."""
    if uid is None:
        return
    os.chown(path, uid, uid)
    for dirpath, dirnames, filenames in os.walk(path):
        for name in dirnames + filenames:
            os.chown(os.path.join(dirpath, name), uid, uid, follow_symlinks=False)
