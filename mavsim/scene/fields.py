"""Introspection of the scene schema: every leaf field with type, allowed range, default, doc.

Used by ``mavsim scene schema``; the schema itself lives in ``mavsim.scene.schema``.
"""

from __future__ import annotations

import types
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Annotated, Any, Literal, Union, get_args, get_origin

from pydantic import BaseModel
from pydantic.fields import FieldInfo
from pydantic_core import PydanticUndefined, to_jsonable_python

from mavsim.scene.loader import unwrap_annotation
from mavsim.scene.schema import Scene


@dataclass(frozen=True)
class FieldRow:
    """One leaf field of the scene schema, as printed by ``mavsim scene schema``."""

    path: str
    type: str
    default: str
    allowed: str
    description: str


_BOUNDS = (("gt", ">"), ("ge", ">="), ("lt", "<"), ("le", "<="))
_LENGTHS = (("min_length", "length >="), ("max_length", "length <="))


def _is_section(annotation: Any) -> bool:
    return isinstance(annotation, type) and issubclass(annotation, BaseModel)


def type_name(annotation: Any) -> str:
    """A short human name for a field annotation: ``float | null``, ``'a' | 'b'``, ..."""
    origin, args = get_origin(annotation), get_args(annotation)
    if annotation is type(None):
        return "null"
    if origin is Annotated:
        return type_name(args[0])
    if origin is Literal:
        return " | ".join(repr(a) for a in args)
    if origin in (Union, types.UnionType):
        return " | ".join(type_name(a) for a in args)
    if origin is tuple:
        return "[" + ", ".join(type_name(a) for a in args) + "]"
    if origin is list:
        return f"list of {type_name(args[0])}"
    if origin is dict:
        return f"mapping {type_name(args[0])} -> {type_name(args[1])}"
    return getattr(annotation, "__name__", str(annotation))


def _constraints(items: Sequence[Any]) -> dict[str, Any]:
    """Bounds (``gt``, ``le``, ``max_length``, ...) from pydantic field metadata, nested too."""
    found: dict[str, Any] = {}
    for item in items:
        if isinstance(item, FieldInfo):
            found.update(_constraints(item.metadata))
            continue
        for attr, _ in (*_BOUNDS, *_LENGTHS):
            value = getattr(item, attr, None)
            if value is not None:
                found[attr] = value
    return found


def _nested_metadata(annotation: Any) -> list[Any]:
    origin, args = get_origin(annotation), get_args(annotation)
    if origin is Annotated:
        return [*args[1:], *_nested_metadata(args[0])]
    if origin in (Union, types.UnionType):
        return [m for a in args for m in _nested_metadata(a)]
    return []


def _allowed(field: FieldInfo) -> str:
    found = _constraints([*field.metadata, *_nested_metadata(field.annotation)])
    return ", ".join(f"{sign} {found[a]}" for a, sign in (*_BOUNDS, *_LENGTHS) if a in found)


def _default(field: FieldInfo) -> str:
    if field.default is not PydanticUndefined:
        value = field.default
    elif field.default_factory is not None:
        value = field.default_factory()  # type: ignore[call-arg]
    else:
        return "required"
    value = to_jsonable_python(value)
    if value is None:
        return "null"
    if isinstance(value, dict):
        return ", ".join(str(k) for k in value) or "{}"
    if isinstance(value, list):
        return "[" + ", ".join(str(v) for v in value) + "]"
    return str(value) if value != "" else '""'


def _field_rows(model: type[BaseModel], prefix: str) -> Iterator[FieldRow]:
    """Leaf rows of ``model``; sections inside lists and mappings are expanded in place."""
    for name, field in model.model_fields.items():
        path = f"{prefix}{name}"
        inner = unwrap_annotation(field.annotation)
        origin = get_origin(inner)
        if _is_section(inner):
            continue  # a sub-section: printed as its own table
        yield FieldRow(
            path,
            type_name(field.annotation),
            _default(field),
            _allowed(field),
            field.description or "",
        )
        if origin is list and _is_section(get_args(inner)[0]):
            yield from _field_rows(get_args(inner)[0], f"{path}[].")
        elif origin is dict and _is_section(get_args(inner)[1]):
            yield from _field_rows(get_args(inner)[1], f"{path}.<key>.")


def schema_sections(
    model: type[BaseModel] = Scene, prefix: str = ""
) -> Iterator[tuple[str, str, list[FieldRow]]]:
    """``(section path, section doc, rows)`` for ``model`` and every sub-section, depth first."""
    doc = " ".join((model.__doc__ or "").split())
    yield (prefix.rstrip(".") or "(top level)", doc, list(_field_rows(model, prefix)))
    for name, field in model.model_fields.items():
        inner = unwrap_annotation(field.annotation)
        if _is_section(inner):
            yield from schema_sections(inner, f"{prefix}{name}.")


def schema_rows() -> list[FieldRow]:
    """Every leaf field of the scene schema, in schema order."""
    return [row for _, _, rows in schema_sections(Scene) for row in rows]
