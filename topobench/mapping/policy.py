"""What a manager keeps of each new level: the settings both engines obey.

The exploration tree is expanded the same way by every manager; they differ
only in which candidates survive a level:

* ``full`` keeps every consistent candidate (up to ``cap``);
* ``dst`` keeps candidates with at most ``gamma * s + C`` vertices, ``s`` the
  smallest candidate's vertex count (Dudek et al.'s D-size threshold);
* ``hma`` keeps the ``n`` best-ranked (paper Algorithm 1).

Ranking (paper §IV): ``h_w = W1/x + W2/(y+1)`` for ``x`` vertices and ``y``
pending gateways.  The defaults ``W1 = 1e6, W2 = 1`` make the order strictly
lexicographic (fewer vertices, then fewer pending gateways) for every model
below 1000 vertices.  With features, ``theta > omega`` prunes a candidate and
``h_w`` is divided by ``theta``; ``dispersion`` names the covariance norm theta
is built from (:mod:`.theta`).  With ``planar``, a candidate whose known part
has positive genus is never kept (:mod:`.genus`): a prior for worlds known to
be planar, applied before any other selection, so DST's threshold and the top N
see planar candidates only.

Ties are broken by the parent's rank, then by the candidate's place among its
parent's children: the edge already joined (one child), or joins to existing
vertices in increasing vertex number then port, then the new vertex last.
That is a stable sort of the candidates generated in that order.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from .options import Dispersion
from .theta import dispersion_code

KEEP_TOP_N, KEEP_DST, KEEP_ALL = 0, 1, 2


@dataclass(frozen=True)
class Policy:
    keep: Literal[0, 1, 2] = KEEP_TOP_N
    n: int = 100
    gamma: float = 1.05
    c: float = 2.0
    cap: int = 100_000
    w1: float = 1e6
    w2: float = 1.0
    use_features: bool = False
    omega: float = 2.0
    multigraph: bool = False
    #: DST's s: the smallest model ``held`` before the observation, or the smallest
    #: candidate of the new ``level`` (see ``DSTOptions.smallest``)
    dst_smallest: Literal["held", "level"] = "held"
    #: the norm of the per-vertex sample covariance theta uses (``theta.DISPERSIONS``)
    dispersion: Dispersion = "trace"
    #: prune candidates whose known part (joined ports, cyclic orders kept) has genus > 0
    planar: bool = False

    @property
    def norm(self) -> int:
        """``dispersion`` as the code the engines' compiled loops take."""
        return dispersion_code(self.dispersion)

    @property
    def limit(self) -> int:
        """The most hypotheses a level may hold before the cap error."""
        return self.n if self.keep == KEEP_TOP_N else self.cap


def topo_weight(x: int, y: int, w1: float, w2: float) -> float:
    """``W1/x + W2/(y+1)``; the same expression, operation for operation, in both engines."""
    return w1 / x + w2 / (y + 1)
