"""Parsing ``K=V`` command-line options through an entry's pydantic options model."""

from __future__ import annotations

from typing import Any

from pydantic import BaseModel, ValidationError

from .errors import OptionError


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
        out[k.strip()] = v.strip()
    return out


def build_options(model: type[BaseModel], values: dict[str, Any], what: str) -> BaseModel:
    """Validate ``values`` against ``model``; one-line error listing the valid options."""
    unknown = sorted(set(values) - set(model.model_fields))
    if unknown:
        raise OptionError(f"unknown option {unknown[0]!r} for {what}; valid options: {describe_options(model)}")
    try:
        return model(**values)
    except ValidationError as exc:
        err = exc.errors()[0]
        key = ".".join(str(x) for x in err["loc"])
        raise OptionError(
            f"bad value {err.get('input')!r} for option {key!r} of {what}: {err['msg']}; "
            f"valid options: {describe_options(model)}"
        ) from None
