"""Checking where output will go before anything runs.

A trial that ran for minutes and then cannot write its log (``--save-log /``),
or a competition whose ``--results`` is a folder, must fail before it starts:
these checks run first and raise one-line :class:`~topobench.errors.OptionError`
naming the option.  They look at the filesystem as it is (a path that appears
later can still fail, and the writers turn that into a one-line error too).
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from .errors import OptionError


def cache_home() -> Path:
    """The folder topobench keeps its caches in (the compiled kernels for the
    sandboxes, the plugins' discovery answers): ``$XDG_CACHE_HOME/topobench``,
    else ``~/.cache/topobench``."""
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "topobench"


def write_whole(path: Path, data: bytes | str) -> None:
    """Replace ``path`` by ``data`` at once: written to a temporary file beside it
    (a unique name, so concurrent writers never share one) and renamed over it, so
    a reader, or a crash mid-write, sees the old file or the new one, never a part.
    The temporary file is removed on any failure; OSError propagates."""
    raw = data.encode("utf-8") if isinstance(data, str) else data
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(raw)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _existing_ancestor(p: Path) -> Path:
    for a in p.absolute().parents:
        if a.exists():
            return a
    return Path("/")


def _writable_dir(d: Path) -> bool:
    """Whether files can be created in folder ``d``: permission bits, then (since
    root passes every permission check, and /proc or a read-only mount still
    refuse) a real attempt with an unnamed temporary file, which leaves nothing."""
    if not os.access(d, os.W_OK | os.X_OK):
        return False
    try:
        with tempfile.TemporaryFile(dir=d):
            return True
    except OSError:
        return False


def _creatable(p: Path, what: str) -> None:
    """``p`` does not exist; its first existing ancestor must be a writable folder."""
    a = _existing_ancestor(p)
    if not a.is_dir():
        raise OptionError(f"{what} {p}: {a} is a file, not a folder")
    if not _writable_dir(a):
        raise OptionError(f"{what} {p}: folder {a} is not writable")


def check_output_file(path: Path, what: str) -> None:
    """``path`` can be written as a file (created, with its folders, or replaced)."""
    if path.is_dir():
        raise OptionError(f"{what} {path} is a folder; give a file name")
    if path.exists():
        if not os.access(path, os.W_OK) or not _writable_dir(path.absolute().parent):
            raise OptionError(f"{what} {path} is not writable")
    else:
        _creatable(path, what)


def check_output_dir(path: Path, what: str) -> None:
    """``path`` is, or can be created as, a writable folder."""
    if path.exists():
        if not path.is_dir():
            raise OptionError(f"{what} {path} is a file; give a folder")
        if not _writable_dir(path):
            raise OptionError(f"{what} {path} is not writable")
    else:
        _creatable(path, what)


def same_file(a: Path, b: Path) -> bool:
    """Whether two paths name one file (existing or not)."""
    try:
        return a.exists() and b.exists() and os.path.samefile(a, b) or a.resolve() == b.resolve()
    except OSError:
        return False
