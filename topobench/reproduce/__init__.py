"""``topobench reproduce``: the paper's §V experiments re-run with this engine.

Each experiment is a grid of trials (:class:`~topobench.protocols.TrialSpec`
plus the labels it is grouped by) run through the competition machinery —
the same isolated trial processes, executors and resumable results store
(``results/reproduce/<name>.jsonl``) — and a summary: per group, the solved
fraction with a 95% bootstrap CI and cover-time statistics, printed beside the
paper's numbers in ``results/paper-reproduction.md`` (plots when the
``report`` extra, matplotlib, is installed).

``quick=True`` shrinks every grid (fewer worlds and seeds) so each experiment
runs in seconds to minutes; the default is the paper's trial counts.

All of §V: Fig. 8, Table I, Fig. 11, Fig. 12, Fig. 13, Table II, Table III,
Fig. 16, Fig. 17, Table IV and the Fig. 14 example.  Table I, Fig. 13 and
Table III are not one manager on one walk; their trials run a *kind*
(:mod:`.kinds`) that replays one recorded walk through several managers, and
report ``measures`` that the summary aggregates (fractions of booleans with a
bootstrap CI; mean, sd and median of numbers).

The feature experiments (Fig. 17, Table IV, Fig. 14) run under every reading of
the feature metric the paper leaves open (:data:`READINGS`: the dispersion norm
of theta, and whether sigma is a standard deviation or a variance), a row each,
so the report shows which reading the paper's numbers support.

One experiment is not the paper's: ``planar`` measures the planarity prior
(the managers' ``planar`` option) on the paper's planar suites, both runs on
the same walk (:func:`.kinds.planar`).
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from .. import __version__
from ..competitions import Task, trial_seed
from ..protocols import TrialSpec

Grid = list[tuple[dict[str, Any], TrialSpec]]


@dataclass(frozen=True)
class Experiment:
    name: str
    title: str
    paper: str                         #: the paper's numbers / claim, as text for the report
    group_by: tuple[str, ...]          #: label keys a row of the summary is keyed by
    grid: Callable[[bool], Grid]       #: quick -> trials
    x: str | tuple[str, ...] | None = None  #: label(s) plotted on the x axis, a panel each (None: no plot)
    series: str | None = None          #: label distinguishing plotted lines
    y: tuple[str, ...] = ("solved",)   #: summary columns plotted, a panel each: solved (with CIs) or a number
    kind: str | None = None            #: the trial kind (``.kinds``) its tasks run; None: a plain trial
    measures: tuple[str, ...] = ()     #: keys of ``result.measures`` the summary aggregates
    columns: tuple[str, ...] | None = None  #: the report's columns after the group labels (None: the usual ones)
    paper_values: tuple[tuple[tuple[Any, ...], str], ...] = ()  #: (group label values, the paper's number)

    def paper_value(self, row: dict[str, Any]) -> str | None:
        key = tuple(row.get(k) for k in self.group_by)
        return next((text for values, text in self.paper_values if values == key), None)


def _spec(world: str, seed: int, strategy: str = "lbe", p: float | None = 0.99, n: int = 100,
          features: float | None = None, omega: float = 2.0, stop: str = "cover:20000",
          recover: bool = False, manager: str = "hma", manager_options: dict[str, Any] | None = None,
          reading: tuple[str, str] = ("trace", "std")) -> TrialSpec:
    """One trial; with ``features`` (sigma) the manager ranks with theta under
    ``reading`` = (dispersion norm, what sigma is), both written into the spec."""
    s_opts = {"p": p} if strategy == "lbe" and p is not None else {}
    m_opts: dict[str, Any] = {"n": n, "recover": True} if recover else {"n": n}
    if manager_options is not None:
        m_opts = dict(manager_options)
    feats = None
    if features is not None:
        m_opts.update(use_features=True, omega=omega, dispersion=reading[0])
        feats = {"sigma": features, "m": 4, "sigma_is": reading[1]}
    return TrialSpec(world=world, strategy=strategy, strategy_options=s_opts, manager=manager, manager_options=m_opts,
                     stop=stop, features=feats, seed=seed)


def _worlds(suite: str, count: int, repeats: int = 1) -> list[tuple[str, int, int]]:
    return [(f"{suite}:{i}", i, r) for i in range(count) for r in range(repeats)]


def fig8(quick: bool) -> Grid:
    k = 10 if quick else 100
    out: Grid = []
    suites = ["paper-10-1.2", "paper-10-1.4", "paper-10-1.6", "paper-10-1.8", "paper-10-2.0"]
    suites += [] if quick else ["paper-30-1.2", "paper-30-1.4", "paper-30-1.6"]
    for suite in suites:
        for strat in ("bft", "bfet", "lbe"):
            if strat == "bfet" and suite.startswith("paper-30"):
                continue  # the paper: BFET's cover time is prohibitive at 30 nodes
            for w, i, r in _worlds(suite, k):
                out.append(({"suite": suite, "strategy": strat}, _spec(w, trial_seed(8, suite, i, r), strat)))
    return out


#: DST and the unpruned tree keep whole levels; Table I's largest DST level measured was ~25 000 (paper-10-1.6)
_WIDE_CAP = 500_000


def table1(quick: bool) -> Grid:
    """Both readings of DST's s (``DSTOptions.smallest``) on the same walks: the paper does not
    say which it used, and one vertex of slack moves the solved fraction by ~0.15."""
    k = 10 if quick else 100
    return [({"suite": s, "dst_s": rule}, _spec(w, trial_seed(1, s, i, r), "bft", manager="dst",
                                                manager_options={"gamma": 1.05, "c": 2.0, "cap": _WIDE_CAP,
                                                                 "smallest": rule}))
            for s in ("paper-10-1.2", "paper-10-1.4", "paper-10-1.6") for rule in ("held", "level")
            for w, i, r in _worlds(s, k)]


def fig13(quick: bool) -> Grid:
    sizes, k = ((10, 20), 5) if quick else ((10, 20, 30, 40), 100)
    return [({"size": size, "strategy": label}, _spec(w, trial_seed(13, f"paper-{size}-1.2", i, r), strat, p,
                                                     manager_options={"n": 1}))
            for size in sizes for strat, p, label in (("bft", None, "bft"), ("lbe", 0.99, "lbe p=0.99"))
            for w, i, r in _worlds(f"paper-{size}-1.2", k)]


def table3(quick: bool) -> Grid:
    k = 5 if quick else 100
    s = "paper-10-1.6"
    return [({"strategy": label}, _spec(w, trial_seed(3, s, i, r), strat, p, stop="steps:5000", manager="full",
                                        manager_options={"cap": _WIDE_CAP}))
            for strat, p, label in (("bft", None, "bft"), ("bfet", None, "bfet"), ("lbe", 0.95, "lbe p=0.95"),
                                    ("lbe", 0.99, "lbe p=0.99"))
            for w, i, r in _worlds(s, k)]


def fig11(quick: bool) -> Grid:
    k = 10 if quick else 100
    ps = (0.5, 0.8, 0.9, 0.99) if quick else (0.5, 0.6, 0.7, 0.8, 0.9, 0.95, 0.99)
    return [({"suite": s, "p": p}, _spec(w, trial_seed(11, s, i, r), p=p, n=10))
            for s in ("paper-10-1.2", "paper-10-1.6") for p in ps for w, i, r in _worlds(s, k)]


def fig12(quick: bool) -> Grid:
    k = 10 if quick else 100
    ns = (1, 5, 20, 100) if quick else (1, 2, 5, 10, 20, 50, 100, 200)
    return [({"suite": "paper-10-1.6", "n": n}, _spec(w, trial_seed(12, "paper-10-1.6", i, r), n=n))
            for n in ns for w, i, r in _worlds("paper-10-1.6", k)]


def table2(quick: bool) -> Grid:
    worlds, reps = (20, 5) if quick else (100, 100)
    return [({"suite": "paper-10-1.6"}, _spec(w, trial_seed(2, "paper-10-1.6", i, r), n=10))
            for w, i, r in _worlds("paper-10-1.6", worlds, reps)]


def fig16(quick: bool) -> Grid:
    k = 10 if quick else 100
    rows: Grid = []
    for suite in ("paper-10-1.2", "paper-10-1.6"):
        for strat, p in (("bft", None), ("bfet", None), ("lbe", 0.9), ("lbe", 0.95), ("lbe", 0.99)):
            label = strat if p is None else f"lbe p={p}"
            for w, i, r in _worlds(suite, k):
                # cover time does not depend on the manager; a small N that recovers by
                # doubling keeps the walk going to coverage whatever happens to the set
                rows.append(({"suite": suite, "strategy": label},
                             _spec(w, trial_seed(16, suite, i, r), strat, p, n=4, recover=True)))
    return rows


#: The readings of the feature metric the paper leaves open, as (dispersion norm, what sigma is): every
#: feature experiment runs each, labelled ``reading`` = "norm/sigma_is"; the defaults come first.
READINGS = tuple((norm, sigma_is) for sigma_is in ("std", "variance") for norm in ("trace", "spectral", "frobenius"))


def _reading(r: tuple[str, str]) -> str:
    return f"{r[0]}/{r[1]}"


def fig17(quick: bool) -> Grid:
    k = 3 if quick else 100
    s = "paper-10-1.6"
    rows: Grid = [({"panel": "a: N=8, omega=2", "reading": _reading(rd), "sigma": sigma},
                   _spec(w, trial_seed(17, s, i, r), p=0.9, n=8, features=sigma, omega=2.0, reading=rd))
                  for rd in READINGS
                  for sigma in ((1.0, 8.0, 64.0) if quick else (1.0, 2.0, 4.0, 8.0, 16.0, 32.0, 64.0))
                  for w, i, r in _worlds(s, k)]
    rows += [({"panel": "b: N=20, sigma=8", "reading": _reading(rd), "omega": om},
              _spec(w, trial_seed(170, s, i, r), p=0.9, n=20, features=8.0, omega=om, reading=rd))
             for rd in READINGS
             for om in ((1.5, 3.0) if quick else (1.0, 1.5, 2.0, 3.0, 5.0, 10.0))
             for w, i, r in _worlds(s, k)]
    return rows


def table4(quick: bool) -> Grid:
    k = 2 if quick else 10
    return [({"reading": _reading(rd), "sigma": sigma},
             _spec(w, trial_seed(4, "paper-30-1.6", i, r), features=sigma, reading=rd))
            for rd in READINGS for sigma in (4.0, 8.0, 16.0) for w, i, r in _worlds("paper-30-1.6", k)]


#: Fig. 14's feature run is repeated over this many walks (seeds) of the same world per reading:
#: one walk would decide a reading by a coin flip
FIG14_WALKS = 30


def fig14(quick: bool) -> Grid:
    world, walks = ("ci-tiny:6", 2) if quick else ("paper-50-1.2:0", FIG14_WALKS)
    suite = world.split(":")[0]
    return [({"run": "N=1000, no features"}, _spec(world, 14, n=1000))] + [
        ({"run": "N=8, sigma=4", "reading": _reading(rd)},
         _spec(world, trial_seed(14, suite, 0, r), n=8, features=4.0, reading=rd))
        for rd in READINGS for r in range(walks)]


#: the engine of the planar experiment (the two keep the same ranked sets; at N = 1000 on paper-50-1.2 a
#: reference trial runs past the reproduction's per-trial time limit)
PLANAR_ENGINE = "fast"


def planar(quick: bool) -> Grid:
    """LBE p = 0.99 and BFT to edge coverage, HMA N = 100 (N = 1000 at 50 nodes), planar off and on."""
    plan = [("paper-10-1.6", 2)] if quick else [("paper-10-1.6", 100), ("paper-10-2.0", 100), ("paper-30-1.2", 100),
                                                 ("paper-30-1.4", 100), ("paper-30-1.6", 100), ("paper-50-1.2", 10)]
    return [({"suite": suite, "strategy": label},
             _spec(w, trial_seed(16_000, suite, i, r), strat, p,
                   manager_options={"n": 1000 if suite == "paper-50-1.2" else 100, "engine": PLANAR_ENGINE}))
            for suite, k in plan for strat, p, label in (("lbe", 0.99, "lbe p=0.99"), ("bft", None, "bft"))
            for w, i, r in _worlds(suite, k)]


EXPERIMENTS: dict[str, Experiment] = {e.name: e for e in [
    Experiment("fig8", "Fig. 8 — fraction solved vs edge/node ratio (N = 100, to edge coverage)",
               "10 nodes: every strategy > 97% at ratio 1.2 and > 92% at 1.4; LBE retained the truth in 478 of 500 "
               "trials (476 ranked first); BFET not run at 30 nodes.", ("suite", "strategy"), fig8, "suite", "strategy",
               paper_values=tuple(((suite, strat), bound) for suite, bound in (("paper-10-1.2", "> 0.97"),
                                                                                ("paper-10-1.4", "> 0.92"))
                                  for strat in ("bft", "bfet", "lbe"))),
    Experiment("table1", "Table I — DST(1.05, 2) against HMA with N = the memory DST used (BFT, 10 nodes)",
               "Solved of 100 by DST / by HMA: 81 / 96 at ratio 1.2, 77 / 90 at 1.4, 82 / 87 at 1.6; DST's mean "
               "memory (most models at any level) 30.4 / 157.9 / 1564.5.", ("suite", "dst_s"), table1,
               kind="topobench.reproduce.kinds:table1", measures=("dst_memory", "dst_solved", "hma_solved"),
               columns=("trials", "dst_memory", "dst_memory_median", "dst_memory_max", "dst_solved", "dst_solved_ci",
                        "hma_solved", "hma_solved_ci", "wall_s"),
               paper_values=tuple(((suite, rule), text) for suite, text in (
                   ("paper-10-1.2", "memory 30.4; solved 0.81 DST, 0.96 HMA"),
                   ("paper-10-1.4", "memory 157.9; solved 0.77 DST, 0.90 HMA"),
                   ("paper-10-1.6", "memory 1564.5; solved 0.82 DST, 0.87 HMA")) for rule in ("held", "level"))),
    Experiment("fig11", "Fig. 11 — LBE's p vs fraction solved and cover time (N = 10, 10 nodes)",
               "Higher p solves more graphs but covers more slowly and more variably; the problem gets harder and "
               "cover time grows with density.", ("suite", "p"), fig11, "p", "suite"),
    Experiment("fig12", "Fig. 12 — fraction solved vs N (LBE p = 0.99, paper-10-1.6)",
               "Too small an N discards the true map more often; solved fraction rises with N.", ("suite", "n"),
               fig12, "n", "suite"),
    Experiment("fig13", "Fig. 13 — N needed and wall time vs graph size (ratio 1.2, N doubled from 1)",
               "The N needed grows quickly with graph size; for BFT the time is roughly proportional to N, for LBE "
               "it is not (its cover time is less predictable).", ("size", "strategy"), fig13, "size", "strategy",
               y=("n_needed", "wall_total_s"), kind="topobench.reproduce.kinds:fig13",
               measures=("n_needed", "wall_total_s"),
               columns=("trials", "solved", "ci", "n_needed", "n_needed_ci", "n_needed_median", "n_needed_max",
                        "wall_total_s", "wall_total_s_ci", "wall_total_s_max", "median_cover")),
    Experiment("table2", "Table II — rank of the true graph (LBE, N = 10, 10 nodes, ratio 1.6)",
               "7027 of 10 000 trials solved, 99.5% of them with the true graph ranked first.", ("suite",), table2,
               paper_values=((("paper-10-1.6",), "0.70; rank 1 in 0.995"),)),
    Experiment("table3", "Table III — the first 1000 hypotheses of the unpruned tree (10 nodes, ratio 1.6)",
               "Mean node coverage and model size normalised by coverage: BFT 8.48 (1.11), 1.22 (0.19); BFET 6.86 "
               "(1.78), 1.67 (0.30); LBE p = 0.95 5.57 (2.46), 2.15 (0.57); LBE p = 0.99 4.33 (1.86), 2.56 (0.79).",
               ("strategy",), table3, kind="topobench.reproduce.kinds:table3",
               measures=("coverage", "normalized_size"),
               columns=("trials", "coverage", "coverage_sd", "coverage_ci", "normalized_size", "normalized_size_sd",
                        "normalized_size_ci", "wall_s"),
               paper_values=((("bft",), "coverage 8.48 (sd 1.11); size 1.22 (sd 0.19)"),
                             (("bfet",), "coverage 6.86 (sd 1.78); size 1.67 (sd 0.30)"),
                             (("lbe p=0.95",), "coverage 5.57 (sd 2.46); size 2.15 (sd 0.57)"),
                             (("lbe p=0.99",), "coverage 4.33 (sd 1.86); size 2.56 (sd 0.79)"))),
    Experiment("fig16", "Fig. 16 — steps to edge coverage per strategy",
               "LBE's cover time rises steeply as p -> 1; BFET covers slowly.", ("suite", "strategy"), fig16,
               "strategy", "suite", y=("median_cover",)),
    Experiment("fig17", "Fig. 17 — features: sigma and omega sweeps (10 nodes, ratio 1.6, LBE p = 0.9)",
               "(a) N = 8, omega = 2: low sigma performs badly, informative features help markedly; (b) N = 20, "
               "sigma = 8: omega must exceed 1; large omega costs more computation.",
               ("panel", "reading", "sigma", "omega"), fig17, ("sigma", "omega"), "reading"),
    Experiment("table4", "Table IV — 30-node graphs, ratio 1.6, with features (N = 100)",
               "Solved 0.2 / 0.5 / 1.0 of 10 at sigma 4 / 8 / 16; none without features; took 29 h.",
               ("reading", "sigma"), table4, "sigma", "reading",
               paper_values=tuple(((_reading(rd), sigma), text) for rd in READINGS
                                  for sigma, text in ((4.0, "0.2"), (8.0, "0.5"), (16.0, "1.0")))),
    Experiment("fig14", "Fig. 14 — a 50-node graph (ratio 1.2, LBE p = 0.99)",
               "Solved with N = 1000, edge coverage at step 3918, in under an hour (MATLAB); with features "
               "(sigma = 4) N = 8 suffices.", ("run", "reading"), fig14),
    Experiment("planar", "Planarity — HMA with and without the planar prior on the same walks (not in the paper)",
               "Not the paper's: Savelli & Kuipers' planarity test on its tree.  Without it HMA N = 100 with LBE "
               "solves 0.29 of paper-30-1.4 and 0.05 of paper-30-1.6; the goal set for the prior is at least 0.9 "
               "and 0.8.", ("suite", "strategy"), planar, kind="topobench.reproduce.kinds:planar",
               measures=("plain_solved", "planar_solved", "plain_top_eq", "planar_top_eq", "plain_rank1_of_solved",
                         "planar_rank1_of_solved", "plain_exhausted", "planar_exhausted", "pruned_per_step",
                         "plain_wall_s", "planar_wall_s"),
               columns=("trials", "plain_solved", "planar_solved", "planar_solved_ci", "plain_top_eq",
                        "planar_top_eq", "plain_rank1_of_solved", "planar_rank1_of_solved", "plain_exhausted",
                        "planar_exhausted", "pruned_per_step", "plain_wall_s", "planar_wall_s", "median_cover"),
               paper_values=((("paper-30-1.4", "lbe p=0.99"), "goal: planar solved >= 0.9 (0.29 without)"),
                             (("paper-30-1.6", "lbe p=0.99"), "goal: planar solved >= 0.8 (0.05 without)"))),
]}


def capped(grid: Grid, worlds: int | None) -> Grid:
    """The grid with at most ``worlds`` distinct worlds per group of labels (a row of the
    report), the first ones in the grid's order, each with all its trials (seeds); None:
    the whole grid.  A smoke run: the kept tasks are the same tasks (the same keys), so
    a later uncapped run of the same grid resumes them."""
    if worlds is None:
        return grid
    seen: dict[str, set[str]] = {}
    out: Grid = []
    for labels, spec in grid:
        kept = seen.setdefault(json.dumps(labels, sort_keys=True), set())
        if spec.world in kept or len(kept) < worlds:
            kept.add(spec.world)
            out.append((labels, spec))
    return out


def tasks_of(exp: Experiment, quick: bool, worlds: int | None = None) -> list[Task]:
    """The experiment's tasks, keyed like a competition's: by experiment, labels, the
    trial's every setting and topobench's version (a release that changes behaviour
    reruns everything; a rerun of the same version resumes); ``worlds`` caps the worlds
    per row (:func:`capped`) without changing any task's key."""
    out = []
    for labels, spec in capped(exp.grid(quick), worlds):
        ident = {"experiment": exp.name, "quick": quick, "labels": labels, "spec": spec.model_dump(mode="json"),
                 "topobench": __version__}
        key = hashlib.sha256(json.dumps(ident, sort_keys=True, separators=(",", ":")).encode()).hexdigest()
        out.append(Task(key=key, ident=ident, spec=spec, kind=exp.kind))
    return out
