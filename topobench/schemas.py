"""JSON Schemas of the file formats, generated from the pydantic models that read them.

``topobench schema NAME`` prints one; ``topobench schema --write docs/schemas``
regenerates the committed copies (a test keeps them equal to these), so a
change to a model and its documented schema travel together.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from pydantic import BaseModel

from .errors import OptionError


def _models() -> dict[str, tuple[type[BaseModel], str]]:
    from .competitions import Competition
    from .harness.records import ResultLine
    from .protocols import ObservationLog
    from .worlds.world import WorldSpec

    return {
        "world": (WorldSpec, "A topobench world file (JSON)."),
        "log": (ObservationLog, "An observation log: what a robot sensed and did (topobench infer)."),
        "competition": (Competition, "A competition file (topobench compete FILE.json)."),
        "result": (ResultLine, "One line of a results file (results/*.jsonl), as compete and reproduce append it."),
    }


NAMES = ("world", "log", "competition", "result")


def schema(name: str) -> dict[str, Any]:
    """The JSON Schema (draft 2020-12) of the format ``name`` (one of :data:`NAMES`)."""
    models = _models()
    if name not in models:
        raise OptionError(f"unknown schema {name!r}; choose from {', '.join(NAMES)}")
    model, title = models[name]
    return {"$schema": "https://json-schema.org/draft/2020-12/schema", "$comment": title,
            **model.model_json_schema()}


def schema_text(name: str) -> str:
    return json.dumps(schema(name), indent=1, sort_keys=True) + "\n"


def file_name(name: str) -> str:
    return f"{name}.schema.json"


def write_schemas(folder: Path) -> list[Path]:
    """Write every schema into ``folder`` as ``NAME.schema.json``; returns the paths."""
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for name in NAMES:
        p = folder / file_name(name)
        p.write_text(schema_text(name))
        paths.append(p)
    return paths
