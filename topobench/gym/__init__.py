"""A Gymnasium environment for topobench, and an adapter that enters a policy as a strategy.

``pip install 'topobench[gym]'``; then::

    import gymnasium, topobench.gym
    env = gymnasium.make("topobench/TopoMap-v0", world="paper-10-1.6:3", manager="hma")

(or ``gymnasium.make("topobench.gym:topobench/TopoMap-v0", ...)``, which
imports this module itself).  Importing this module registers the id;
Gymnasium 1.x no longer loads environment plugins from entry points, so there
is nothing to declare in the package metadata.  ``import topobench`` never
imports this module (nor gymnasium).  docs/gym.md is the user's guide.
"""

from __future__ import annotations

import gymnasium

from .policy import PolicyStrategy
from .summary import DEFAULT_MAX_DEGREE, DEFAULT_TOP_K, action_mask, observe

ENV_ID = "topobench/TopoMap-v0"

if ENV_ID not in gymnasium.registry:
    gymnasium.register(id=ENV_ID, entry_point="topobench.gym.env:TopoMapEnv")

#: what :mod:`.env` provides, imported on first use: the environment loads the harness,
#: which a plugin that only wraps a policy (:class:`PolicyStrategy`) need not pay for
#: at every discovery of it
_ENV_NAMES = ("REWARDS", "DefaultReward", "RewardEvent", "TopoMapEnv", "coverage_reward", "run_episode",
              "sparse_reward")


def __getattr__(name: str) -> object:
    if name in _ENV_NAMES:
        from . import env

        return getattr(env, name)
    raise AttributeError(f"module 'topobench.gym' has no attribute {name!r}")


__all__ = ["ENV_ID", "REWARDS", "DEFAULT_MAX_DEGREE", "DEFAULT_TOP_K", "DefaultReward", "PolicyStrategy",
           "RewardEvent", "TopoMapEnv", "action_mask", "coverage_reward", "observe", "run_episode", "sparse_reward"]
