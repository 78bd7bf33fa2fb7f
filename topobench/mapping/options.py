"""The built-in managers' options: the models ``topobench list``, ``schema`` and every
options check read, kept apart from the engines so that reading them never imports
numba or compiles a kernel (plugin discovery and the CLI's start stay light).
:mod:`.managers` re-exports every name here."""

from __future__ import annotations

from typing import Literal, get_args

from pydantic import BaseModel, ConfigDict, Field, model_validator

from ..errors import OptionError

#: a dispersion norm's name (the manager option ``dispersion``)
Dispersion = Literal["trace", "spectral", "frobenius"]
#: the same names, in the order of their codes (the compiled loops branch on the index)
DISPERSIONS: tuple[str, ...] = get_args(Dispersion)

MAX_RECOVER_N = 1 << 20
#: engines without the planarity test yet
NO_PLANAR: frozenset[str] = frozenset()


def check_engine(name: str, planar: bool) -> None:
    """Refuse a setting engine ``name`` cannot carry out (``planar`` without the genus
    test) rather than let it silently ignore part of the policy."""
    if planar and name in NO_PLANAR:
        raise OptionError(f"planar=true is not yet supported by the {name} engine; use engine=reference")


class _Common(BaseModel):
    model_config = ConfigDict(extra="forbid")
    engine: Literal["fast", "reference"] = Field("fast", description="fast (numba rows) or reference (plain Python)")
    multigraph: bool = Field(False, description="allow self-loops and parallel edges in hypotheses")
    w1: float = Field(1e6, gt=0, description="ranking weight on 1/vertices")
    w2: float = Field(1.0, ge=0, description="ranking weight on 1/(pending+1)")
    planar: bool = Field(False, description="never keep a hypothesis whose known part has positive genus: for "
                         "worlds known to be planar (loses the truth of one that is not); engine=reference for now")

    @model_validator(mode="after")
    def _engine_can(self) -> "_Common":
        # an OptionError (not a ValueError) passes through pydantic as the one-line message it is
        check_engine(self.engine, self.planar)
        return self


class FullOptions(_Common):
    cap: int = Field(100_000, ge=1, description="most hypotheses a level may hold before the run stops with an error")


class DSTOptions(_Common):
    gamma: float = Field(1.05, ge=1.0, description="threshold slope: prune models larger than gamma*s + c")
    c: float = Field(2.0, ge=0.0, description="threshold offset")
    smallest: Literal["held", "level"] = Field(
        "held", description="s is the smallest model held before the observation (held: reproduces the paper's "
        "Table I) or the smallest candidate after it (level: keeps one more vertex of slack)")
    cap: int = Field(100_000, ge=1, description="most hypotheses a level may hold before the run stops with an error")


class HMAOptions(_Common):
    n: int = Field(100, ge=1, le=MAX_RECOVER_N, description="hypotheses kept per level (N); at most MAX_RECOVER_N")
    use_features: bool = Field(False, description="rank with the feature agreement metric theta")
    omega: float = Field(2.0, gt=0, description="prune candidates with theta above omega")
    dispersion: Dispersion = Field(
        "trace", description="the norm of each vertex's feature covariance in theta: trace (the paper's numbers "
        "fit it), spectral (largest eigenvalue) or frobenius")
    recover: bool = Field(False, description="when the set dies out, re-run the log with 2N and carry on")


MANAGER_OPTIONS: dict[str, type[BaseModel]] = {"full": FullOptions, "dst": DSTOptions, "hma": HMAOptions}
