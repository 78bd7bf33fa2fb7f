"""The paper's exploration strategies: BFT, BFET and LBE (§III)."""

from .bfet import BFET
from .bft import BFT
from .lbe import LBE

BUILTIN_STRATEGIES = {"bft": BFT, "bfet": BFET, "lbe": LBE}

__all__ = ["BFET", "BFT", "LBE", "BUILTIN_STRATEGIES"]
