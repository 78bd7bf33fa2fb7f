"""The one bounded JSON reader every loader uses (worlds, logs, competitions, results).

``json.loads`` on untrusted text fails in ways that are not a clean "bad file"
error: deep nesting recurses until ``RecursionError``; a
5 000-digit integer hits CPython's int-conversion limit (``ValueError``) or,
below it, makes arithmetic slow; ``NaN``, ``Infinity`` and ``1e999`` parse
to non-finite floats that later divide by zero.  :func:`parse_json` refuses
these before any loader sees the value, each with a one-line error of the
caller's type that names the bound:

* nesting deeper than :data:`MAX_DEPTH` (the C decoder guards its own
  recursion, so a 200 000-deep ``[[[...`` is a ``RecursionError`` caught here;
  what parses is then walked iteratively, in linear time);
* a number literal longer than :data:`MAX_NUMBER_CHARS` characters;
* ``NaN`` / ``Infinity`` / ``-Infinity``, and floats that overflow to ``inf``;
* a key twice in one object (``{"solved": true, "solved": false}``);
* files larger than :data:`MAX_FILE_BYTES`, and bytes that are not UTF-8.

Strict *types* (``"false"`` is not a boolean) are the pydantic models' job;
see :data:`FiniteFloat`, the float type the file models use.
"""

from __future__ import annotations

import json
import math
from collections import Counter
from pathlib import Path
from typing import Annotated, Any

from pydantic import Field

from .errors import TopobenchError

#: deepest nesting of arrays/objects accepted (files need 4; plugin options a few more)
MAX_DEPTH = 64
#: longest number literal accepted (2**64 has 20 digits; a float's repr at most 24 characters)
MAX_NUMBER_CHARS = 40
#: largest JSON file read
MAX_FILE_BYTES = 256 * 2**20

#: a float that must be finite: what file models use instead of ``float``
FiniteFloat = Annotated[float, Field(strict=True, allow_inf_nan=False)]

#: how a syntax error's message starts (after the source): "not valid JSON: <why> (line L, column C)"
NOT_JSON = "not valid JSON"


class _Refused(Exception):
    """Raised inside ``json.loads``'s hooks; turned into the caller's error type."""


def nesting_depth(value: Any) -> int:
    """How deeply arrays/objects nest in a parsed value (an iterative walk: no recursion)."""
    deepest = 0
    stack = [(value, 1)] if isinstance(value, (list, dict)) else []
    while stack:
        v, d = stack.pop()
        deepest = max(deepest, d)
        for x in v.values() if isinstance(v, dict) else v:
            if isinstance(x, (list, dict)):
                stack.append((x, d + 1))
    return deepest


def _parse_int(s: str) -> int:
    if len(s) > MAX_NUMBER_CHARS:
        raise _Refused(f"a {len(s)}-digit number, over the limit of {MAX_NUMBER_CHARS} characters (MAX_NUMBER_CHARS)")
    return int(s)


def _parse_float(s: str) -> float:
    if len(s) > MAX_NUMBER_CHARS:
        raise _Refused(f"a {len(s)}-character number, over the limit of {MAX_NUMBER_CHARS} characters "
                       "(MAX_NUMBER_CHARS)")
    x = float(s)
    if not math.isfinite(x):
        raise _Refused(f"the number {s} is out of the range of a float")
    return x


def _object(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    obj = dict(pairs)
    if len(obj) != len(pairs):
        dup = next(k for k, n in Counter(k for k, _ in pairs).items() if n > 1)
        raise _Refused(f"the key {dup!r} appears twice in one object (which one counts is ambiguous)")
    return obj


def _parse_constant(s: str) -> float:
    raise _Refused(f"{s} is not a number JSON allows (NaN and infinities are refused)")


def parse_json(text: str, source: str, error: type[TopobenchError] = TopobenchError) -> Any:
    """``json.loads(text)`` within the module's bounds; faults raise ``error("<source>: ...")``."""
    too_deep = f"{source}: JSON nested more than {MAX_DEPTH} levels deep (MAX_DEPTH)"
    try:
        value = json.loads(text, parse_int=_parse_int, parse_float=_parse_float, parse_constant=_parse_constant,
                           object_pairs_hook=_object)
    except json.JSONDecodeError as exc:
        raise error(f"{source}: {NOT_JSON}: {exc.msg} (line {exc.lineno}, column {exc.colno})") from None
    except _Refused as exc:
        raise error(f"{source}: {exc}") from None
    except RecursionError:  # the C decoder guards its recursion; far past MAX_DEPTH
        raise error(too_deep) from None
    if nesting_depth(value) > MAX_DEPTH:
        raise error(too_deep)
    return value


def read_text(path: str | Path, error: type[TopobenchError] = TopobenchError, what: str = "") -> str:
    """A file's UTF-8 text, or ``error("[<what> ]<path>: <why>")`` when it cannot be read."""
    p = Path(path)
    where = f"{what} {p}" if what else str(p)
    try:
        if p.is_dir():
            raise error(f"{where}: is a directory, not a file")
        if p.stat().st_size > MAX_FILE_BYTES:
            raise error(f"{where}: larger than {MAX_FILE_BYTES >> 20} MiB (MAX_FILE_BYTES)")
        return p.read_bytes().decode("utf-8")
    except UnicodeDecodeError as exc:
        raise error(f"{where}: not UTF-8 text (byte {exc.start})") from None
    except FileNotFoundError:
        raise error(f"{where}: no such file") from None
    except OSError as exc:
        raise error(f"{where}: cannot read: {exc.strerror or exc}") from None


def read_json(path: str | Path, error: type[TopobenchError] = TopobenchError, what: str = "") -> Any:
    """:func:`read_text` then :func:`parse_json`, the source named as ``[<what> ]<path>``."""
    return parse_json(read_text(path, error, what), f"{what} {path}" if what else str(path), error)


def first_error(exc: Any) -> str:
    """``loc: message`` of a pydantic ``ValidationError``'s first error, on one line."""
    err = exc.errors()[0]
    loc = ".".join(str(x) for x in err["loc"]) or "(top level)"
    msg = err["msg"].removeprefix("Value error, ")
    return f"{loc}: {msg}".replace("\n", " ")
