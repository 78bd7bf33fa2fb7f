"""topobench-tabular: a tabular policy for the Gymnasium environment, entered as strategy ``tabular-policy``.

The policy looks its move up in a small table.  The state is three bits read
from the environment's observation (docs/gym.md): is the best map closed,
does a majority of the best hypotheses see a pending gateway at one of this
vertex's ports, does any of them see a route to one.  Each state maps to a
rule: ``gateway`` (the port most hypotheses call pending), ``route`` (the
first step most hypotheses put on a shortest path to a gateway), ``random``
(a uniform port other than the way back), ``back`` (port 0) or ``halt``.  A
``halt`` is taken only after ``patience`` times as many steps as the best map
has edges (a closed small map fits any short walk); with probability
``epsilon`` the move is random instead.  ``train.py`` beside this package
found the table, ``patience`` and ``epsilon`` by random search in the
environment and wrote them to ``params.json``; nothing else here was tuned.
"""

from __future__ import annotations

import json
from itertools import product
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict

from topobench.gym import PolicyStrategy
from topobench.gym.summary import TOP_CLOSED, pending_slice, route_slice
from topobench.hookspecs import hookimpl

#: the action space the policy was trained with: the environment's defaults
MAX_DEGREE = 8
TOP_K = 8
RULES = ("gateway", "route", "random", "back", "halt")
#: every state of the table, as its key in params.json
STATES = tuple(f"closed={c},pending={p},route={r}" for c, p, r in product((0, 1), repeat=3))
PARAMS_FILE = Path(__file__).with_name("params.json")


def load_params(path: Path = PARAMS_FILE) -> dict[str, Any]:
    """The trained table, ``patience`` and ``epsilon`` (checked: every state has a known rule)."""
    params = json.loads(path.read_text())
    table = params["table"]
    if set(table) != set(STATES) or not set(table.values()) <= set(RULES):
        raise ValueError(f"{path}: the table must map each of {STATES} to one of {RULES}")
    return params


class TabularPolicy:
    """``policy(obs, info) -> action`` for :class:`topobench.gym.TopoMapEnv` (see the module docstring)."""

    def __init__(self, params: dict[str, Any], max_degree: int = MAX_DEGREE) -> None:
        self.table: dict[str, str] = dict(params["table"])
        self.patience = float(params["patience"])
        self.epsilon = float(params["epsilon"])
        self.max_degree = max_degree
        self.rng = np.random.default_rng(0)

    def reset(self, seed: int) -> None:
        self.rng = np.random.default_rng(seed)

    def state(self, obs: dict[str, Any], info: dict[str, Any]) -> str:
        b, valid = obs["belief"], info["action_mask"][: self.max_degree].astype(bool)
        pending = b[pending_slice(self.max_degree)][valid]
        route = b[route_slice(self.max_degree)][valid]
        return f"closed={int(b[TOP_CLOSED] > 0)},pending={int(pending.max() > 0.5)},route={int(route.max() > 0)}"

    def __call__(self, obs: dict[str, Any], info: dict[str, Any]) -> int:
        valid = np.flatnonzero(info["action_mask"][: self.max_degree])
        rule = self.table[self.state(obs, info)]
        explore = self.rng.random() < self.epsilon  # drawn every step, so the stream never depends on the rule
        if rule == "halt":
            top = info["top"]
            if top and info["step"] >= self.patience * len(top[0].edges) and not explore:
                return self.max_degree
            rule = "random"
        if explore:
            rule = "random"
        b = obs["belief"]
        if rule in ("gateway", "route"):
            score = b[pending_slice(self.max_degree) if rule == "gateway" else route_slice(self.max_degree)][valid]
            if score.max() > 0:
                best = valid[score == score.max()]
                return int(best[self.rng.integers(len(best))])
            rule = "random"
        if rule == "back" or len(valid) == 1:
            return 0
        return int(self.rng.choice(valid[1:]))


class TabularOptions(BaseModel):
    """No options: the entry is the trained table."""

    model_config = ConfigDict(extra="forbid")


def make_strategy(options: TabularOptions) -> PolicyStrategy:
    return PolicyStrategy(TabularPolicy(load_params()), max_degree=MAX_DEGREE, top_k=TOP_K)


@hookimpl
def register_strategies(register: Any) -> None:
    register("tabular-policy", make_strategy, options=TabularOptions,
             description="a tabular policy found by random search in the Gymnasium environment (topobench.gym)")
