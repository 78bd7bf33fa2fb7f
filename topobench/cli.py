"""The ``topobench`` command.

Every command has ``--help``; every command that reports has ``--json``
printing one JSON document on stdout.  A :class:`~topobench.errors.TopobenchError`
(bad file, unknown name or option, out-of-range value) is printed as
``topobench: error: <message>`` on stderr with exit status 2; an
:class:`~topobench.errors.InfrastructureError` (a preload or sandbox that cannot
start, a lost worker or scheduler, a full disk: nothing the input or an entry
did) as ``topobench: error: <kind>: <message>`` with exit status 3; plugins that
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
from .errors import InfrastructureError, InfrastructureFailures, OptionError, TopobenchError

app = typer.Typer(add_completion=False, no_args_is_help=True, pretty_exceptions_enable=False, rich_markup_mode="markdown",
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


def _catalog(validate: list[tuple[str, str, dict[str, Any]]] = [], sandbox: str | None = None,  # noqa: B006
             plugins: bool = True) -> Any:
    """The installed entries as data, from the contestant's discovery (no plugin code
    runs in this process); plugins that failed to load are reported once each.
    ``sandbox`` None: ``TOPOBENCH_SANDBOX``, else auto."""
    import os

    from .harness.catalog import discover
    from .plugins import restrict_to_builtins

    restrict_to_builtins()
    sandbox = sandbox or os.environ.get("TOPOBENCH_SANDBOX", "auto")
    cat = discover(validate, sandbox, plugins=plugins)
    for name, reason in cat.failures:
        err.print(f"topobench: warning: plugin {name!r} not loaded: {reason}", markup=False, highlight=False)
    return cat


def _is_file(text: str) -> bool:
    """Whether ``text`` names an existing file; a name the system refuses (too long,
    a NUL) is no file, and the world resolver then says what is wrong with it."""
    try:
        return Path(text).is_file()
    except (OSError, ValueError):
        return False


def _emit_json(doc: Any) -> None:
    sys.stdout.write(json.dumps(doc) + "\n")


def _features(text: str | None) -> dict[str, Any] | None:
    """``--features sigma=S[,m=M][,sigma_is=std|variance]`` as FeatureSettings fields."""
    if text is None:
        return None
    from .options import parse_kv

    kv = parse_kv([x for x in text.split(",") if x])
    bad = sorted(set(kv) - {"sigma", "m", "sigma_is"})
    if bad or "sigma" not in kv:
        raise OptionError(f"--features {text!r}: use sigma=S[,m=M][,sigma_is=std|variance]")
    from pydantic import ValidationError

    from .jsonio import first_error
    from .protocols import FeatureSettings

    try:
        return FeatureSettings(**kv).model_dump()  # type: ignore[arg-type]
    except ValidationError as exc:
        raise OptionError(f"--features {text!r}: {first_error(exc)} (use sigma=S[,m=M][,sigma_is=std|variance])") from None


@app.callback(invoke_without_command=True)
def _root(version: bool = typer.Option(False, "--version", help="print the version and exit")) -> None:
    if version:
        out.print(f"topobench {__version__}")
        raise typer.Exit()


def _suite_rows(cat: Any) -> list[dict[str, Any]]:
    from .harness.catalog import referee_registry

    return [e.describe() for e in referee_registry(cat).all() if e.kind == "suite"]


@app.command()
def suites(as_json: bool = typer.Option(False, "--json", help="print JSON")) -> None:
    """The registered world suites: version, worlds, vertex/edge counts, planar worlds and content hash."""
    from .harness.catalog import referee_registry
    from .identify import source_identifiability
    from .reports import suites_table
    from .suites import planarity

    reg = referee_registry(_catalog())
    rows = []
    for name in reg.names("suite"):
        e = reg.get("suite", name)
        s = e.create()
        worlds = [s[i] for i in range(len(s))]
        nv = [w.n for w in worlds]
        ne = [w.n_edges for w in worlds]
        rows.append({"name": name, "plugin": e.plugin, "version": s.version, "worlds": len(s),
                     "vertices": [min(nv), max(nv)], "edges": [min(ne), max(ne)], "sha256": s.sha256,
                     "identifiability": source_identifiability(s), "planar": list(planarity(s))})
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
    features: Optional[str] = typer.Option(
        None, "--features", help="sigma=S[,m=M][,sigma_is=std|variance]: noisy feature vectors (off by default); "
        "sigma is the standard deviation of the vertices' feature means unless sigma_is=variance"),
    seed: int = typer.Option(0, "--seed", min=0, max=2**64 - 1, help="the trial's seed"),
    save_log: Optional[Path] = typer.Option(None, "--save-log", help="write the observation log here"),
    record: Optional[Path] = typer.Option(None, "--record", help="write a rerun recording (.rrd) here"),
    record_top: int = typer.Option(3, "--record-top", min=0, help="hypotheses drawn in the recording"),
    connect: Optional[str] = typer.Option(None, "--connect", help="stream the recording live to a rerun viewer or "
                                          "server at this gRPC URL (e.g. rerun+http://127.0.0.1:9876/proxy)"),
    spawn: bool = typer.Option(False, "--spawn", help="start a rerun viewer and stream the recording to it live"),
    time_limit: float = typer.Option(600.0, "--time-limit", min=0.001, help="wall-time limit of the trial, seconds"),
    memory_mb: int = typer.Option(2048, "--memory-mb", min=64, help="memory budget of the contestant, MB"),
    sandbox: str = typer.Option("auto", "--sandbox", envvar="TOPOBENCH_SANDBOX", help="how the contestant is confined: auto, bwrap or process"),
    as_json: bool = typer.Option(False, "--json", help="print the result as JSON"),
) -> None:
    """Run one trial and score it, refereed as in a competition: the strategy and
    manager run in a sandboxed contestant process (a plugin's prints go to its
    output, shown as the result's stderr tail on failure).  Exit 0 when the
    trial ran (whatever it solved), 1 when the strategy or manager failed
    (status error/invalid/timeout/oom)."""
    from .harness.catalog import referee_registry
    from .harness.infer import write_log
    from .harness.isolation import Limits
    from .harness.referee import ContestantPool, referee_trial
    from .options import parse_kv
    from .plugins import builtin_registry
    from .protocols import TrialSpec
    from .reports import print_result

    from .paths import check_output_file

    for path, what in ((save_log, "--save-log"), (record, "--record")):
        if path is not None:
            check_output_file(path, what)  # before the trial runs, not after
    spec = TrialSpec(world=world, strategy=strategy, strategy_options=parse_kv(strategy_option), manager=manager,
                     manager_options=parse_kv(manager_option), stop=stop, features=_features(features), seed=seed)
    from .harness.worlds import split_ref

    builtins = builtin_registry()
    # a reference that is neither a file nor SUITE:INDEX is an error whatever is installed
    ref = None if _is_file(world) else split_ref(world)
    need_plugins = (strategy not in builtins.entries["strategy"] or manager not in builtins.entries["manager"]
                    or (ref is not None and ref[0] not in builtins.entries["suite"]))
    cat = _catalog([("strategy", strategy, spec.strategy_options), ("manager", manager, spec.manager_options)],
                   sandbox, plugins=need_plugins)
    cat.check_options("strategy", strategy, spec.strategy_options)
    cat.check_options("manager", manager, spec.manager_options)
    observer = None
    if spawn and connect is not None:
        raise OptionError("--spawn starts a viewer to stream to; --connect names one already running: give one")
    if record is not None or connect is not None or spawn:
        from .recording import TrialRecorder, recording_id, spawn_viewer

        observer = TrialRecorder(record, recording_id=recording_id(spec.model_dump_json()), top_k=record_top,
                                 connect=spawn_viewer() if spawn else connect)
    try:
        with ContestantPool(sandbox, memory_mb) as pool:
            refereed = referee_trial(spec, Limits(time_limit, memory_mb, sandbox=sandbox),
                                     cat.plugins_for(strategy, manager), pool, referee_registry(cat), observer)
    finally:
        if observer is not None:
            observer.close()
    outcome = refereed.outcome
    if refereed.stderr_tail and not as_json:
        err.print(f"the contestant's output ends:\n{refereed.stderr_tail}", markup=False, highlight=False)
    if as_json:  # the result first: a log that cannot be written must not lose it
        _emit_json(outcome.result.model_dump(mode="json"))
    else:
        print_result(out, spec, outcome.result)
    if save_log is not None:
        write_log(outcome.log, save_log)
    if outcome.result.status in ("error", "invalid", "timeout", "oom"):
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
    """Ranked maps for a recorded observation log.

    A built-in manager runs without importing any plugin (a broken or hanging
    one cannot stop it); a plugin's manager runs in this process — the log is
    the caller's and no ground truth is at stake, so there is nothing to referee.
    """
    from .harness.infer import infer as run_infer
    from .harness.infer import read_log
    from .options import parse_kv
    from .plugins import builtin_registry
    from .reports import infer_table

    reg = builtin_registry()
    if manager not in reg.names("manager"):
        reg = _registry()
    parsed = read_log(log)
    res = run_infer(parsed, manager, parse_kv(manager_option), n=n, double=double, reg=reg)
    if as_json:
        _emit_json(res.to_json(top))
    else:
        infer_table(out, res.to_json(10 if top is None else top))


@app.command("list")
def list_entries(as_json: bool = typer.Option(False, "--json", help="print JSON")) -> None:
    """Every installed strategy, manager and suite with its plugin, version, distribution,
    content hash and options (read by each plugin's sandboxed discovery)."""
    from .reports import entries_table

    reg = _catalog()
    rows = [e.describe() for e in reg.all()] + _suite_rows(reg)
    if as_json:
        _emit_json({"entries": rows, "plugins": reg.plugins,
                    "failures": [{"plugin": p, "reason": r} for p, r in reg.failures]})
    else:
        out.print(entries_table(rows))


@app.command()
def check(
    name: str = typer.Argument(..., help="a strategy or manager name, or a plugin name (checks all its entries)"),
    sandbox: str = typer.Option("auto", "--sandbox", envvar="TOPOBENCH_SANDBOX", help="how the plugin is confined: auto, bwrap or process"),
    as_json: bool = typer.Option(False, "--json", help="print JSON"),
) -> None:
    """Conformance check of a plugin's entries, run refereed and sandboxed as in a
    competition; exit 0 on pass, 1 on failure."""
    from .check import UNKNOWN_OPTION, run_checks
    from .reports import print_check

    # every entry may be the one checked: ask each plugin's discovery about an unknown key
    probe = [(k, "*", UNKNOWN_OPTION) for k in ("strategy", "manager")]
    reports = run_checks(name, _catalog(probe, sandbox), sandbox)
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
    out_dir: Path = typer.Option(Path("results"), "--out", help="where the leaderboard .json and .md go"),
    track: list[str] = typer.Option([], "--track", help="only these tracks (repeatable)"),
    entry: list[str] = typer.Option([], "--entry", help="also run these entries, beside each track's own "
                                    "(repeatable)"),
    only: bool = typer.Option(False, "--only", help="run the --entry entries alone, without the tracks' own"),
    force: bool = typer.Option(False, "--force", help="rerun trials already in the results file"),
    record: Optional[Path] = typer.Option(None, "--record", help="write rerun recordings (.rrd) into this folder"),
    record_only: str = typer.Option("failed", "--record-only", help="failed, sample:K or all"),
    record_top: int = typer.Option(3, "--record-top", min=0, help="hypotheses drawn in each recording"),
    wide: bool = typer.Option(False, "--wide", help="every column (plugin, trials, resources, per-suite scores)"),
    all_installed: bool = typer.Option(False, "--all-installed", help="every installed entry of each track's kind, "
                                       "not only those the competition names (the local loop of a plugin author)"),
    sandbox: str = typer.Option("auto", "--sandbox", envvar="TOPOBENCH_SANDBOX", help="how contestants are confined: auto, bwrap or process"),
    batch: Optional[int] = typer.Option(None, "--batch", min=1, help="at most this many trials of one entry run in "
                                        "one contestant process, one after another (default 16 locally, 8 on Dask; "
                                        "1: a fresh process for every trial)"),
    as_json: bool = typer.Option(False, "--json", help="print the leaderboard as JSON"),
) -> None:
    """Run a competition: refereed, sandboxed trials, resumable results, leaderboard files."""
    from .competitions import load_competition
    from .harness.compete import compete as run_compete
    from .harness.plan import validation_requests

    comp = load_competition(competition)
    reg = _catalog(validation_requests(comp), sandbox)
    res_path = results or Path("results") / f"{comp.name}.jsonl"
    log = err if as_json else out
    from .harness.compete import RecordPlan

    plan = RecordPlan.parse(record, record_only, record_top) if record is not None else None
    outcome = run_compete(comp, reg, res_path, out_dir, log, executor, workers, scheduler, force, track or None,
                          entry or None, record=plan, all_installed=all_installed, sandbox=sandbox, batch=batch,
                          only=only)
    if as_json:
        _emit_json(outcome.board)
    else:
        _print_board(outcome.board, wide)
        if outcome.files:
            out.print(f"wrote {outcome.files[0]} and {outcome.files[1]}; results in {res_path}", markup=False)
    if outcome.files:
        from .harness.compete import remember_last

        remember_last(outcome.files[0], res_path)


@app.command("leaderboard")
def leaderboard_cmd(
    results: Optional[list[Path]] = typer.Argument(None, help="a results file (default: the leaderboard the last "
                                                               "`compete` in this folder wrote); with --html, one "
                                                               "or more, one competition each"),
    out_dir: Optional[Path] = typer.Option(None, "--out", help="also rewrite the .json and .md here"),
    wide: bool = typer.Option(False, "--wide", help="every column (plugin, trials, resources, per-suite scores)"),
    as_json: bool = typer.Option(False, "--json", help="print JSON"),
    html: Optional[Path] = typer.Option(None, "--html", help="write the board as a static web site into this "
                                        "folder (an index, a page per competition and per entry; no server needed)"),
    recordings: Optional[Path] = typer.Option(None, "--recordings", help="with --html: link the recordings "
                                              "`compete --record` wrote into this folder from the entries' pages"),
) -> None:
    """Re-render a leaderboard from a results file without rerunning anything.

    Entries' descriptions come from the results' meta file when it records them,
    else from the installed plugins (an entry no longer installed has none).
    `--html DIR` writes the web site (`DIR/index.html`) instead of printing the board."""
    paths = list(results or [])
    if recordings is not None and html is None:
        raise OptionError("--recordings needs --html (the recordings are linked from the site's entry pages)")
    if len(paths) > 1 and (html is None or out_dir is not None or as_json):
        raise OptionError("several results files make one web site: give --html DIR, and no --out or --json")
    if html is not None:
        _write_site(paths, html, out_dir, as_json, recordings)
        return
    from . import leaderboard as lb
    from .jsonio import read_json

    if not paths:
        from .harness.compete import last_board

        doc = read_json(last_board(), OptionError, "leaderboard file")
        if not isinstance(doc, dict) or not isinstance(doc.get("competition"), str):
            raise OptionError("the last competition's leaderboard file is not a leaderboard")
        _check_board_out(out_dir, doc["competition"], [])
    else:
        doc = _board_of(paths[0], out_dir)
    if out_dir is not None:
        lb.write(doc, out_dir)
    if as_json:
        _emit_json(doc)
    else:
        _print_board(doc, wide)


def _write_site(paths: list[Path], html: Path, out_dir: Optional[Path], as_json: bool,
                recordings: Optional[Path]) -> None:
    """``leaderboard --html``: the site from each results file's board (the last
    ``compete``'s results when none is named), plus ``--out``'s files for one."""
    from . import leaderboard as lb
    from . import site
    from .harness.store import meta_path
    from .paths import check_output_dir

    check_output_dir(html, "--html")  # before any work
    if not paths:
        from .harness.compete import last_results

        paths = [last_results()]
    sources, inputs = [], []
    for p in paths:
        records, meta = _read_results(p)
        _check_board_out(out_dir, records[0]["competition"], [p, meta_path(p)])
        descriptions = _descriptions(meta)
        doc = lb.build(records, meta if meta is not None else lb.environment(), descriptions)
        # no meta file: the pages say so rather than show this machine and today's date
        sources.append(site.source(p, doc, records, recordings, provenance=meta is not None))
        inputs += [p, meta_path(p)]
    written = site.write(sources, html, inputs)
    if out_dir is not None:
        lb.write(sources[0].doc, out_dir)
    if as_json:
        _emit_json(sources[0].doc)
    else:
        out.print(f"wrote {len(written)} pages into {html}; open {html / 'index.html'}", markup=False)


def _print_board(doc: dict[str, Any], wide: bool) -> None:
    """The board's tables; soft_wrap off so captions and descriptions wrap at the width."""
    from .leaderboard import rich_tables

    for t in rich_tables(doc, wide, out.width):
        out.print(t, soft_wrap=False)


def _check_board_out(out_dir: Optional[Path], name: str, inputs: list[Path]) -> None:
    """``--out`` must be a writable folder whose board files are none of the inputs."""
    from . import leaderboard as lb
    from .paths import check_output_dir, check_output_file, same_file

    if out_dir is None:
        return
    check_output_dir(out_dir, "--out")
    for board in lb.board_paths(name, out_dir):
        check_output_file(board, "--out")
        if any(same_file(board, p) for p in inputs):
            raise OptionError(f"--out {out_dir}: the leaderboard file {board} would overwrite its input")


def _read_results(results: Path) -> tuple[list[dict[str, Any]], Optional[dict[str, Any]]]:
    """A results file's records (one competition) and the meta file beside it (None
    when there is none); never writes its input."""
    from .harness.store import CompetitionRecord, ResultsStore, meta_path, repair_hint
    from .jsonio import read_json

    if not results.exists():
        raise OptionError(f"results file {results} does not exist")
    store = ResultsStore(results, model=CompetitionRecord)  # reads; never writes its input
    if store.torn_line is not None:
        err.print(f"topobench: warning: ignored the torn last line {store.torn_line} of {results} (an interrupted "
                  f"write); {repair_hint(results)} drops it", markup=False, highlight=False)
    if not len(store):
        raise OptionError(f"results file {results} holds no records")
    records = list(store.values())
    names = sorted({r["competition"] for r in records})
    if len(names) > 1:
        raise OptionError(f"results file {results} mixes competitions {', '.join(names)}; a board ranks one")
    mp = meta_path(results)
    meta = read_json(mp, OptionError, "results meta file") if mp.exists() else None
    if meta is not None and not isinstance(meta, dict):
        raise OptionError(f"results meta file {mp}: not a JSON object")
    return records, meta


def _descriptions(meta: Optional[dict[str, Any]]) -> dict[str, str]:
    """The entries' descriptions: those stored in the meta file (taken out of it), else
    the installed plugins' (asked only after the output checks, as plugins load slowly)."""
    descriptions = meta.pop("descriptions", None) if meta is not None else None
    return _registry().descriptions() if descriptions is None else descriptions


def _board_of(results: Path, out_dir: Optional[Path]) -> dict[str, Any]:
    """The leaderboard built from a results file (and the environment noted beside it,
    else this machine's); never writes its input."""
    from . import leaderboard as lb
    from .harness.store import meta_path

    records, meta = _read_results(results)
    _check_board_out(out_dir, records[0]["competition"], [results, meta_path(results)])
    descriptions = _descriptions(meta)
    return lb.build(records, meta if meta is not None else lb.environment(), descriptions)


results_app = typer.Typer(no_args_is_help=True, help="Look after results files.")
app.add_typer(results_app, name="results")


@results_app.command("export")
def results_export(
    results: Path = typer.Argument(..., help="a results file"),
    fmt: str = typer.Option(..., "--format", help="csv or parquet (parquet needs pyarrow: pip install "
                            "'topobench[data]')"),
    out_file: Optional[Path] = typer.Option(None, "--out", help="the table's file (default: RESULTS with the "
                                            "format's suffix)"),
) -> None:
    """Write a results file as a flat table: one row per trial, the same typed
    columns for every record (the columns of `topobench.load_results`)."""
    from .paths import check_output_file
    from .results_table import check_format, export

    check_format(fmt)  # before the output check: the target's suffix comes from it
    target = out_file or results.with_suffix("." + fmt)
    check_output_file(target, "--out")
    if target.resolve() == results.resolve():
        raise OptionError(f"--out {target}: that is the results file itself")
    rows = export(results, target, fmt)
    out.print(f"wrote {target} ({rows} rows)", markup=False)


@results_app.command("repair")
def results_repair(
    results: Path = typer.Argument(..., help="a results file"),
    drop_corrupt: bool = typer.Option(False, "--drop-corrupt", help="also drop every line that is not a valid record"),
) -> None:
    """Drop a torn last line (an interrupted write) from a results file.

    Only bytes that are not a valid record are dropped — a last record without
    its final newline is kept — and they are appended to FILE.dropped, not lost.
    A corrupt line elsewhere is an error unless --drop-corrupt is given.
    Reading a results file (compete, leaderboard) never changes it; this does."""
    from .harness.store import repair

    rep = repair(results, drop_corrupt)
    if rep.aside is None:
        out.print(f"{results}: nothing to repair ({rep.kept} records)", markup=False)
        return
    what = ([f"the torn last line {rep.torn}"] if rep.torn else []) + [f"corrupt line {n}" for n in rep.corrupt]
    out.print(f"{results}: dropped {', '.join(what)} (saved in {rep.aside}); {rep.kept} records kept", markup=False)


@app.command()
def reproduce(
    names: list[str] = typer.Argument(None, help="experiments (default: all): fig8 table1 fig11 fig12 fig13 table2 "
                                                 "table3 fig16 fig17 table4 fig14 planar"),
    quick: bool = typer.Option(False, "--quick", help="reduced trial counts: minutes instead of the paper's counts"),
    worlds: Optional[int] = typer.Option(None, "--worlds", min=1,
                                         help="at most K worlds per row of the report, each with all its seeds "
                                              "(a smoke run; the same trials as the uncapped grid's first ones)"),
    report: Optional[Path] = typer.Option(None, "--out", help="the report (default results/paper-reproduction.md, "
                                                             "results/paper-reproduction-quick.md with --quick or --worlds)"),
    results: Path = typer.Option(Path("results/reproduce"), "--results", help="folder of resumable results"),
    executor: str = typer.Option("local", "--executor", help="local or dask"),
    workers: Optional[int] = typer.Option(None, "--workers", min=1, help="parallel trials"),
) -> None:
    """Re-run the paper's experiments and write a report beside the paper's numbers (resumable)."""
    from .plugins import restrict_to_builtins
    from .reproduce.report import reproduce as run_reproduce

    restrict_to_builtins()  # the experiments run built-in entries only
    console = out
    path = run_reproduce(list(names or []), quick, report, results, console, executor, workers, worlds)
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


world_app = typer.Typer(no_args_is_help=True, help="World files: convert between formats, inspect identifiability.")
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



@world_app.command("info")
def world_info(
    world: str = typer.Argument(..., help="SUITE:INDEX or a world file (JSON, node-link JSON, GraphML)"),
    as_json: bool = typer.Option(False, "--json", help="print JSON"),
) -> None:
    """Size, genus and identifiability of a world under simple and multigraph hypotheses.

    Identifiable: no smaller map of the class predicts the same observations
    (degrees) from the anchored start; minimal_vertices is that smallest map's size.
    Genus: of the world's rotation system (0: planar, so the managers' planar
    option never prunes its truth)."""
    from .harness.worlds import resolve_world
    from .identify import world_facts
    from .mapping.genus import world_genus
    from .reports import print_world_info

    w = resolve_world(world, _registry())
    g = world_genus(w)
    doc = {"world": world, "name": w.name, "edges": w.n_edges, "genus": g, "planar": g == 0, **world_facts(w)}
    if as_json:
        _emit_json(doc)
    else:
        print_world_info(out, doc)


def _fail(message: str) -> None:
    err.print(f"topobench: error: {' '.join(message.split())}", markup=False, highlight=False)
    sys.exit(2)


def main() -> None:
    """Run the app; every user error ends as one line on stderr and exit status 2,
    an infrastructure failure (:class:`~topobench.errors.InfrastructureError`)
    as one line per kind and exit status 3.

    Typer's own usage errors (``--seed -1``, ``-n 0``, an unknown option) are
    caught here too, instead of its boxed multi-line message; ``topobench``
    alone (or a group alone) still prints the help."""
    try:  # recent typer vendors click as typer._click; older ones use click itself
        from typer._click import exceptions as cx
    except ImportError:
        from click import exceptions as cx  # type: ignore[no-redef]

    try:
        code = app(standalone_mode=False)
    except cx.NoArgsIsHelpError as exc:
        exc.show()
        sys.exit(2)
    except cx.UsageError as exc:
        where = exc.ctx.command_path + ": " if exc.ctx is not None else ""
        _fail(where + exc.format_message())
    except cx.ClickException as exc:
        _fail(exc.format_message())
    except typer.Abort:
        err.print("topobench: aborted", markup=False, highlight=False)
        sys.exit(130)
    except InfrastructureFailures as exc:  # nothing the input or an entry did: exit 3
        for line in exc.lines():
            err.print(f"topobench: error: {line}", markup=False, highlight=False)
        sys.exit(3)
    except InfrastructureError as exc:
        err.print(f"topobench: error: {exc.kind}: {' '.join(str(exc).split())}", markup=False, highlight=False)
        sys.exit(3)
    except TopobenchError as exc:
        _fail(str(exc))
    sys.exit(code if isinstance(code, int) else 0)
