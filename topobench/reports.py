"""Human-readable rendering of command results (rich tables and summaries)."""

from __future__ import annotations

from typing import Any

from rich.console import Console
from rich.table import Table

from .protocols import TrialResult, TrialSpec


def suites_table(rows: list[dict[str, Any]]) -> Table:
    t = Table(title="world suites")
    for col in ("name", "plugin", "version", "worlds", "vertices", "edges", "planar", "sha256"):
        t.add_column(col, justify="right" if col in ("worlds", "vertices", "edges", "planar") else "left")
    for r in rows:
        span = lambda a: str(a[0]) if a[0] == a[1] else f"{a[0]}-{a[1]}"  # noqa: E731
        flat = sum(r["planar"])
        t.add_row(r["name"], r["plugin"], r["version"], str(r["worlds"]), span(r["vertices"]), span(r["edges"]),
                  "all" if flat == r["worlds"] else f"{flat} of {r['worlds']}", r["sha256"][:16])
    return t


def reached(what: str, step: int | None) -> str:
    """``edge coverage at step 12`` or ``edge coverage not reached``."""
    return f"{what} at step {step}" if step is not None else f"{what} not reached"


def print_world_info(console: Console, doc: dict[str, Any]) -> None:
    console.print(f"{doc['name']} ({doc['world']}): {doc['vertices']} vertices, {doc['edges']} edges"
                  + ("" if doc["simple_graph"] else " (loops or parallel edges)")
                  + ("; planar rotation system" if doc["planar"] else f"; rotation system of genus {doc['genus']}"),
                  markup=False, highlight=False)
    console.print(f"  automaton: {doc['states']} states (vertex, entry port), {doc['classes']} after minimisation"
                  + (" (rigid: no other map of its size looks the same)" if doc["rigid"] else ""),
                  markup=False, highlight=False)
    for c in ("simple", "multigraph"):
        f = doc[c]
        verdict = "identifiable" if f["identifiable"] else "NOT identifiable"
        if f["identifiable"]:
            verdict += " and unique" if f["unique"] else " (another map of its size looks the same)"
        console.print(f"  {c} hypotheses: {verdict}; smallest equivalent map has {f['minimal_vertices']} vertices",
                      markup=False, highlight=False)


def print_result(console: Console, spec: TrialSpec, r: TrialResult) -> None:
    console.print(f"[bold]{spec.strategy}[/] on {spec.world} with {spec.manager} (stop {spec.stop}, seed {spec.seed})")
    verdict = "[green]solved[/]" if r.solved else "[red]not solved[/]"
    console.print(f"  status {r.status}: {verdict}; true map rank {r.rank if r.rank else '-'}; "
                  f"isomorphic model held: {'yes' if r.isomorphic else 'no'}")
    if r.top_equivalent is not None:
        ident = "" if r.identifiable else " (the world is not identifiable: a smaller map predicts the same)"
        console.print(f"  top map predicts every observation: {'yes' if r.top_equivalent else 'no'}{ident}")
    console.print(f"  {r.steps} steps; {reached('edge coverage', r.cover_step)}; "
                  f"{reached('vertex coverage', r.vertex_cover_step)}"
                  + ("; stopped by the step cap" if r.capped else "") + ("; the strategy halted" if r.halted else ""))
    console.print(f"  most hypotheses held {r.max_hypotheses}; peak manager state {r.peak_bytes / 1024:.1f} KiB; "
                  f"inference {r.wall_s:.3f} s")
    if r.reason:
        console.print(f"  reason: {r.reason}", markup=False)


def infer_table(console: Console, doc: dict[str, Any]) -> None:
    sizes = doc["level_sizes"]
    console.print(f"status {doc['status']}; N = {doc['n']}; {len(sizes)} observations; most held {max(sizes)}; "
                  f"{doc['wall_s']:.3f} s" + (f"; tried N = {doc['attempts']}" if doc.get("attempts") else ""))
    t = Table(title="ranked hypotheses")
    for col in ("rank", "vertices", "pending", "closed", "theta", "position", "edges"):
        t.add_column(col)
    for i, h in enumerate(doc["hypotheses"]):
        edges = " ".join(f"{v}.{p}-{w}.{s}" for v, p, w, s in h["edges"])
        theta = "-" if h["theta"] is None else f"{h['theta']:.3f}"
        t.add_row(str(i + 1), str(h["vertices"]), str(h["pending"]), "yes" if h["closed"] else "no", theta,
                  f"{h['position'][0]}.{h['position'][1]}", edges if len(edges) < 120 else edges[:117] + "...")
    console.print(t)


def entries_table(rows: list[dict[str, Any]]) -> Table:
    t = Table(title="registered entries")
    for col in ("kind", "name", "plugin", "version", "options", "description"):
        t.add_column(col)
    for r in rows:
        props = r["options"].get("properties", {})
        opts = ", ".join(f"{k}={v.get('default')!r}" for k, v in props.items()) or "-"
        t.add_row(r["kind"], r["name"], r["plugin"], r["version"], opts, r["description"])
    return t


def print_check(console: Console, rep: Any) -> None:
    head = "[green]PASS[/]" if rep.ok else "[red]FAIL[/]"
    console.print(f"{head} {rep.kind} {rep.entry} (plugin {rep.plugin})")
    for c in rep.checks:
        mark = "[green]ok[/]  " if c.ok else "[red]FAIL[/]"
        console.print(f"  {mark} {c.name}" + (f": {c.detail}" if c.detail else ""), highlight=False)
    if rep.step_us_mean:
        console.print(f"  time per step: mean {rep.step_us_mean:.1f} us, max {rep.step_us_max:.1f} us "
                      "(the max leaves out each walk's first call, a warm-up)")
