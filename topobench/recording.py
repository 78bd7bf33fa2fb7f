"""Rerun recordings of trials (``run --record``, ``compete --record``).

One ``.rrd`` file per trial, written through its own
``rerun.RecordingStream`` (application id ``topobench``, recording id derived
from the trial's key): no global stream, no viewer spawned, safe when several
processes record at once.  On the ``step`` sequence timeline:

* ``/world`` — the true world as a graph at the world's positions (a spring
  layout, seeded, when it has none); node colours show the robot (red), its
  recent trail (orange) and visited vertices (blue); ``/world/traversed`` holds
  the edges traversed so far, logged only when one is added;
* ``/hypotheses/<k>`` — the top-k retained hypotheses (default 3), each a graph
  of its own; pending gateways are small grey stub nodes ``v.p``;
* ``/metrics/*`` scalars, named and coloured — hypotheses held, the top
  model's vertices and pending gateways, theta of the top model (features on),
  ``truth_held`` (1 while the true map is among the retained hypotheses, else
  0) and ``true_rank`` (its rank while held; no point once it has dropped
  out, so a lost truth is never drawn as a rank);
* ``/events`` text — a closed model first appears, the true map drops out,
  edge coverage is reached, the set is exhausted or recovered.

**Streaming.**  The scalars are sent in batches while the trial runs — every
:data:`FLUSH_STEPS` steps or :data:`FLUSH_SECONDS` seconds, whichever comes
first — and the stream is flushed each time, so a viewer connected live
(``run --connect URL`` or ``--spawn``) shows progress, and a recording whose
process dies keeps everything up to its last flush.  The recorder lives in the
referee, never in the contestant: a contestant killed for time or memory ends
its trial (status ``timeout``/``oom``) and the recorder still writes the end
and closes the file, footer included.  :meth:`TrialRecorder.close` is
idempotent and runs on every path out of a trial.

The truth-dependent series (rank, coverage) come from the harness's
:class:`~topobench.harness.lineage.TrueLineage`, recorded beside the run; none
of it is fed to the strategy.  A default blueprint stored in the file lays out
the world, the hypothesis views, the time series and the event log.
"""

from __future__ import annotations

import hashlib
import math
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from .harness.lineage import TrueLineage, lineage_rank
from .protocols import Observation, TrialResult
from .robot import Robot
from .worlds.world import World

TRAIL = 8
#: the scalars go out at least every this many steps ...
FLUSH_STEPS = 50
#: ... and every this many seconds of a slow trial
FLUSH_SECONDS = 1.0
#: each series' name and colour in the viewer
SERIES = {"held": ("hypotheses held", 0x4A90D9FF), "top_vertices": ("top model: vertices", 0x7ED321FF),
          "top_pending": ("top model: pending gateways", 0xF5A623FF), "truth_held": ("true map held", 0x9013FEFF),
          "true_rank": ("true map's rank", 0xD0021BFF), "theta": ("theta of the top model", 0x50E3C2FF)}
_GREY, _BLUE, _ORANGE, _RED = 0x9E9E9EFF, 0x4A90D9FF, 0xF5A623FF, 0xD0021BFF
_PENDING = 0xBDBDBDFF


def _rr() -> Any:
    try:
        import rerun as rr
    except ImportError:
        from .errors import OptionError

        raise OptionError("recording needs rerun-sdk, a dependency of topobench missing from this environment: "
                          "pip install rerun-sdk") from None
    return rr


def end_event(result: TrialResult) -> str:
    """The last event of a recording: how the trial ended and where the true map stands."""
    verdict = f"solved, the true map ranked {result.rank}" if result.rank is not None else \
        "not solved, the true map not held"
    return f"trial ended: {result.status}, {verdict}"


def recording_name(ident: Mapping[str, Any], key: str) -> str:
    """The file name of a trial's recording in a ``compete --record`` folder, from its
    identity (a task's ``ident`` or its stored record, which holds the same fields):
    the leaderboard site finds the recordings by it."""
    i = ident
    return f"{i['track']}-{i['suite']}-{i['world']}-{i['repeat']}-{i['entry']}-{key[:10]}.rrd"


def recording_id(key: str) -> str:
    return hashlib.sha256(key.encode()).hexdigest()[:32]


def blueprint(top_k: int) -> Any:
    import rerun.blueprint as rrb

    hyp_views = [rrb.GraphView(origin=f"/hypotheses/{k}", name=f"hypothesis #{k + 1}") for k in range(top_k)]
    right = [rrb.Vertical(*hyp_views)] if hyp_views else []
    return rrb.Blueprint(
        rrb.Vertical(
            rrb.Horizontal(rrb.GraphView(origin="/world", name="true world"), *right),
            rrb.Horizontal(rrb.TimeSeriesView(origin="/metrics", name="metrics"),
                           rrb.TextLogView(origin="/events", name="events")),
            row_shares=[3, 2],
        ),
        collapse_panels=True,
    )


def _layout(world: World) -> np.ndarray:
    if world.positions is not None:
        return np.asarray(world.positions, dtype=float) * 400.0
    import networkx as nx

    pos = nx.spring_layout(world.to_networkx(), seed=0)
    return np.array([pos[v] for v in range(world.n)]) * 300.0


def spawn_viewer(port: int = 9876) -> str:
    """Start a rerun viewer (``rerun`` from rerun-sdk) listening on ``port``; its gRPC URL."""
    rr = _rr()
    rr.RecordingStream("topobench-spawn").spawn(port=port, connect=False)
    return f"rerun+http://127.0.0.1:{port}/proxy"


class TrialRecorder:
    """A :class:`~topobench.harness.trial.TrialObserver` that writes one ``.rrd``
    (``path``) and/or streams to a viewer or server at ``connect`` (a gRPC URL such
    as ``rerun+http://127.0.0.1:9876/proxy``)."""

    def __init__(self, path: str | Path | None, recording_id: str, top_k: int = 3, connect: str | None = None,
                 flush_steps: int = FLUSH_STEPS, flush_seconds: float = FLUSH_SECONDS) -> None:
        rr = _rr()
        self.rr = rr
        self.path = Path(path) if path is not None else None
        sinks = []
        if self.path is not None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            sinks.append(rr.FileSink(str(self.path)))
        if connect is not None:
            sinks.append(rr.GrpcSink(connect))
        if not sinks:
            raise ValueError("a recording needs a file or a viewer to connect to")
        self.top_k = top_k
        self.rec = rr.RecordingStream("topobench", recording_id=recording_id)
        self.rec.set_sinks(*sinks, default_blueprint=blueprint(top_k))
        self.series: dict[str, list[float]] = {k: [] for k in SERIES}
        self.steps: list[int] = []
        self.flush_steps, self.flush_seconds = flush_steps, flush_seconds
        self.flushed_at = time.monotonic()
        self.closed = False

    # -- the observer interface ---------------------------------------------------
    def on_start(self, world: World, robot: Robot, manager: Any) -> None:
        rr, rec = self.rr, self.rec
        self.world = world
        self.lineage = TrueLineage(world, robot.vertex)
        self.ids = [str(v) for v in range(world.n)]
        self.visited = {robot.vertex}
        self.pos = _layout(world)
        self.traversed: set[int] = set()
        self.traversed_pairs: list[tuple[str, str]] = []
        self.drawn: list[dict[str, Any] | None] = [None] * self.top_k
        self.drawn_structure: list[Any] = [None] * self.top_k
        self.truth_lost = False
        self.closed_seen = False
        self.covered = False
        self.recoveries = 0
        for name, (label, color) in SERIES.items():
            rec.log(f"/metrics/{name}", rr.SeriesLines(names=[label], colors=[color]), static=True)
        rec.set_time("step", sequence=0)
        rec.log("/world", rr.GraphNodes(self.ids, positions=self.pos, labels=self.ids), static=True)
        rec.log("/world", rr.GraphEdges([(str(a), str(b)) for a, _, b, _ in world.edges()], graph_type="undirected"),
                static=True)
        self._step(0, robot, manager)

    def on_step(self, step: int, action: int, obs: Observation, robot: Robot, manager: Any) -> None:
        self.lineage.move(action)
        self._step(step, robot, manager)

    def on_end(self, result: TrialResult, robot: Robot, manager: Any) -> None:
        rr, rec = self.rr, self.rec
        rec.set_time("step", sequence=robot.steps)
        rec.log("/events", rr.TextLog(end_event(result), level="INFO"))
        self.close()

    def close(self) -> None:
        """Send the scalars not yet sent, flush and close the stream (the file gets
        its footer); again, nothing."""
        if self.closed:
            return
        self.closed = True
        self._send_series()
        self.rec.flush()
        self.rec.disconnect()

    def _send_series(self) -> None:
        """The scalars gathered since the last batch, as columns (one call per series)."""
        rr, rec = self.rr, self.rec
        steps = np.asarray(self.steps, dtype=np.int64)
        for name, values in self.series.items():
            arr = np.asarray(values, dtype=float)
            keep = ~np.isnan(arr)
            if keep.any():
                rec.send_columns(f"/metrics/{name}", indexes=[rr.TimeColumn("step", sequence=steps[keep])],
                                 columns=rr.Scalars.columns(scalars=arr[keep]))
            values.clear()
        self.steps.clear()
        self.flushed_at = time.monotonic()

    # -- internals ----------------------------------------------------------------
    def _step(self, step: int, robot: Robot, manager: Any) -> None:
        rr, rec = self.rr, self.rec
        rec.set_time("step", sequence=step)
        self.visited.add(robot.vertex)
        if robot.edge_trail and robot.edge_trail[-1] not in self.traversed:
            self.traversed.add(robot.edge_trail[-1])
            a, b = robot.trail[-2], robot.trail[-1]
            self.traversed_pairs.append((str(min(a, b)), str(max(a, b))))
            rec.log("/world/traversed", rr.GraphNodes(self.ids, positions=self.pos),
                    rr.GraphEdges(self.traversed_pairs, graph_type="undirected"))
        colors = np.array([(_BLUE if v in self.visited else _GREY) for v in range(self.world.n)], dtype=np.uint32)
        colors[robot.trail[-TRAIL:]] = _ORANGE
        colors[robot.vertex] = _RED
        rec.log("/world", rr.GraphNodes(self.ids, colors=colors))
        held = manager.held
        ranked = manager.ranked(max(self.top_k, 1))
        for k in range(self.top_k):
            h = ranked[k] if k < held else None
            if h != self.drawn[k]:  # log a hypothesis view only when it changes
                if h is None:
                    rec.log(f"/hypotheses/{k}", rr.Clear(recursive=True))
                    self.drawn_structure[k] = None
                else:
                    self._log_hypothesis(k, h)
                self.drawn[k] = h
        truth = self.lineage.export()
        every: list[dict[str, Any]] | None = None  # the whole ranked set, exported once a step when needed
        if hasattr(manager, "rank_of"):
            rank = manager.rank_of(truth)
        else:
            every = manager.ranked()
            rank = lineage_rank(truth, every)
        top = ranked[0] if ranked else None
        self.steps.append(step)
        self.series["held"].append(held)
        self.series["top_vertices"].append(top["vertices"] if top else math.nan)
        self.series["top_pending"].append(top["pending"] if top else math.nan)
        self.series["truth_held"].append(0.0 if rank is None else 1.0)
        self.series["true_rank"].append(math.nan if rank is None else rank)
        self.series["theta"].append(top["theta"] if top and top.get("theta") is not None else math.nan)
        if len(self.steps) >= self.flush_steps or time.monotonic() - self.flushed_at >= self.flush_seconds:
            self._send_series()
            rec.flush()
        if rank is None and not self.truth_lost:
            self.truth_lost = True
            rec.log("/events", rr.TextLog(f"step {step}: the true map dropped out of the retained set", level="WARN"))
        if hasattr(manager, "has_closed"):
            closed = manager.has_closed()
        else:
            closed = any(h["closed"] for h in (manager.ranked() if every is None else every))
        if not self.closed_seen and closed:
            self.closed_seen = True
            rec.log("/events", rr.TextLog(f"step {step}: a closed model first appears", level="INFO"))
        if robot.covered and not self.covered:
            self.covered = True
            rec.log("/events", rr.TextLog(f"step {step}: edge coverage reached", level="INFO"))
        if getattr(manager, "status", "ok") == "exhausted" and held == 0:
            rec.log("/events", rr.TextLog(f"step {step}: the hypothesis set is exhausted", level="ERROR"))
        recs = getattr(manager, "recoveries", [])
        if len(recs) > self.recoveries:
            self.recoveries = len(recs)
            rec.log("/events", rr.TextLog(f"step {step}: recovered with N = {recs[-1][1]}", level="WARN"))

    def _log_hypothesis(self, k: int, h: dict[str, Any]) -> None:
        """Nodes (whose colours carry the robot's position) every time; edges only
        when the model's structure changed, since converting them dominates."""
        rr = self.rr
        structure = (h["edges"], h["pending_ports"])
        if structure != self.drawn_structure[k]:
            edges = [(f"h{v}", f"h{w}") for v, _p, w, _s in h["edges"]]
            edges += [(f"h{v}", f"p{v}.{p}") for v, p in h["pending_ports"]]
            self.rec.log(f"/hypotheses/{k}", rr.GraphEdges(edges, graph_type="undirected"))
            self.drawn_structure[k] = structure
        ids = [f"h{v}" for v in range(h["vertices"])]
        labels = [f"{v} (deg {d})" for v, d in enumerate(h["degrees"])]
        colors = np.array([_BLUE] * len(ids) + [_PENDING] * len(h["pending_ports"]), dtype=np.uint32)
        colors[h["position"][0]] = _RED
        pend = [f"p{v}.{p}" for v, p in h["pending_ports"]]
        self.rec.log(f"/hypotheses/{k}", rr.GraphNodes(ids + pend, labels=labels + ["gateway"] * len(pend),
                                                       colors=colors,
                                                       radii=[6.0] * len(ids) + [2.5] * len(pend)))

