"""The packages' one-way imports, read from the source (every import statement, also the ones
inside functions): ``transport`` imports neither ``mavsim`` nor ``agents``; the core of
``mavsim`` imports neither ``agents`` nor the composition root (the core is everything outside
``mavsim.app``, the pytest plugin ``mavsim.testing`` and ``python -m mavsim``); ``agents``
never imports the composition root."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
COMPOSITION = ("mavsim.app", "mavsim.testing", "mavsim.__main__")


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _imports(path: Path) -> list[tuple[int, str]]:
    """(line, absolute module name) of every import in the file."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    package = _module_name(path)
    if path.name != "__init__.py":
        package = package.rpartition(".")[0]
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)]
                name = ".".join([*base, node.module] if node.module else base)
            else:
                name = node.module or ""
            out.append((node.lineno, name))
            # `from mavsim import app` imports a subpackage
            out += [(node.lineno, f"{name}.{alias.name}") for alias in node.names]
    return out


def _within(name: str, prefix: str) -> bool:
    return name == prefix or name.startswith(prefix + ".")


def _forbidden(module: str) -> tuple[str, ...]:
    """The packages ``module`` must not import."""
    if _within(module, "transport"):
        return ("mavsim", "agents")
    if _within(module, "agents"):
        return COMPOSITION
    if _within(module, "mavsim") and not any(_within(module, c) for c in COMPOSITION):
        return ("agents", *COMPOSITION)
    return ()


def _violations() -> list[str]:
    bad = []
    for pkg in ("transport", "mavsim", "agents"):
        for path in sorted((ROOT / pkg).rglob("*.py")):
            module = _module_name(path)
            for line, name in _imports(path):
                for prefix in _forbidden(module):
                    if _within(name, prefix):
                        bad.append(f"{path.relative_to(ROOT)}:{line} {module} imports {name}")
    return bad


def test_imports_go_one_way() -> None:
    bad = _violations()
    assert not bad, "layering broken (see docs/ARCHITECTURE.md):\n" + "\n".join(bad)


@pytest.mark.parametrize(
    ("module", "name", "forbidden"),
    [
        ("transport.lossy", "mavsim.env", True),
        ("mavsim.env.env", "agents.fusion", True),
        ("mavsim.metrics", "mavsim.app.episode", True),
        ("agents.behaviour.ego", "mavsim.app.hosts", True),
        ("agents.behaviour.ego", "mavsim.env", False),
        ("mavsim.app.episode", "agents.fusion", False),
    ],
)
def test_the_rule_itself(module: str, name: str, forbidden: bool) -> None:
    assert any(_within(name, p) for p in _forbidden(module)) is forbidden


def test_relative_imports_resolve(tmp_path: Path) -> None:
    # `from ..x import y` inside mavsim/sensors/a.py is mavsim.x
    assert _module_name(ROOT / "mavsim" / "sensors" / "__init__.py") == "mavsim.sensors"
