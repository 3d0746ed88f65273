"""The ``mavsim`` command line: ``mavsim scene validate|show|list|schema`` (more to come).

Errors a user can fix (a bad scene file, a bad option or value) are one line on stderr starting
``mavsim: error:`` with exit code 2; anything else is a one-line ``mavsim: internal error:`` with
exit code 1 (``MAVSIM_DEBUG=1`` shows the traceback).

Command modules must not import this module: they define their own ``typer.Typer`` or command
function and are registered below (see "Further commands"), so ``python -m mavsim.app.cli`` and the
``mavsim`` script see the same commands.
"""

from __future__ import annotations

import os
import sys
import textwrap
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer
from rich.console import Console
from rich.table import Table
from rich.text import Text

from mavsim import __version__
from mavsim.app.bench.allocation import bench_allocation_command
from mavsim.app.bench.cli import bench_cli_command
from mavsim.app.bench.episode import bench_episode_command
from mavsim.app.bench.render import bench_app
from mavsim.app.bench.selection import bench_selection_command
from mavsim.app.bench.sweep import bench_sweep_command
from mavsim.app.bench.testing import bench_testing_command
from mavsim.app.bench.transport import bench_transport_command
from mavsim.app.commands.allocate import allocate_command
from mavsim.app.commands.channel import channel_command
from mavsim.app.commands.detector import (
    bench_detector_command,
    eval_detector_command,
    train_detector_command,
)
from mavsim.app.commands.inspect import inspect_command
from mavsim.app.commands.render import gallery_command, render_command
from mavsim.app.commands.select import select_command
from mavsim.app.distributed.bench import bench_distributed_command
from mavsim.app.distributed.cli import agent_command
from mavsim.app.reproduce import reproduce_command
from mavsim.app.runner import run_command
from mavsim.app.sweep.command import sweep_command
from mavsim.errors import RunFailed, UserError
from mavsim.scene.files import SceneError, resolve_scene_path, shipped_scenes, shipped_scenes_dir
from mavsim.scene.names import DEFAULT_SCENE

if TYPE_CHECKING:
    from mavsim.scene.fields import FieldRow

EXIT_USER_ERROR = 2
ERROR_PREFIX = "mavsim: error: "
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
        from rich.syntax import Syntax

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
    from mavsim.scene import load_scene

    bad = 0
    for name in files:
        try:
            path = resolve_scene_path(name)
            load_scene(path)
        except SceneError as exc:
            print_error(f"{ERROR_PREFIX}{exc}")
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
    from mavsim.scene import load_scene, scene_to_yaml

    path = resolve_scene_path(file)
    scene = load_scene(path)
    _print_yaml(f"# {_one_line(str(path))}, fully resolved\n{scene_to_yaml(scene)}")


@scene_app.command("list")
def scene_list() -> None:
    """List the shipped scenes with their descriptions."""
    paths = shipped_scenes()
    where = shipped_scenes_dir()
    if not paths:
        raise SceneError(f"{where}: no shipped scenes found")
    table = Table("name", "description", title=f"Scenes in {where}")
    for path in paths:
        name = path.stem + (" (default)" if path.stem == DEFAULT_SCENE else "")
        table.add_row(Text(name, style="bold"), _scene_summary(path))
    _stdout().print(table)


def _scene_summary(path: Path) -> Text:
    """A scene's description, or its error in red: a broken file must not break the list."""
    from mavsim.scene import load_scene

    try:
        return Text(load_scene(path).description.strip())
    except SceneError as exc:
        return Text(f"invalid: {exc}", style="red")


@scene_app.command("schema")
def scene_schema() -> None:
    """Print every scene field with its type, allowed range, default and description."""
    from mavsim.scene.fields import schema_sections

    console = _stdout()
    width = max(40, console.width - 4)
    for section, doc, rows in schema_sections():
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
# Further commands, defined in their own modules (which must not import mavsim.app.cli).
# ---------------------------------------------------------------------------------------------

app.add_typer(bench_app, name="bench")
app.command("render")(render_command)
app.command("gallery")(gallery_command)
app.command("run")(run_command)
app.command("train-detector")(train_detector_command)
app.command("eval-detector")(eval_detector_command)
bench_app.command("detector")(bench_detector_command)
app.command("select")(select_command)
app.command("channel")(channel_command)
bench_app.command("transport")(bench_transport_command)
app.command("allocate")(allocate_command)
bench_app.command("allocation")(bench_allocation_command)
app.command("inspect")(inspect_command)
bench_app.command("episode")(bench_episode_command)
app.command("agent")(agent_command)
bench_app.command("distributed")(bench_distributed_command)
app.command("reproduce")(reproduce_command)
bench_app.command("selection")(bench_selection_command)
app.command("sweep")(sweep_command)
bench_app.command("cli")(bench_cli_command)
bench_app.command("sweep")(bench_sweep_command)
bench_app.command("testing")(bench_testing_command)


# ---------------------------------------------------------------------------------------------
# Entry point
# ---------------------------------------------------------------------------------------------


def _debug() -> bool:
    return os.environ.get(DEBUG_ENV, "").strip().lower() not in ("", "0", "false", "no")


def _fail(message: str, code: int) -> None:
    print_error(message)
    sys.exit(code)


def _reflow(text: str | None) -> str | None:
    """Help text with the line breaks of a docstring's paragraphs folded into spaces."""
    if not text:
        return text
    paragraphs = textwrap.dedent(text).replace("``", "'").strip().split("\n\n")
    return "\n\n".join(" ".join(p.split()) for p in paragraphs)


def _type_label(param: Any) -> str:
    """What the help shows as a parameter's type: nothing for flags and arguments (their name
    is shown), else the type's name in capitals (INTEGER, FLOAT, TEXT, PATH, [a|b])."""
    if param.param_type_name == "argument" or getattr(param, "is_flag", False):
        return ""
    if param.metavar:
        return param.metavar
    desc = param.type_descriptor
    if desc.is_choice:
        return "[" + "|".join(map(str, desc.choices or ())) + "]"
    name = param.bare_type()
    inner = name[5:-1] if name.startswith("list[") else name
    return _TYPE_NAMES.get(inner, inner.upper())


_TYPE_NAMES = {"str": "TEXT", "int": "INTEGER", "float": "FLOAT", "Path": "PATH", "bool": ""}


def _label(param: Any) -> Any:
    label = _type_label(param)
    param.display_type_rich = lambda ctx: label
    return param


def _tidy(command: Any) -> Any:
    """The help of ``command`` and its subcommands as a reader expects it: paragraphs without
    the docstrings' line breaks, plain type names (no ``<bool>``-style metavars). Typer builds
    a click tree (its own vendored click); this edits that tree in place."""
    command.help = _reflow(command.help)
    command.short_help = _reflow(command.short_help)
    for param in command.params:
        if param.param_type_name == "option":
            param.help = _reflow(param.help)
        _label(param)
    make_help_option = command.get_help_option

    def get_help_option(ctx: Any) -> Any:
        option = make_help_option(ctx)
        return option if option is None else _label(option)

    command.get_help_option = get_help_option
    for sub in (getattr(command, "commands", None) or {}).values():
        _tidy(sub)
    return command


def click_command() -> Any:
    """The ``mavsim`` command as click runs it (typer's tree, help tidied)."""
    return _tidy(typer.main.get_command(app))


def _usage_error(exc: Any) -> str:
    """A usage error (bad option or value) as one line: what was wrong and where to read what
    is allowed."""
    ctx = getattr(exc, "ctx", None)
    where = f" (see '{ctx.command_path} --help')" if ctx is not None else ""
    return f"{ERROR_PREFIX}{exc.format_message()}{where}"


def main(argv: Sequence[str] | None = None) -> None:
    """Run the CLI (``argv`` defaults to ``sys.argv[1:]``); always ends in ``SystemExit``.

    Every error is one line starting ``mavsim: error: `` (a bad option or value, a bad scene,
    any ``UserError``) with exit code 2, or ``mavsim: internal error: `` with exit code 1."""
    args = sys.argv[1:] if argv is None else list(argv)
    try:
        code = click_command().main(args=args, prog_name="mavsim", standalone_mode=False)
    except typer.TyperException as exc:
        if type(exc).__name__ == "NoArgsIsHelpError":  # the help is printed already
            sys.exit(EXIT_USER_ERROR)
        if hasattr(exc, "ctx"):  # click's UsageError and its kinds
            _fail(_usage_error(exc), EXIT_USER_ERROR)
        _fail(f"{ERROR_PREFIX}{exc.format_message()}", exc.exit_code or EXIT_USER_ERROR)
    except (typer.Abort, KeyboardInterrupt):
        _fail(f"{ERROR_PREFIX}interrupted", 130)
    except UserError as exc:
        if _debug():
            raise
        _fail(f"{ERROR_PREFIX}{exc}", EXIT_USER_ERROR)
    except RunFailed as exc:
        if _debug():
            raise
        _fail(f"mavsim: run failed: {exc}", EXIT_INTERNAL_ERROR)
    except Exception as exc:
        if _debug():
            raise
        _fail(
            f"mavsim: internal error: {type(exc).__name__}: {exc} "
            f"(re-run with {DEBUG_ENV}=1 to see the traceback)",
            EXIT_INTERNAL_ERROR,
        )
    sys.exit(code if isinstance(code, int) else 0)


if __name__ == "__main__":
    main()
