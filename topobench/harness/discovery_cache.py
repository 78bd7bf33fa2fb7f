"""Plugin discovery answers kept from one command to the next.

Every ``topobench`` command that needs the installed entries runs each
plugin's sandboxed discovery (:mod:`topobench.harness.catalog`): an
interpreter that imports the plugin and reports its entries.  That costs about
a second of CPU per plugin per command, while the answer only changes when
what produced it changes.  So a *successful* answer is stored here, under a
key that covers everything the discovery process is given:

* the interpreter (path and version) and the sandbox mode;
* topobench's content hash, and the plugin's distribution (name, version,
  content hash of its files) with the installed versions of the
  distributions it declares as requirements;
* the request (which option dicts to validate);
* the environment the process receives, less the variables that only name
  the caller's moment (:data:`VOLATILE_ENV`: the shell's working folder and
  nesting, the terminal's size, the test runner's current test).

Edit a plugin, upgrade a dependency it declares, change an environment
variable it could read: the key changes and discovery runs again.  Answers
with a failure, a conflict or a timeout are never stored (they may be
transient, and a hang must be reported every time).

*Trust.*  Only answers read under the ``bwrap`` sandbox are stored or used:
there the plugin sees the filesystem read-only and its launcher's home as an
empty tmpfs, so no plugin can write an answer for another.  Under the weaker
``process`` sandbox the cache is neither read nor written — although a plugin
that ran unconfined there could already have changed anything the user can
write, this cache included, which is why that sandbox is marked on the board.
Each file is re-validated as a discovery answer when read; a file that does
not parse, or answers for another plugin, is ignored and rewritten.

``TOPOBENCH_DISCOVERY_CACHE=off`` turns the cache off; the folder is
``$XDG_CACHE_HOME/topobench/discovery`` (default ``~/.cache``), or
``TOPOBENCH_DISCOVERY_CACHE`` when it names a folder.
"""

from __future__ import annotations

import hashlib
import json
import os
import sys
from collections.abc import Mapping
from importlib import metadata
from pathlib import Path
from typing import Any

from ..paths import cache_home, write_whole

CACHE_ENV = "TOPOBENCH_DISCOVERY_CACHE"
OFF = frozenset({"0", "off", "no", "false"})
#: variables that change with the caller's moment, not with what a plugin computes (pytest-xdist
#: names each worker and run: with them in the key, every test worker asked every plugin anew)
VOLATILE_ENV = frozenset({"PWD", "OLDPWD", "SHLVL", "_", "COLUMNS", "LINES", "PYTEST_CURRENT_TEST",
                          "PYTEST_XDIST_WORKER", "PYTEST_XDIST_TESTRUNUID", "PYTEST_XDIST_WORKER_COUNT"})
MAX_FILES = 512  #: the oldest answers beyond this many are removed when one is stored
MAX_BYTES = 16 * 2**20  #: a larger answer (a plugin's big suites) is not stored
FORMAT = 1


def cache_dir(sandbox: str) -> Path | None:
    """The folder answers are kept in, or None when the cache is off or the
    sandbox is not ``bwrap`` (see the module docstring)."""
    raw = os.environ.get(CACHE_ENV, "")
    if sandbox != "bwrap" or raw.strip().lower() in OFF:
        return None
    if raw.strip():
        return Path(raw)
    return cache_home() / "discovery"


def _requirement_versions(dist_name: str) -> list[tuple[str, str]]:
    """(name, installed version) of each distribution ``dist_name`` requires
    (markers ignored: an extra that is not installed reads as ``missing``)."""
    import re

    try:
        requires = metadata.requires(dist_name) or []
    except metadata.PackageNotFoundError:
        return []
    out = set()
    for req in requires:
        name = re.split(r"[\s;<>=!~\[(]", req.strip(), maxsplit=1)[0]
        try:
            out.add((name.lower(), metadata.version(name)))
        except metadata.PackageNotFoundError:
            out.add((name.lower(), "missing"))
    return sorted(out)


def cache_key(plugin: str, dist: Any, builtin_hash: str, request: Mapping[str, Any], sandbox: str,
              env: Mapping[str, str]) -> str:
    """The key of one plugin's discovery answer (``dist``: its
    :class:`~topobench.harness.catalog.Distribution`)."""
    parts = {
        "format": FORMAT, "python": [sys.executable, sys.version], "sandbox": sandbox,
        "topobench": builtin_hash, "plugin": plugin,
        "distribution": [dist.name, dist.version, dist.content_hash, _requirement_versions(dist.name)],
        "request": request, "env": {k: v for k, v in env.items() if k not in VOLATILE_ENV},
    }
    return hashlib.sha256(json.dumps(parts, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


def load(folder: Path, key: str) -> bytes | None:
    """The stored answer's bytes, or None (absent or unreadable)."""
    path = folder / f"{key}.json"
    try:
        raw = path.read_bytes()
        os.utime(path)  # recently used: pruned last
    except OSError:
        return None
    return raw


def store(folder: Path, key: str, raw: bytes) -> None:
    """Keep an answer (atomically: a reader sees the whole file or none).  A
    folder that cannot be written only costs the next command a discovery."""
    if len(raw) > MAX_BYTES:
        return
    try:
        folder.mkdir(parents=True, exist_ok=True)
        write_whole(folder / f"{key}.json", raw)
        _prune(folder)
    except OSError:
        pass


def _prune(folder: Path) -> None:
    files = list(folder.glob("*.json"))
    if len(files) <= MAX_FILES:
        return

    def mtime(p: Path) -> float:
        try:
            return p.stat().st_mtime
        except OSError:
            return 0.0

    for p in sorted(files, key=mtime)[: len(files) - MAX_FILES]:
        p.unlink(missing_ok=True)
