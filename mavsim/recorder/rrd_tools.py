"""The ``rerun`` CLI from Python: ``rerun rrd verify`` and ``rerun rrd merge``.

Distributed runs write one ``.rrd`` per process under one recording id; ``merge_recordings``
joins them into one file that the viewer (and ``read_recording``) sees as one recording.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

from mavsim.errors import UserError

RERUN_TIMEOUT_S = 120.0


def _one_line(text: str) -> str:
    return " ".join(text.split())


# ---------------------------------------------------------------------------------------------


def rerun_executable() -> str:
    """The ``rerun`` CLI of this environment (next to ``sys.executable``, else on PATH).

    Raises:
        UserError: No ``rerun`` executable is found.
    """
    name = "rerun.exe" if os.name == "nt" else "rerun"
    local = Path(sys.executable).parent / name
    if local.is_file():
        return str(local)
    found = shutil.which("rerun")
    if found is None:
        raise UserError("the `rerun` executable (from rerun-sdk) is not installed")
    return found


def _run_rerun(args: list[str]) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [rerun_executable(), *args],
        capture_output=True,
        text=True,
        timeout=RERUN_TIMEOUT_S,
        check=False,
    )


def verify_rrd(path: Path | str) -> tuple[bool, str]:
    """Run ``rerun rrd verify PATH`` (footers checked).

    Args:
        path: The ``.rrd`` to check.

    Returns:
        (ok, the command's stdout and stderr).
    """
    proc = _run_rerun(["rrd", "verify", str(path)])
    return proc.returncode == 0, (proc.stdout + proc.stderr).strip()


def merge_recordings(paths: list[Path] | list[str], out: Path | str) -> Path:
    """Merge ``.rrd`` files with ``rerun rrd merge`` (same recording id -> one recording).

    Args:
        paths: The input files (e.g. one per process of a distributed run).
        out: The merged file (parent folders are created; overwritten if present).

    Returns:
        ``out`` as a Path.

    Raises:
        UserError: No input, an input is missing, or ``rerun rrd merge`` fails.
    """
    inputs = [Path(p) for p in paths]
    if not inputs:
        raise UserError("merge_recordings: no input files")
    for p in inputs:
        if not p.is_file():
            raise UserError(f"{p}: no such file")
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    proc = _run_rerun(["rrd", "merge", *map(str, inputs), "-o", str(out)])
    if proc.returncode != 0:
        message = _one_line(proc.stderr or proc.stdout)
        raise UserError(f"{out}: rerun rrd merge failed: {message}")
    return out
