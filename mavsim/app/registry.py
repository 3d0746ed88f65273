"""Classes a scene may name: registered entry points, never import paths.

A scene names its agents' behaviours and its detector by a registered name (``ego``,
``helper``, ``tiny_centernet``...). Names resolve only through the entry-point groups
``mavsim.agents`` and ``mavsim.detectors`` (pyproject.toml); a third-party package extends
them by declaring entry points in these groups in its own metadata. A scene file therefore
cannot make the simulator import an arbitrary module (``subprocess:Popen``).
"""

from __future__ import annotations

from importlib.metadata import EntryPoint, distributions

from mavsim.errors import UserError

AGENTS = "mavsim.agents"
DETECTORS = "mavsim.detectors"


def registered(group: str) -> dict[str, EntryPoint]:
    """Registered name -> entry point of ``group`` (the first distribution wins). Every
    distribution's metadata is read, not only the first of each name: a stale
    ``mavsim.egg-info`` left in a source tree must not hide the installed entry points."""
    out: dict[str, EntryPoint] = {}
    for dist in distributions():
        for ep in dist.entry_points:
            if ep.group == group:
                out.setdefault(ep.name, ep)
    return out


def registered_names(group: str) -> list[str]:
    return sorted(registered(group))


def load_registered(group: str, name: str, what: str) -> type:
    """The class registered as ``name`` in ``group``; a one-line UserError listing the
    registered names otherwise."""
    eps = registered(group)
    ep = eps.get(name) if isinstance(name, str) else None
    if ep is None:
        known = ", ".join(sorted(eps)) or "none (is mavsim installed? pip install -e .)"
        raise UserError(
            f"{what}: {name!r} is not a registered name in {group}; registered: {known}"
        )
    try:
        cls = ep.load()
    except Exception as exc:  # a broken third-party plugin
        raise UserError(f"{what}: {name!r} ({ep.value}) cannot be loaded ({exc})") from None
    if not isinstance(cls, type):
        raise UserError(f"{what}: {name!r} ({ep.value}) is not a class")
    return cls
