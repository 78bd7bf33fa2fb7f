"""Stop rules for a trial.

* ``cover[:CAP]`` — stop at edge coverage (the paper's protocol); give up after
  ``CAP`` steps, default :data:`DEFAULT_COVER_CAP`, a bound that LBE with
  p = 0.99 stays under on the shipped 50-vertex suite.
* ``steps:T`` — exactly ``T`` steps.
* ``halt[:CAP]`` — until the strategy returns HALT, at most ``CAP`` steps.
"""

from __future__ import annotations

from dataclasses import dataclass

from .errors import OptionError, clip

DEFAULT_COVER_CAP = 20_000
#: the largest step count a stop rule may name (a trial's log holds every step)
MAX_STEPS = 10_000_000


@dataclass(frozen=True)
class StopRule:
    kind: str  # "cover", "steps" or "halt"
    limit: int

    def __str__(self) -> str:
        return f"{self.kind}:{self.limit}"


def parse_stop(text: str) -> StopRule:
    if not isinstance(text, str):
        raise OptionError(f"stop rule {clip(text)} is not a string; use cover[:CAP], steps:T or halt[:CAP]")
    kind, _, arg = text.partition(":")
    if kind not in ("cover", "steps", "halt"):
        raise OptionError(f"unknown stop rule {clip(text)}; use cover[:CAP], steps:T or halt[:CAP]")
    if not arg:
        if kind == "steps":
            raise OptionError("stop rule steps needs a count, e.g. steps:500")
        return StopRule(kind, DEFAULT_COVER_CAP)
    digits = arg[1:] if arg.startswith("-") else arg
    if not (digits.isascii() and digits.isdigit()):  # int() would also take "+5", " 5" and "5_0"
        raise OptionError(f"stop rule {clip(text)}: {clip(arg)} is not a whole number")
    if arg.startswith("-"):
        raise OptionError(f"stop rule {clip(text)}: the step count must be >= 0")
    if len(digits) > len(str(MAX_STEPS)) or int(digits) > MAX_STEPS:
        raise OptionError(f"stop rule {clip(text)}: over the limit of {MAX_STEPS} steps (MAX_STEPS)")
    n = int(digits)
    return StopRule(kind, n)
