"""topobench: an exploration-strategy competition for pure topological mapping.

The problem and its conventions follow Marinakis & Dudek, *Pure Topological
Mapping in Mobile Robotics* (IEEE T-RO 2010); see docs/ for the conventions and contracts.
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("topobench")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0+local"

__all__ = ["__version__"]
