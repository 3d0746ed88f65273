"""Reading a user's JSON file: size-limited, one-line ``UserError`` on every failure."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from mavsim.errors import UserError
from mavsim.resources import shipped_dir


def input_path(path: Path) -> Path:
    """``path``, or for a relative ``examples/...`` path that does not exist here the shipped
    example of that name (so the README's commands work outside the repository too)."""
    parts = path.parts
    if path.exists() or path.is_absolute() or len(parts) < 2 or parts[0] != "examples":
        return path
    shipped = shipped_dir("examples").joinpath(*parts[1:])
    return shipped if shipped.is_file() else path


def read_json_file(path: Path, max_bytes: int) -> Any:
    """Parse ``path`` (``input_path``) as UTF-8 JSON of at most ``max_bytes`` bytes."""
    path = input_path(path)
    try:
        if path.stat().st_size > max_bytes:
            raise UserError(f"{path}: larger than {max_bytes // 2**20} MiB")
        return json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise UserError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise UserError(f"{path}: cannot read the file ({exc})") from None
    except json.JSONDecodeError as exc:
        raise UserError(f"{path}: not valid JSON (line {exc.lineno}: {exc.msg})") from None
