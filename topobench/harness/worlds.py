"""Resolving a trial's world reference: ``SUITE:INDEX`` or a world file."""

from __future__ import annotations

from pathlib import Path

from ..errors import WorldError, clip
from ..plugins import Registry, registry
from ..worlds.io import load_world
from ..worlds.world import World


def split_ref(ref: str) -> tuple[str, int] | None:
    """``("paper-10-1.6", 3)`` for ``"paper-10-1.6:3"``; None for anything else."""
    name, sep, idx = ref.rpartition(":")
    digits = idx.removeprefix("-")
    if not sep or not name or not (digits.isascii() and digits.isdigit()) or len(digits) > 18:
        return None  # 18 digits: far past any suite, and int() of 5 000 digits raises
    return name, int(idx)


def resolve_world(ref: str, reg: Registry | None = None) -> World:
    """The world a trial's ``world`` field names."""
    path = Path(ref)
    try:
        is_file = path.is_file()
    except OSError:  # e.g. a name too long to be a path: it can still be SUITE:INDEX
        is_file = False
    if is_file:
        return load_world(path)
    parsed = split_ref(ref)
    if parsed is None:
        raise WorldError(f"world {clip(ref)}: no such file, and not of the form SUITE:INDEX")
    name, idx = parsed
    return (reg or registry()).get("suite", name).create()[idx]
