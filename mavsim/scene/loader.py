"""Load and validate scene files: ``yaml.safe_load`` only, size-limited, one-line errors."""

from __future__ import annotations

import difflib
import json
import re
import reprlib
import types
from collections.abc import Mapping
from pathlib import Path
from typing import Annotated, Any, Union, get_args, get_origin

import yaml
from pydantic import BaseModel, ValidationError

from mavsim.scene.files import SceneError, resolve_scene_path
from mavsim.scene.schema import Scene

MAX_SCENE_BYTES = 1 << 20  # 1 MiB: a scene is a page of YAML, never a data dump


_REPR = reprlib.Repr()
_REPR.maxlevel, _REPR.maxdict, _REPR.maxlist, _REPR.maxtuple = 2, 4, 4, 4
_REPR.maxstring, _REPR.maxother = 60, 60
_FIELD_RE = re.compile(r"[A-Za-z_]\w*")


def _fmt_loc(loc: tuple[Any, ...]) -> str:
    return ".".join(str(x) for x in loc) if loc else "(top level)"


def _fmt_value(value: Any) -> str:
    """A short repr; bounded in time and size even for YAML alias bombs."""
    text = _REPR.repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def unwrap_annotation(annotation: Any) -> Any:
    """Strip ``Annotated`` and ``X | None`` down to ``X``."""
    while True:
        origin = get_origin(annotation)
        if origin is Annotated:
            annotation = get_args(annotation)[0]
        elif origin in (Union, types.UnionType):
            args = [a for a in get_args(annotation) if a is not type(None)]
            if len(args) != 1:
                return annotation
            annotation = args[0]
        else:
            return annotation


def _model_at(loc: tuple[Any, ...]) -> type[BaseModel] | None:
    """The scene section (model class) at a validation-error location, if there is one."""
    annotation: Any = Scene
    for part in loc:
        annotation = unwrap_annotation(annotation)
        origin = get_origin(annotation)
        if isinstance(annotation, type) and issubclass(annotation, BaseModel):
            field = annotation.model_fields.get(part) if isinstance(part, str) else None
            if field is None:
                return None
            annotation = field.annotation
        elif origin is list and isinstance(part, int):
            annotation = get_args(annotation)[0]
        elif origin is dict:
            annotation = get_args(annotation)[1]
        else:
            return None
    annotation = unwrap_annotation(annotation)
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return annotation
    return None


def _unknown_key(loc: tuple[Any, ...], key: Any) -> str:
    """Message for a key the schema does not know: nearest match and the allowed keys."""
    where = f"{_fmt_loc(loc)}: unknown key" if loc else "unknown top-level key"
    model = _model_at(loc)
    if model is None:
        return f"{where} {_fmt_value(key)} (`mavsim scene schema` lists the fields)"
    allowed = list(model.model_fields)
    close = difflib.get_close_matches(str(key), allowed, n=1)
    hint = f"; did you mean {close[0]!r}?" if close else ""
    return f"{where} {_fmt_value(key)}{hint} (allowed: {', '.join(allowed)})"


def _section_message(loc: tuple[Any, ...], msg: str) -> str:
    """Message of a section-level check; ``interval_m must ...`` becomes ``traffic.interval_m``."""
    if not loc:
        return msg
    head = _FIELD_RE.match(msg)
    model = _model_at(loc)
    if head and model is not None and head.group() in model.model_fields:
        return f"{_fmt_loc(loc)}.{msg}"
    return f"{_fmt_loc(loc)}: {msg}"


def _describe_error(error: Mapping[str, Any]) -> str:
    """One pydantic error as ``field.path: what is wrong (got value)``."""
    loc = tuple(x for x in error["loc"] if not (isinstance(x, str) and x.startswith("function-")))
    msg = str(error["msg"]).removeprefix("Value error, ")
    value = error.get("input")
    if error["type"] == "extra_forbidden" and loc:
        return _unknown_key(loc[:-1], loc[-1])
    if error["type"] == "missing":
        return f"{_fmt_loc(loc)}: required field is missing"
    if len(loc) >= 2 and loc[-1] == "[key]":
        return f"{_fmt_loc(loc[:-2])}: bad key {_fmt_value(loc[-2])}: {msg}"
    if error["type"] == "value_error" and isinstance(value, Mapping):
        # a model validator: its message already names the fields and their values
        return _section_message(loc, msg)
    return f"{_fmt_loc(loc)}: {msg} (got {_fmt_value(value)})"


def format_validation_error(
    source: str, err: ValidationError, overrides: Mapping[str, Any] | None = None
) -> str:
    """One line: file (or the ``--set KEY=VALUE`` the bad value came from), field path, bad
    value, what is allowed (and how many more errors)."""
    # a typo (unknown key) often causes the other errors (a missing field): report it first
    errors = sorted(err.errors(include_url=False), key=lambda e: e["type"] != "extra_forbidden")
    line = f"{_blame(source, errors[0], overrides or {})}: {_describe_error(errors[0])}"
    if len(errors) > 1:
        line += f" [and {len(errors) - 1} more error(s)]"
    return line


def _override_text(key: str, value: Any) -> str:
    """``--set key=value`` as the user wrote it (near enough: YAML's spelling of the value)."""
    if isinstance(value, str):
        shown = value
    else:
        try:
            shown = json.dumps(value)
        except (TypeError, ValueError):
            shown = _fmt_value(value)
    return f"--set {key}={shown if len(shown) <= 60 else shown[:57] + '...'}"


def _blame(source: str, error: Mapping[str, Any], overrides: Mapping[str, Any]) -> str:
    """Where a bad value came from: the ``--set`` whose path holds the error's field, else the
    file (naming the overrides inside the section a section-level check rejected)."""
    loc = [str(x) for x in error["loc"] if not str(x).startswith("function-")]
    inside = []
    for key, value in overrides.items():
        parts = str(key).split(".")
        if loc[: len(parts)] == parts:
            return f"{_override_text(str(key), value)} (scene {source})"
        if parts[: len(loc)] == loc:
            inside.append(_override_text(str(key), value))
    return f"{source} with {', '.join(inside)}" if inside else source


def _deep_merge(base: dict[str, Any], over: Mapping[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for k, v in over.items():
        if isinstance(v, Mapping) and isinstance(out.get(k), dict):
            out[k] = _deep_merge(out[k], v)
        else:
            out[k] = v
    return out


def parse_scene(
    data: Any, source: str = "<scene>", overrides: Mapping[str, Any] | None = None
) -> Scene:
    """Validate an already-parsed mapping (plus dotted or nested overrides) into a Scene."""
    if data is None:
        raise SceneError(f"{source}: the file is empty; a scene is a YAML mapping of sections")
    if not isinstance(data, dict):
        raise SceneError(
            f"{source}: the top level must be a mapping of sections (road, traffic, ...), "
            f"got {type(data).__name__}"
        )
    if overrides:
        nested: dict[str, Any] = {}
        for key, value in overrides.items():
            node = nested
            parts = str(key).split(".")
            for part in parts[:-1]:
                node = node.setdefault(part, {})
            node[parts[-1]] = value
        data = _deep_merge(data, nested)
    try:
        return Scene.model_validate(data)
    except ValidationError as exc:
        raise SceneError(format_validation_error(source, exc, overrides)) from None


_YAML_MERGE_TAG = "tag:yaml.org,2002:merge"


class _SceneYamlLoader(yaml.SafeLoader):
    """``yaml.SafeLoader`` that also rejects duplicate keys (the later one would silently win)."""

    def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict[Any, Any]:
        seen: set[Any] = set()
        for key_node, _ in node.value:
            if not isinstance(key_node, yaml.ScalarNode) or key_node.tag == _YAML_MERGE_TAG:
                continue
            key = self.construct_object(key_node)
            if key in seen:
                raise yaml.constructor.ConstructorError(
                    "while constructing a mapping",
                    node.start_mark,
                    f"found duplicate key {key!r}",
                    key_node.start_mark,
                )
            seen.add(key)
        return super().construct_mapping(node, deep=deep)


def _read_bytes(p: Path, source: str) -> bytes:
    """The file's bytes, refusing anything over ``MAX_SCENE_BYTES``."""
    too_big = f"scene files are limited to {MAX_SCENE_BYTES} bytes (1 MiB)"
    try:
        size = p.stat().st_size
        if size > MAX_SCENE_BYTES:
            raise SceneError(f"{source}: file is {size} bytes; {too_big}")
        with p.open("rb") as fh:
            raw = fh.read(MAX_SCENE_BYTES + 1)
    except OSError as exc:
        raise SceneError(f"{source}: cannot read file ({exc.strerror or exc})") from None
    if len(raw) > MAX_SCENE_BYTES:
        raise SceneError(f"{source}: file is over {MAX_SCENE_BYTES} bytes; {too_big}")
    return raw


def _decode(raw: bytes, source: str) -> str:
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise SceneError(
            f"{source}: not UTF-8 text (byte 0x{raw[exc.start]:02x} at offset {exc.start}); "
            "a scene is a YAML file saved as UTF-8"
        ) from None


def _yaml_message(exc: yaml.YAMLError) -> str:
    """``at line L, column C: problem (context)`` from a PyYAML error."""
    mark = getattr(exc, "problem_mark", None) or getattr(exc, "context_mark", None)
    where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
    problem = getattr(exc, "problem", None) or (str(exc).splitlines() or ["parse error"])[0]
    context = getattr(exc, "context", None)
    if context and context != "while constructing a mapping":
        problem = f"{problem} ({context})"
    if isinstance(exc, yaml.constructor.ConstructorError) and "for the tag" in problem:
        problem += "; scene files are plain YAML (no !!python or other tags)"
    return f"not valid YAML{where}: {problem}"


def _parse_yaml(text: str, source: str) -> Any:
    try:
        loader = _SceneYamlLoader(text)  # a SafeLoader subclass: plain YAML, no tags run code
        try:
            return loader.get_single_data()
        finally:
            loader.dispose()
    except yaml.YAMLError as exc:
        raise SceneError(f"{source}: {_yaml_message(exc)}") from None
    except RecursionError:
        raise SceneError(f"{source}: not valid YAML: nested too deeply for a scene") from None
    except ValueError as exc:  # e.g. an integer of more than 4300 digits
        raise SceneError(f"{source}: not accepted YAML: {str(exc).split(';')[0]}") from None


def load_scene(path: str | Path, overrides: Mapping[str, Any] | None = None) -> Scene:
    """Read a scene file (name or path), size-limited, with a safe YAML loader.

    Raises:
        SceneError: one line naming the file, the field path, the bad value and what is allowed.
    """
    p = resolve_scene_path(path)
    source = str(p)
    data = _parse_yaml(_decode(_read_bytes(p, source), source), source)
    return parse_scene(data, source, overrides)


def scene_to_yaml(scene: Scene) -> str:
    """The fully resolved scene (every default filled in) as YAML."""
    return yaml.safe_dump(scene.model_dump(mode="json"), sort_keys=False)
