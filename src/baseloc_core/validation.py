"""Readable pydantic validation errors: one paragraph naming file, field, value, expectation."""

from __future__ import annotations

import json
import typing
from typing import Any

import pydantic
from pydantic import BaseModel
from pydantic.fields import FieldInfo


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


def _tuple_length(annotation: Any) -> int | None:
    """The length of the first fixed-length tuple type inside an annotation."""
    if typing.get_origin(annotation) is tuple:
        args = typing.get_args(annotation)
        if args and args[-1] is not Ellipsis:
            return len(args)
    for arg in typing.get_args(annotation):
        n = _tuple_length(arg)
        if n is not None:
            return n
    return None


def _resolve(
    model: type[BaseModel] | None, loc: tuple[int | str, ...]
) -> tuple[tuple[int | str, ...], FieldInfo | None]:
    """The location as the user wrote it (without the tags pydantic adds for discriminated
    union members) and the field it ends in (the last named field on the way)."""
    if model is None:
        return loc, None
    current: list[type[BaseModel]] = [model]
    shown: list[int | str] = []
    field: FieldInfo | None = None
    for part in loc:
        if isinstance(part, int):
            shown.append(part)
            continue
        found = [m.model_fields[part] for m in current if part in m.model_fields]
        if found:
            field = found[0]
            shown.append(part)
            current = _step(current, part)
            continue
        tagged = _step(current, part)
        if tagged is not current:
            current = tagged  # a union tag: not a key of the file
            continue
        shown.append(part)
    return tuple(shown), field


def _about(field: FieldInfo | None) -> str:
    """`` (this field: <description>)`` when the field has a description."""
    if field is None or not field.description:
        return ""
    return f" [this field: {field.description.rstrip('.')}]"


def _given(value: Any) -> str:
    text = json.dumps(value, default=str)
    return text if len(text) <= 80 else text[:77] + "..."


def describe(
    err: pydantic.ValidationError,
    prefix: tuple[int | str, ...] = (),
    model: type[BaseModel] | None = None,
) -> str:
    """The errors of ``err`` as sentences, with ``prefix`` before every location."""
    lines: list[str] = []
    for e in err.errors():
        loc, field = _resolve(model, tuple(e["loc"]))
        if e["type"] == "missing" and loc and isinstance(loc[-1], int):
            # a fixed-length tuple given too few items: report the tuple, not its slot
            n = _tuple_length(field.annotation) if field is not None else None
            expected = f"{n} numbers" if n is not None else "more items"
            line = (
                f"{dotted(prefix + loc[:-1])}: expected {expected}{_about(field)}, "
                f"given {_given(e.get('input'))}."
            )
            if line not in lines:
                lines.append(line)
            continue
        path = dotted(prefix + loc) or "(top level)"
        if e["type"] == "extra_forbidden":
            allowed = allowed_fields(model, tuple(e["loc"])) if model is not None else []
            hint = f"; allowed fields here: {', '.join(allowed)}" if allowed else ""
            lines.append(f"{path}: unknown field{hint}.")
            continue
        if e["type"] == "missing":
            lines.append(f"{path}: this field is required{_about(field)}.")
            continue
        msg = e["msg"].removeprefix("Value error, ")
        lines.append(f"{path}: {msg}, given {_given(e.get('input'))}{_about(field)}.")
    return " ".join(lines)
