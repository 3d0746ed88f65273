"""The ``mavsim`` command line: ``mavsim scene validate|show|list|schema`` (more to come).

Errors a user can fix (a bad scene file, a bad value) are one line on stderr with exit code 2;
anything else is a one-line internal error with exit code 1 (``MAVSIM_DEBUG=1`` shows the
traceback). Typer's own usage errors keep exit code 2.

Command modules must not import this module: they define their own ``typer.Typer`` or command
function and are registered below (see "Further commands"), so ``python -m mavsim.cli`` and the
``mavsim`` script see the same commands.
"""

from __future__ import annotations

import os
import sys
import textwrap
import types
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Literal, Union, get_args, get_origin

import typer
from pydantic import BaseModel
from pydantic.fields import FieldInfo
from pydantic_core import PydanticUndefined, to_jsonable_python
from rich.console import Console
from rich.syntax import Syntax
from rich.table import Table
from rich.text import Text

from mavsim import __version__
from mavsim.bench import bench_app
from mavsim.errors import UserError
from mavsim.render_cli import gallery_command, render_command
from mavsim.runner import run_command
from mavsim.scene import (
    DEFAULT_SCENE,
    Scene,
    SceneError,
    load_scene,
    resolve_scene_path,
    scene_to_yaml,
)
from mavsim.scene.loader import REPO_SCENES_DIR, unwrap_annotation

EXIT_USER_ERROR = 2
EXIT_INTERNAL_ERROR = 1
DEBUG_ENV = "MAVSIM_DEBUG"

app = typer.Typer(
    name="mavsim",
    help="Cooperative perception between connected vehicles in fog.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
scene_app = typer.Typer(help="Validate, inspect and list scene files.", no_args_is_help=True)
app.add_typer(scene_app, name="scene")


# ---------------------------------------------------------------------------------------------
# Output helpers
# ---------------------------------------------------------------------------------------------


def _stdout() -> Console:
    return Console(highlight=False, soft_wrap=True)


def _stderr() -> Console:
    return Console(stderr=True, highlight=False, soft_wrap=True)


def _one_line(text: str) -> str:
    """``text`` with line breaks folded, so that an error is always exactly one line."""
    return " ".join(text.split("\n")).replace("\r", " ")


def print_error(message: str) -> None:
    """Print one error line on stderr (red on a terminal, never wrapped, no markup)."""
    _stderr().print(Text(_one_line(message), style="red"))


def _print_ok(path: str) -> None:
    _stdout().print(Text.assemble(("ok", "green"), "  ", _one_line(path)))


def _print_yaml(text: str) -> None:
    """YAML to stdout: highlighted on a terminal, byte-exact when piped."""
    if sys.stdout.isatty():
        _stdout().print(Syntax(text, "yaml", background_color="default"))
    else:
        sys.stdout.write(text)


# ---------------------------------------------------------------------------------------------
# Root options
# ---------------------------------------------------------------------------------------------


def _version_callback(value: bool) -> None:
    if value:
        typer.echo(f"mavsim {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: Annotated[
        bool,
        typer.Option(
            "--version", callback=_version_callback, is_eager=True, help="Show the version."
        ),
    ] = False,
) -> None:
    """Cooperative perception between connected vehicles in fog, under imperfect C-V2X."""


# ---------------------------------------------------------------------------------------------
# mavsim scene ...
# ---------------------------------------------------------------------------------------------


@scene_app.command("validate")
def scene_validate(
    files: Annotated[
        list[str],
        typer.Argument(metavar="FILE...", help="Scene files (paths, or names from scenes/)."),
    ],
) -> None:
    """Validate scene files: ``ok  PATH`` per good file, one error line per bad one."""
    bad = 0
    for name in files:
        try:
            path = resolve_scene_path(name)
            load_scene(path)
        except SceneError as exc:
            print_error(str(exc))
            bad += 1
        else:
            _print_ok(str(path))
    if bad:
        raise typer.Exit(EXIT_USER_ERROR)


@scene_app.command("show")
def scene_show(
    file: Annotated[
        str, typer.Argument(metavar="FILE", help="Scene file (path, or name from scenes/).")
    ],
) -> None:
    """Print the fully resolved scene (every default filled in) as YAML."""
    path = resolve_scene_path(file)
    scene = load_scene(path)
    _print_yaml(f"# {_one_line(str(path))}, fully resolved\n{scene_to_yaml(scene)}")


@scene_app.command("list")
def scene_list() -> None:
    """List the shipped scenes in scenes/ with their descriptions."""
    paths = sorted(REPO_SCENES_DIR.glob("*.yaml"))
    if not paths:
        raise SceneError(f"{REPO_SCENES_DIR}: no shipped scenes found")
    table = Table("name", "description", title=f"Scenes in {REPO_SCENES_DIR}")
    for path in paths:
        name = path.stem + (" (default)" if path.stem == DEFAULT_SCENE else "")
        table.add_row(Text(name, style="bold"), _scene_summary(path))
    _stdout().print(table)


def _scene_summary(path: Path) -> Text:
    """A scene's description, or its error in red: a broken file must not break the list."""
    try:
        return Text(load_scene(path).description.strip())
    except SceneError as exc:
        return Text(f"invalid: {exc}", style="red")


@scene_app.command("schema")
def scene_schema() -> None:
    """Print every scene field with its type, allowed range, default and description."""
    console = _stdout()
    width = max(40, console.width - 4)
    for section, doc, rows in _schema_sections(Scene):
        console.print(Text.assemble((section, "bold underline"), f"  {doc}"))
        for row in rows:
            console.print(_schema_line(row))
            for line in textwrap.wrap(row.description, width):
                console.print(Text(f"    {line}"))
        console.print()


def _schema_line(row: FieldRow) -> Text:
    """``path: type (allowed) = default`` as one line."""
    line = Text.assemble("  ", (row.path, "bold cyan"), ": ", (row.type, "magenta"))
    if row.allowed:
        line.append(f" ({row.allowed})")
    line.append(" = ")
    line.append(row.default, style="green")
    return line


# ---------------------------------------------------------------------------------------------
# Schema introspection (for ``scene schema``)
# ---------------------------------------------------------------------------------------------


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


def _schema_sections(
    model: type[BaseModel], prefix: str = ""
) -> Iterator[tuple[str, str, list[FieldRow]]]:
    """``(section path, section doc, rows)`` for ``model`` and every sub-section, depth first."""
    doc = " ".join((model.__doc__ or "").split())
    yield (prefix.rstrip(".") or "(top level)", doc, list(_field_rows(model, prefix)))
    for name, field in model.model_fields.items():
        inner = unwrap_annotation(field.annotation)
        if _is_section(inner):
            yield from _schema_sections(inner, f"{prefix}{name}.")


def schema_rows() -> list[FieldRow]:
    """Every leaf field of the scene schema, in schema order."""
    return [row for _, _, rows in _schema_sections(Scene) for row in rows]


# ---------------------------------------------------------------------------------------------
# Further commands, defined in their own modules (which must not import mavsim.cli).
# ---------------------------------------------------------------------------------------------

app.add_typer(bench_app, name="bench")
app.command("render")(render_command)
app.command("gallery")(gallery_command)
app.command("run")(run_command)


# ---------------------------------------------------------------------------------------------
# Entry point
# ---------------------------------------------------------------------------------------------


def _debug() -> bool:
    return os.environ.get(DEBUG_ENV, "").strip().lower() not in ("", "0", "false", "no")


def _fail(message: str, code: int) -> None:
    print_error(message)
    sys.exit(code)


def main(argv: Sequence[str] | None = None) -> None:
    """Run the CLI (``argv`` defaults to ``sys.argv[1:]``); always ends in ``SystemExit``."""
    try:
        app(args=None if argv is None else list(argv), prog_name="mavsim")
    except SceneError as exc:
        _fail(str(exc), EXIT_USER_ERROR)
    except UserError as exc:
        if _debug():
            raise
        _fail(f"mavsim: error: {exc}", EXIT_USER_ERROR)
    except Exception as exc:
        if _debug():
            raise
        _fail(
            f"mavsim: internal error: {type(exc).__name__}: {exc} "
            f"(re-run with {DEBUG_ENV}=1 to see the traceback)",
            EXIT_INTERNAL_ERROR,
        )


if __name__ == "__main__":
    main()
