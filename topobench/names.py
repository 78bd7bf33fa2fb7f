"""Names that become parts of file names: competitions, tracks, suites, entries.

A competition's name names its leaderboard files (``<out>/<name>.json``) and
its default results file; suite, track and entry names name recordings.  So a
name is an identifier — letters, digits, ``.``, ``_``, ``-``, starting with a
letter or digit, at most :data:`MAX_NAME` characters — never a path: ``a/b``
and ``../../escaped`` are refused where they are read, not where they are
joined to a folder.
"""

from __future__ import annotations

import re
from typing import Annotated

from pydantic import AfterValidator, StrictStr

MAX_NAME = 64
NAME_PATTERN = rf"^[A-Za-z0-9][A-Za-z0-9._-]{{0,{MAX_NAME - 1}}}$"
_NAME = re.compile(NAME_PATTERN)

NAME_RULE = f"letters, digits, '.', '_' and '-', starting with a letter or digit, at most {MAX_NAME} characters"


def is_name(text: object) -> bool:
    return isinstance(text, str) and _NAME.fullmatch(text) is not None


def _check(text: str) -> str:
    if not is_name(text):
        from .errors import clip

        raise ValueError(f"{clip(text)} is not a name (a name has {NAME_RULE})")
    return text


#: a pydantic string field holding such a name
Name = Annotated[StrictStr, AfterValidator(_check)]
