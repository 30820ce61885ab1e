"""Readable pydantic validation errors: one paragraph naming file, field, value, expectation."""

from __future__ import annotations

import json
import typing
from typing import Any

import pydantic
from pydantic import BaseModel


def dotted(loc: tuple[int | str, ...]) -> str:
    """``("a", 0, "b")`` -> ``"a[0].b"``."""
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += ("." if out else "") + str(part)
    return out


def _models_in(annotation: Any) -> list[type[BaseModel]]:
    """Every BaseModel class inside an annotation (``X``, ``X | None``, ``list[X]``, ...)."""
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return [annotation]
    found: list[type[BaseModel]] = []
    for arg in typing.get_args(annotation):
        found += _models_in(arg)
    return found


def _step(current: list[type[BaseModel]], part: str) -> list[type[BaseModel]]:
    """Models reached from ``current`` by the location part ``part``: a field name, or the
    tag of a discriminated union member (pydantic puts the tag in the location)."""
    nxt: list[type[BaseModel]] = []
    for model in current:
        field = model.model_fields.get(part)
        if field is not None:
            nxt += _models_in(field.annotation)
    if nxt:
        return nxt
    for model in current:
        kind = model.model_fields.get("kind")
        if kind is not None and kind.default == part:
            return [model]
    return current


def allowed_fields(model: type[BaseModel], loc: tuple[int | str, ...]) -> list[str]:
    """Field names of the model at ``loc`` (the location of an unknown key's parent)."""
    current: list[type[BaseModel]] = [model]
    for part in loc[:-1]:
        if isinstance(part, str):
            current = _step(current, part)
    return list(current[0].model_fields) if len(current) == 1 else []


def describe(
    err: pydantic.ValidationError,
    prefix: tuple[int | str, ...] = (),
    model: type[BaseModel] | None = None,
) -> str:
    """The errors of ``err`` as sentences, with ``prefix`` before every location."""
    lines = []
    for e in err.errors():
        loc = prefix + tuple(e["loc"])
        path = dotted(loc) or "(top level)"
        if e["type"] == "extra_forbidden":
            allowed = allowed_fields(model, tuple(e["loc"])) if model is not None else []
            hint = f"; allowed fields here: {', '.join(allowed)}" if allowed else ""
            lines.append(f"{path}: unknown field{hint}.")
            continue
        if e["type"] == "missing":
            lines.append(f"{path}: this field is required.")
            continue
        given = e.get("input")
        given_txt = json.dumps(given, default=str)
        if len(given_txt) > 80:
            given_txt = given_txt[:77] + "..."
        msg = e["msg"].removeprefix("Value error, ")
        lines.append(f"{path}: {msg} (given: {given_txt}).")
    return " ".join(lines)
