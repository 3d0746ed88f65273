"""Reading a user's JSON file: size-limited, one-line ``UserError`` on every failure."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from mavsim.errors import UserError


def read_json_file(path: Path, max_bytes: int) -> Any:
    """Parse ``path`` as UTF-8 JSON of at most ``max_bytes`` bytes."""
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
