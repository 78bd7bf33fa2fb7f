"""Parsing ``K=V`` command-line options through an entry's pydantic options model."""

from __future__ import annotations

import json
import math
from typing import Any

from pydantic import BaseModel, ValidationError

from .errors import OptionError, clip


def describe_options(model: type[BaseModel]) -> str:
    parts = []
    for name, field in model.model_fields.items():
        ann = getattr(field.annotation, "__name__", str(field.annotation))
        parts.append(f"{name} ({ann}, default {field.default!r})")
    return ", ".join(parts) if parts else "(none)"


def parse_kv(pairs: list[str] | None) -> dict[str, str]:
    out: dict[str, str] = {}
    for item in pairs or []:
        if "=" not in item:
            raise OptionError(f"option {item!r} is not of the form KEY=VALUE")
        k, v = item.split("=", 1)
        if k.strip() in out:
            raise OptionError(f"option {clip(k.strip())} is given twice")
        out[k.strip()] = v.strip()
    return out


def build_options(model: type[BaseModel], values: dict[str, Any], what: str, strict: bool = False) -> BaseModel:
    """Validate ``values`` against ``model``; one-line error listing the valid options.

    ``strict`` is for values read from a JSON file (a competition): they are
    validated as that JSON, in pydantic's strict mode, so ``"false"`` is not a
    boolean and ``"100"`` not a number (arrays still fill tuples).  Command-line
    ``K=V`` values are strings and are converted (lax).  Either way a float
    option must be finite: ``inf`` and ``nan`` parse as floats but mean nothing
    as a weight, probability or threshold."""
    unknown = sorted(set(values) - set(model.model_fields))
    if unknown:
        raise OptionError(f"unknown option {clip(unknown[0])} for {what}; valid options: {describe_options(model)}")
    try:
        opts = model.model_validate_json(json.dumps(values), strict=True) if strict else model(**values)
    except ValidationError as exc:
        err = exc.errors()[0]
        key = ".".join(str(x) for x in err["loc"])
        raise OptionError(
            f"bad value {clip(err.get('input'))} for option {key!r} of {what}: {err['msg']}; "
            f"valid options: {describe_options(model)}"
        ) from None
    for key, value in opts:
        if isinstance(value, float) and not math.isfinite(value):  # "inf" and "nan" parse as floats
            raise OptionError(f"bad value {value!r} for option {key!r} of {what}: must be a finite number")
    return opts
