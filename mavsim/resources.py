"""Files the package ships beside its code: the scenes and the examples.

The repository keeps them at its top level (``scenes/``, ``examples/``); a wheel carries copies
as package data in ``mavsim/shipped/`` (``setup.py``'s build step). ``shipped_dir`` finds the
folder either way: the wheel's copy when there is one, else the source checkout's.
"""

from __future__ import annotations

from pathlib import Path

_PACKAGE_DIR = Path(__file__).resolve().parent
PACKAGE_DATA_DIR = _PACKAGE_DIR / "shipped"
"""Where an installed wheel keeps the shipped folders."""
SOURCE_DIR = _PACKAGE_DIR.parent
"""The repository root of a source checkout (or an editable install)."""


def shipped_dir(name: str) -> Path:
    """The shipped folder ``name`` (``scenes`` or ``examples``): the wheel's package data, else
    the checkout's top-level folder (its path even when it does not exist, for messages)."""
    packaged = PACKAGE_DATA_DIR / name
    return packaged if packaged.is_dir() else SOURCE_DIR / name
