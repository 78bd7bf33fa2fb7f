"""topobench: an exploration-strategy competition for pure topological mapping.

The problem and its conventions follow Marinakis & Dudek, *Pure Topological
Mapping in Mobile Robotics* (IEEE T-RO 2010); see docs/ for the conventions and contracts.
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("topobench")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0+local"

__all__ = ["__version__", "compete", "load_results", "run"]


def __getattr__(name: str) -> object:
    """``run``, ``compete``, ``load_results`` (:mod:`topobench.api`), imported on first
    use: ``import topobench`` stays light for the contestant processes that import it."""
    if name in ("run", "compete", "load_results"):
        from . import api

        return getattr(api, name)
    raise AttributeError(f"module 'topobench' has no attribute {name!r}")
