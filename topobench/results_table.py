"""A results file as a flat, typed table, and its export to CSV and Parquet.

A results line nests its trial's ``result`` (and ``features``, and a
reproduce line's ``spec``); data-frame libraries want flat columns with one
type each.  The columns are derived from the record models' JSON Schemas
(:mod:`topobench.harness.records`), so they are **the same for every record
of a kind**, whichever fields a line happens to carry:

* the result's fields are columns under their own names (``status``,
  ``solved``, ``steps``, ...; no identity field has one of those names);
* a nested model is flattened with ``_`` (``features_sigma``, ``spec_world``);
* a free-form mapping (``strategy_options``, ``manager_options``, ``code``,
  ``labels``, ``measures``) is one string column holding its canonical JSON,
  since its keys differ from entry to entry;
* a field a line lacks (an older release's) is null, typed: booleans are
  nullable booleans, integers nullable 64-bit integers (``seed`` unsigned: it
  reaches 2^64 - 1), numbers 64-bit floats, text strings.

A file holds competition lines or reproduce lines, not both (each kind has its
own columns).  Fields newer than this release are left out.
"""

from __future__ import annotations

import csv
import json
from functools import lru_cache
from pathlib import Path
from typing import Any

from pydantic import BaseModel

from .errors import OptionError

#: a column's type: bool, int, uint, float, str, or json (text holding canonical JSON)
Column = tuple[str, str]
BACKENDS = ("auto", "pandas", "polars", "records")
FORMATS = ("csv", "parquet")


def _kind(prop: dict[str, Any], defs: dict[str, Any]) -> tuple[str, dict[str, Any] | None]:
    """(column type, the nested model's schema when the property is one)."""
    options = [o for o in prop.get("anyOf", [prop]) if o.get("type") != "null"]
    if len(options) != 1:
        return "json", None
    o = options[0]
    if "$ref" in o:
        return "model", defs[o["$ref"].rsplit("/", 1)[1]]
    t = o.get("type")
    if t == "boolean":
        return "bool", None
    if t == "integer":
        return "int", None
    if t == "number":
        return "float", None
    if t == "string":
        return "str", None
    return "json", None


def _columns_of(schema: dict[str, Any], defs: dict[str, Any], prefix: str = "",
                skip: frozenset[str] = frozenset()) -> list[tuple[tuple[str, ...], str, str]]:
    """(path in the record, column name, type) of every leaf of ``schema``."""
    out = []
    for name, prop in schema.get("properties", {}).items():
        if name in skip:
            continue
        kind, sub = _kind(prop, defs)
        if kind == "model":
            out += [((name, *path), col, t) for path, col, t in _columns_of(sub, defs, f"{prefix}{name}_")]
        else:
            out.append(((name,), f"{prefix}{name}", "uint" if name == "seed" else kind))
    return out


@lru_cache(maxsize=None)
def layout(kind: str) -> tuple[tuple[tuple[str, ...], str, str], ...]:
    """The columns of a ``competition`` or ``reproduce`` results file, in order:
    identity first, then the result's fields."""
    from .harness.records import CompetitionRecord, RecordedResult, ReproduceRecord

    model: type[BaseModel] = CompetitionRecord if kind == "competition" else ReproduceRecord
    ident = model.model_json_schema()
    res = RecordedResult.model_json_schema()
    cols = _columns_of(ident, ident.get("$defs", {}), skip=frozenset({"result"}))
    cols += [(("result", *path), col, t) for path, col, t in _columns_of(res, res.get("$defs", {}))]
    names = [c for _, c, _ in cols]
    if len(set(names)) != len(names):  # a field added to a model must not shadow another's column
        raise RuntimeError(f"two fields of a {kind} record flatten to one column name")
    return tuple(cols)


def columns(kind: str = "competition") -> list[Column]:
    """``(name, type)`` of every column of a results file of ``kind``."""
    return [(c, t) for _, c, t in layout(kind)]


def _get(rec: Any, path: tuple[str, ...]) -> Any:
    for part in path:
        if not isinstance(rec, dict):
            return None
        rec = rec.get(part)
    return rec


def _cell(value: Any, kind: str) -> Any:
    if value is None:
        return None
    if kind == "json":
        return json.dumps(value, sort_keys=True, separators=(",", ":"))
    if kind == "float":
        return float(value)
    return value


def flat_rows(records: list[dict[str, Any]]) -> tuple[str, list[dict[str, Any]]]:
    """(kind, one flat dict per record with every column of the kind)."""
    kinds = {"reproduce" if "experiment" in r else "competition" for r in records}
    if len(kinds) > 1:
        raise OptionError("the results file mixes competition and reproduce records; they have different columns")
    kind = kinds.pop() if kinds else "competition"
    cols = layout(kind)
    return kind, [{col: _cell(_get(r, path), t) for path, col, t in cols} for r in records]


def read_records(path: Path) -> list[dict[str, Any]]:
    """The records of a results file, read as ``leaderboard`` reads them (bounded;
    a torn last line ignored; never written to)."""
    from .harness.store import ResultsStore

    if not path.is_file():
        raise OptionError(f"results file {path}: no such file")
    with ResultsStore(path) as store:
        return list(store.values())


_PANDAS = {"bool": "boolean", "int": "Int64", "uint": "UInt64", "float": "Float64", "str": "string", "json": "string"}


def to_pandas(kind: str, rows: list[dict[str, Any]]) -> Any:
    import pandas as pd

    cols = columns(kind)
    return pd.DataFrame({c: pd.array([r[c] for r in rows], dtype=_PANDAS[t]) for c, t in cols})


def to_polars(kind: str, rows: list[dict[str, Any]]) -> Any:
    import polars as pl

    types = {"bool": pl.Boolean, "int": pl.Int64, "uint": pl.UInt64, "float": pl.Float64, "str": pl.String,
             "json": pl.String}
    return pl.DataFrame(rows, schema={c: types[t] for c, t in columns(kind)}, orient="row")


def to_arrow(kind: str, rows: list[dict[str, Any]]) -> Any:
    import pyarrow as pa

    types = {"bool": pa.bool_(), "int": pa.int64(), "uint": pa.uint64(), "float": pa.float64(), "str": pa.string(),
             "json": pa.string()}
    schema = pa.schema([(c, types[t]) for c, t in columns(kind)])
    return pa.Table.from_pylist(rows, schema=schema)


def _need(module: str, what: str) -> None:
    import importlib.util

    if importlib.util.find_spec(module) is None:
        raise OptionError(f"{what} needs {module}, which is not installed: pip install 'topobench[data]'")


def load_table(path: Path, backend: str = "auto") -> Any:
    """The flat table of a results file with ``backend`` (see :func:`topobench.load_results`)."""
    if backend not in BACKENDS:
        raise OptionError(f"backend {backend!r}: use one of {', '.join(BACKENDS)}")
    kind, rows = flat_rows(read_records(path))
    if backend == "auto":
        import importlib.util

        backend = "pandas" if importlib.util.find_spec("pandas") is not None else "records"
    if backend == "records":
        return rows
    _need(backend, f"backend {backend!r}")
    return to_pandas(kind, rows) if backend == "pandas" else to_polars(kind, rows)


def _csv_text(value: Any) -> Any:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    return value


def check_format(fmt: str) -> None:
    """An :class:`OptionError` unless ``fmt`` is an export format."""
    if fmt not in FORMATS:
        raise OptionError(f"--format {fmt!r}: use one of {', '.join(FORMATS)}")


def export(path: Path, out: Path, fmt: str) -> int:
    """Write the flat table of ``path`` to ``out`` as ``csv`` or ``parquet``; the row count.

    CSV: a header of the column names; null is an empty field (an empty text
    too: no field holds one), booleans are
    ``true``/``false``, JSON columns their JSON text.  Parquet: the typed schema
    of :func:`columns` (needs pyarrow).  The file is written whole, then renamed
    into place, so a failed export never leaves half a table."""
    check_format(fmt)
    if fmt == "parquet":
        _need("pyarrow", "--format parquet")
    kind, rows = flat_rows(read_records(path))
    tmp = out.with_name(f".{out.name}.partial")
    try:
        if fmt == "csv":
            names = [c for c, _ in columns(kind)]
            with tmp.open("w", newline="", encoding="utf-8") as fh:
                w = csv.writer(fh)
                w.writerow(names)
                w.writerows([_csv_text(r[c]) for c in names] for r in rows)
        else:
            import pyarrow.parquet as pq

            pq.write_table(to_arrow(kind, rows), tmp)
        tmp.replace(out)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise OptionError(f"cannot write {out}: {exc.strerror or exc}") from None
    return len(rows)


def read_csv(path: Path, kind: str = "competition") -> list[dict[str, Any]]:
    """The rows of an exported CSV, typed back by the column layout (the inverse of
    :func:`export`'s CSV, for checking a round trip without pandas)."""
    parse = {"bool": lambda s: s == "true", "int": int, "uint": int, "float": float, "str": str, "json": str}
    cols = columns(kind)
    with path.open(newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    return [{c: (None if r[c] == "" else parse[t](r[c])) for c, t in cols} for r in rows]
