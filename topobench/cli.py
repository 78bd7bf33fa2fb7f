"""The ``topobench`` command.

Every command has ``--help``; every command that reports has ``--json``
printing one JSON document on stdout.  A :class:`~topobench.errors.TopobenchError`
(bad file, unknown name or option, out-of-range value) is printed as
``topobench: error: <message>`` on stderr with exit status 2; plugins that
failed to load are reported once each as warnings on stderr.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any, Optional

import typer
from rich.console import Console

from . import __version__
from .errors import OptionError, TopobenchError

app = typer.Typer(add_completion=False, no_args_is_help=True, pretty_exceptions_enable=False,
                  help="Exploration strategies for pure topological mapping, in competition.")
# On a pipe rich would assume 80 columns and squash the tables; logs read better wide.
out = Console(soft_wrap=True, width=None if sys.stdout.isatty() else 200)
err = Console(stderr=True, soft_wrap=True, width=None if sys.stderr.isatty() else 200)


def _registry() -> Any:
    from .plugins import registry

    reg = registry()
    if not getattr(reg, "_warned", False):
        for name, reason in reg.failures:
            err.print(f"topobench: warning: plugin {name!r} not loaded: {reason}", markup=False, highlight=False)
        reg._warned = True  # type: ignore[attr-defined]
    return reg


def _emit_json(doc: Any) -> None:
    sys.stdout.write(json.dumps(doc) + "\n")


def _features(text: str | None) -> dict[str, Any] | None:
    if text is None:
        return None
    from .options import parse_kv

    kv = parse_kv([x for x in text.split(",") if x])
    bad = sorted(set(kv) - {"sigma", "m"})
    if bad or "sigma" not in kv:
        raise OptionError(f"--features {text!r}: use sigma=S[,m=M]")
    try:
        sigma = float(kv["sigma"])
        m = int(kv.get("m", 4))
    except ValueError:
        raise OptionError(f"--features {text!r}: sigma must be a number and m a whole number") from None
    if sigma < 0 or not 1 <= m <= 64:
        raise OptionError(f"--features {text!r}: need sigma >= 0 and 1 <= m <= 64")
    return {"sigma": sigma, "m": m}


@app.callback(invoke_without_command=True)
def _root(version: bool = typer.Option(False, "--version", help="print the version and exit")) -> None:
    if version:
        out.print(f"topobench {__version__}")
        raise typer.Exit()


@app.command()
def suites(as_json: bool = typer.Option(False, "--json", help="print JSON")) -> None:
    """The registered world suites: version, worlds, vertex/edge counts and content hash."""
    from .reports import suites_table

    reg = _registry()
    rows = []
    for name in reg.names("suite"):
        e = reg.get("suite", name)
        s = e.create()
        worlds = [s[i] for i in range(len(s))]
        nv = [w.n for w in worlds]
        ne = [w.n_edges for w in worlds]
        rows.append({"name": name, "plugin": e.plugin, "version": s.version, "worlds": len(s),
                     "vertices": [min(nv), max(nv)], "edges": [min(ne), max(ne)], "sha256": s.sha256})
    if as_json:
        _emit_json(rows)
    else:
        out.print(suites_table(rows))


@app.command()
def run(
    world: str = typer.Option(..., "--world", help="SUITE:INDEX or a world file (JSON, node-link JSON, GraphML, edge list)"),
    strategy: str = typer.Option("lbe", "--strategy", help="strategy name (see `topobench list`)"),
    strategy_option: list[str] = typer.Option([], "--strategy-option", help="K=V, repeatable"),
    manager: str = typer.Option("hma", "--manager", help="manager name"),
    manager_option: list[str] = typer.Option([], "--manager-option", help="K=V, repeatable"),
    stop: str = typer.Option("cover", "--stop", help="cover[:CAP] (default cap 20000), steps:T or halt[:CAP]"),
    features: Optional[str] = typer.Option(None, "--features", help="sigma=S[,m=M]: noisy feature vectors (off by default)"),
    seed: int = typer.Option(0, "--seed", min=0, help="the trial's seed"),
    save_log: Optional[Path] = typer.Option(None, "--save-log", help="write the observation log here"),
    record: Optional[Path] = typer.Option(None, "--record", help="write a rerun recording (.rrd) here"),
    record_top: int = typer.Option(3, "--record-top", min=0, help="hypotheses drawn in the recording"),
    as_json: bool = typer.Option(False, "--json", help="print the result as JSON"),
) -> None:
    """Run one trial and score it.  Exit 0 when the trial ran (whatever it
    solved), 1 when the strategy or manager failed (status error/invalid)."""
    from .harness.infer import write_log
    from .harness.trial import run_trial
    from .options import parse_kv
    from .protocols import TrialSpec
    from .reports import print_result

    reg = _registry()
    spec = TrialSpec(world=world, strategy=strategy, strategy_options=parse_kv(strategy_option), manager=manager,
                     manager_options=parse_kv(manager_option), stop=stop, features=_features(features), seed=seed)
    observer = None
    if record is not None:
        from .recording import TrialRecorder

        from .recording import recording_id

        observer = TrialRecorder(record, recording_id=recording_id(spec.model_dump_json()), top_k=record_top)
    outcome = run_trial(spec, reg, observer=observer)
    if save_log is not None:
        write_log(outcome.log, save_log)
    if as_json:
        _emit_json(outcome.result.model_dump(mode="json"))
    else:
        print_result(out, spec, outcome.result)
    if outcome.result.status in ("error", "invalid"):
        raise typer.Exit(1)


@app.command()
def infer(
    log: Path = typer.Argument(..., help="an observation log (JSON, see docs/formats.md)"),
    manager: str = typer.Option("hma", "--manager", help="manager name"),
    manager_option: list[str] = typer.Option([], "--manager-option", help="K=V, repeatable"),
    n: Optional[int] = typer.Option(None, "-n", min=1, help="hypotheses kept per level (top-N managers)"),
    double: bool = typer.Option(False, "--double", help="N = 1, 2, 4, ... until a closed model is retained"),
    top: Optional[int] = typer.Option(None, "--top", min=0, help="print only the best K hypotheses"),
    as_json: bool = typer.Option(False, "--json", help="print JSON"),
) -> None:
    """Ranked maps for a recorded observation log."""
    from .harness.infer import infer as run_infer
    from .harness.infer import read_log
    from .options import parse_kv
    from .reports import infer_table

    reg = _registry()
    parsed = read_log(log)
    res = run_infer(parsed, manager, parse_kv(manager_option), n=n, double=double, reg=reg)
    if as_json:
        _emit_json(res.to_json(top))
    else:
        infer_table(out, res.to_json(10 if top is None else top))


@app.command("list")
def list_entries(as_json: bool = typer.Option(False, "--json", help="print JSON")) -> None:
    """Every registered strategy, manager and suite with its plugin, version and options."""
    from .reports import entries_table

    reg = _registry()
    rows = [e.describe() for e in reg.all()]
    if as_json:
        _emit_json({"entries": rows, "plugins": reg.plugins,
                    "failures": [{"plugin": p, "reason": r} for p, r in reg.failures]})
    else:
        out.print(entries_table(rows))


@app.command()
def check(
    name: str = typer.Argument(..., help="a strategy or manager name, or a plugin name (checks all its entries)"),
    as_json: bool = typer.Option(False, "--json", help="print JSON"),
) -> None:
    """Conformance check of a plugin's entries; exit 0 on pass, 1 on failure."""
    from .check import run_checks
    from .reports import print_check

    reports = run_checks(name, _registry())
    if as_json:
        _emit_json({"ok": all(r.ok for r in reports), "reports": [r.to_json() for r in reports]})
    else:
        for r in reports:
            print_check(out, r)
    if not all(r.ok for r in reports):
        raise typer.Exit(1)


@app.command("new-plugin")
def new_plugin_cmd(
    name: str = typer.Argument(..., help="the plugin's name, e.g. my-walk (the package is topobench-my-walk)"),
    directory: Path = typer.Option(Path("."), "--dir", help="where to create the package"),
) -> None:
    """Write a ready plugin package (pyproject, entry point, strategy, README, tests)."""
    from .scaffold import new_plugin

    root = new_plugin(name, directory)
    out.print(f"created {root}; next: pip install -e {root} && topobench check {name}", markup=False)


@app.command()
def compete(
    competition: str = typer.Argument("standard", help="a shipped competition (standard, paper) or a .json file"),
    executor: str = typer.Option("local", "--executor", help="local (process pool) or dask"),
    scheduler: Optional[str] = typer.Option(None, "--scheduler", help="Dask scheduler address (default: a LocalCluster)"),
    workers: Optional[int] = typer.Option(None, "--workers", min=1, help="parallel trials (default: one per core)"),
    results: Optional[Path] = typer.Option(None, "--results", help="results file (default results/<name>.jsonl)"),
    out_dir: Path = typer.Option(Path("leaderboards"), "--out", help="where the leaderboard .json and .md go"),
    track: list[str] = typer.Option([], "--track", help="only these tracks (repeatable)"),
    entry: list[str] = typer.Option([], "--entry", help="only these entries (repeatable)"),
    force: bool = typer.Option(False, "--force", help="rerun trials already in the results file"),
    record: Optional[Path] = typer.Option(None, "--record", help="write rerun recordings (.rrd) into this folder"),
    record_only: str = typer.Option("failed", "--record-only", help="failed, sample:K or all"),
    record_top: int = typer.Option(3, "--record-top", min=0, help="hypotheses drawn in each recording"),
    as_json: bool = typer.Option(False, "--json", help="print the leaderboard as JSON"),
) -> None:
    """Run a competition: isolated trials, resumable results, leaderboard files."""
    from .competitions import load_competition
    from .harness.compete import compete as run_compete
    from .leaderboard import rich_tables

    reg = _registry()
    comp = load_competition(competition)
    res_path = results or Path("results") / f"{comp.name}.jsonl"
    log = err if as_json else out
    from .harness.compete import RecordPlan

    plan = RecordPlan.parse(record, record_only, record_top) if record is not None else None
    outcome = run_compete(comp, reg, res_path, out_dir, log, executor, workers, scheduler, force, track or None,
                          entry or None, record=plan)
    if as_json:
        _emit_json(outcome.board)
    else:
        for t in rich_tables(outcome.board):
            out.print(t)
        if outcome.files:
            out.print(f"wrote {outcome.files[0]} and {outcome.files[1]}; results in {res_path}", markup=False)


@app.command("leaderboard")
def leaderboard_cmd(
    results: Path = typer.Argument(Path("leaderboards/standard.results.jsonl"), help="a results file"),
    out_dir: Optional[Path] = typer.Option(None, "--out", help="also rewrite the .json and .md here"),
    as_json: bool = typer.Option(False, "--json", help="print JSON"),
) -> None:
    """Re-render a leaderboard from a results file without rerunning anything."""
    from . import leaderboard as lb
    from .harness.compete import meta_path
    from .harness.store import ResultsStore

    if not results.exists():
        raise OptionError(f"results file {results} does not exist")
    store = ResultsStore(results)
    if not len(store):
        raise OptionError(f"results file {results} holds no records")
    mp = meta_path(results)
    meta = json.loads(mp.read_text()) if mp.exists() else lb.environment()
    doc = lb.build(store.values(), meta)
    if out_dir is not None:
        lb.write(doc, out_dir)
    if as_json:
        _emit_json(doc)
    else:
        for t in lb.rich_tables(doc):
            out.print(t)


@app.command()
def reproduce(
    names: list[str] = typer.Argument(None, help="experiments (default: all implemented): fig8 fig11 fig12 table2 "
                                                 "fig16 fig17 table4 fig14"),
    quick: bool = typer.Option(False, "--quick", help="reduced trial counts: minutes instead of the paper's counts"),
    report: Path = typer.Option(Path("leaderboards/paper-reproduction.md"), "--out", help="the report"),
    results: Path = typer.Option(Path("results/reproduce"), "--results", help="folder of resumable results"),
    executor: str = typer.Option("local", "--executor", help="local or dask"),
    workers: Optional[int] = typer.Option(None, "--workers", min=1, help="parallel trials"),
) -> None:
    """Re-run the paper's experiments and write a report beside the paper's numbers (resumable)."""
    from .reproduce.report import reproduce as run_reproduce

    _registry()
    console = out
    path = run_reproduce(list(names or []), quick, report, results, console, executor, workers)
    console.print(f"wrote {path}", markup=False)


@app.command("schema")
def schema_cmd(
    name: Optional[str] = typer.Argument(None, help="world, log, competition or result"),
    write: Optional[Path] = typer.Option(None, "--write", help="write every schema into this folder as "
                                         "NAME.schema.json (docs/schemas is the committed copy)"),
) -> None:
    """Print the JSON Schema of a file format (generated from the models that read it)."""
    from .schemas import NAMES, schema_text, write_schemas

    if write is not None:
        for p in write_schemas(write):
            out.print(f"wrote {p}", markup=False)
    elif name is None:
        raise OptionError(f"name a schema ({', '.join(NAMES)}) or give --write FOLDER")
    else:
        sys.stdout.write(schema_text(name))


world_app = typer.Typer(no_args_is_help=True, help="World files: convert between formats.")
app.add_typer(world_app, name="world")


@world_app.command("convert")
def world_convert(
    source: str = typer.Argument(..., help="a world file (world JSON, node-link JSON, GraphML, edge list) or SUITE:INDEX"),
    target: Path = typer.Argument(..., help="the file to write"),
    fmt: Optional[str] = typer.Option(None, "--format", help="json, node-link or graphml (default: from the suffix "
                                      "of TARGET: .json, .node-link.json, .graphml)"),
) -> None:
    """Convert a world to the world JSON, node-link JSON or GraphML (each loads back as the same world)."""
    from .harness.worlds import resolve_world
    from .worlds.interop import format_of
    from .worlds.io import save_world

    kind = format_of(target, fmt)  # a bad target fails before anything is read
    world = resolve_world(source, None if Path(source).is_file() else _registry())  # plugins only for a suite
    save_world(world, target, kind)
    out.print(f"wrote {target} ({kind}: {world.n} vertices, {world.n_edges} edges)", markup=False)


def main() -> None:
    try:
        app(standalone_mode=True)
    except TopobenchError as exc:
        err.print(f"topobench: error: {exc}", markup=False, highlight=False)
        sys.exit(2)
