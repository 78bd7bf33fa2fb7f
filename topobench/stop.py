"""Stop rules for a trial.

* ``cover[:CAP]`` — stop at edge coverage (the paper's protocol); give up after
  ``CAP`` steps, default :data:`DEFAULT_COVER_CAP`, a bound that LBE with
  p = 0.99 stays under on the shipped 50-vertex suite.
* ``steps:T`` — exactly ``T`` steps.
* ``halt[:CAP]`` — until the strategy returns HALT, at most ``CAP`` steps.
"""

from __future__ import annotations

from dataclasses import dataclass

from .errors import OptionError

DEFAULT_COVER_CAP = 20_000


@dataclass(frozen=True)
class StopRule:
    kind: str  # "cover", "steps" or "halt"
    limit: int

    def __str__(self) -> str:
        return f"{self.kind}:{self.limit}"


def parse_stop(text: str) -> StopRule:
    kind, _, arg = text.partition(":")
    if kind not in ("cover", "steps", "halt"):
        raise OptionError(f"unknown stop rule {text!r}; use cover[:CAP], steps:T or halt[:CAP]")
    if not arg:
        if kind == "steps":
            raise OptionError("stop rule steps needs a count, e.g. steps:500")
        return StopRule(kind, DEFAULT_COVER_CAP)
    try:
        n = int(arg)
    except ValueError:
        raise OptionError(f"stop rule {text!r}: {arg!r} is not a whole number") from None
    if n < 0:
        raise OptionError(f"stop rule {text!r}: the step count must be >= 0")
    return StopRule(kind, n)
