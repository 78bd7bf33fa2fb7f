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
from collections.abc import Callable
from typing import Annotated

from pydantic import AfterValidator, StrictStr

MAX_NAME = 64
NAME_PATTERN = rf"^[A-Za-z0-9][A-Za-z0-9._-]{{0,{MAX_NAME - 1}}}$"
_NAME = re.compile(NAME_PATTERN)

NAME_RULE = f"letters, digits, '.', '_' and '-', starting with a letter or digit, at most {MAX_NAME} characters"


def is_name(text: object) -> bool:
    return isinstance(text, str) and _NAME.fullmatch(text) is not None


def _checker(test: Callable[[object], bool], refusal: str) -> Callable[[str], str]:
    """A pydantic after-validator: ``text`` when ``test`` passes, else a ValueError
    saying ``<text> <refusal>``."""
    def check(text: str) -> str:
        if not test(text):
            from .errors import clip

            raise ValueError(f"{clip(text)} {refusal}")
        return text

    return check


#: a pydantic string field holding such a name
Name = Annotated[StrictStr, AfterValidator(_checker(is_name, f"is not a name (a name has {NAME_RULE})"))]

#: what a row label may hold inside its brackets: ``k=v`` pairs of option names and
#: scalar values (numbers, true/false/null, plain words) joined by ``,``
_LABEL_OPTIONS = r"[A-Za-z0-9._=,+-]{1,200}"
LABEL_PATTERN = rf"^[A-Za-z0-9][A-Za-z0-9._-]{{0,{MAX_NAME - 1}}}(\[{_LABEL_OPTIONS}\])?$"
_LABEL = re.compile(LABEL_PATTERN)
LABEL_RULE = (f"a name, optionally followed by [k=v,...] whose options and values hold only letters, digits, "
              f"'.', '_', '+', '-' ({NAME_RULE} for the name)")


def is_label(text: object) -> bool:
    """A board row's label: an entry name, or ``name[k=v,...]`` for an entry run with options."""
    return isinstance(text, str) and _LABEL.fullmatch(text) is not None


#: a pydantic string field holding a row label (a name, or a name with its options); safe
#: in a file name, since it names recordings
Label = Annotated[StrictStr, AfterValidator(_checker(is_label, f"is not an entry label (a label is {LABEL_RULE})"))]
