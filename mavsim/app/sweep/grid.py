"""The sweep's grid: seeds x policies x ``--set`` axes, one cell (one episode) per point.

A cell's identity is the SHA-256 of its resolved scene (every default filled in, as JSON with
sorted keys, without the free-text description): the same episode has the same key whatever
the order of the axes or how a value was spelled, so a re-run skips it.
"""

from __future__ import annotations

import hashlib
import itertools
import json
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import yaml

from mavsim.errors import UserError
from mavsim.scene import load_scene
from mavsim.scene.schema import POLICIES

MAX_CELLS = 1_000_000
MAX_SEED = 2**32 - 1
MAX_AXIS_CHARS = 2000
HASH_CHARS = 16


@dataclass(frozen=True)
class Grid:
    """The axes of a sweep.

    Attributes:
        scene: scene name or file.
        seeds: scene seeds.
        policies: helper-selection policies (empty: the scene's own).
        axes: ``--set`` axes, ``(key, values)`` in the order given.
        steps: episode length (None: the scene's).
    """

    scene: str
    seeds: tuple[int, ...]
    policies: tuple[str, ...] = ()
    axes: tuple[tuple[str, tuple[Any, ...]], ...] = ()
    steps: int | None = None

    @property
    def size(self) -> int:
        n = len(self.seeds) * max(1, len(self.policies))
        for _k, vs in self.axes:
            n *= len(vs)
        return n

    def to_json(self) -> dict[str, Any]:
        return {
            "scene": self.scene,
            "seeds": list(self.seeds),
            "policies": list(self.policies),
            "axes": {k: list(v) for k, v in self.axes},
            "steps": self.steps,
        }


@dataclass(frozen=True)
class Cell:
    """One episode of the grid: its coordinates, overrides, resolved scene and key."""

    key: str
    coords: dict[str, Any]
    scene: dict[str, Any] = field(repr=False)


def parse_seeds(text: str) -> tuple[int, ...]:
    """``"0-999"``, ``"7"``, ``"0-9,20,30-35"`` -> the seeds, in order, without repeats."""
    out: dict[int, None] = {}
    if not text.strip() or len(text) > MAX_AXIS_CHARS:
        raise UserError(f"--seeds {text!r}: expected A-B, N or a comma list of those, e.g. 0-999")
    for part in text.split(","):
        lo, sep, hi = part.strip().partition("-")
        try:
            a = int(lo)
            b = int(hi) if sep else a
        except ValueError:
            raise UserError(
                f"--seeds {text!r}: {part.strip()!r} is not N or A-B (whole numbers >= 0)"
            ) from None
        if not 0 <= a <= b <= MAX_SEED:
            raise UserError(f"--seeds {text!r}: {part.strip()!r} needs 0 <= A <= B <= {MAX_SEED}")
        if b - a + 1 + len(out) > MAX_CELLS:
            raise UserError(f"--seeds {text!r}: more than {MAX_CELLS} seeds")
        out.update(dict.fromkeys(range(a, b + 1)))
    return tuple(out)


def parse_policies(text: str | None) -> tuple[str, ...]:
    """``"proposed,random"`` -> the policies (each checked against the known ones)."""
    if text is None:
        return ()
    pols = tuple(dict.fromkeys(p.strip() for p in text.split(",") if p.strip()))
    bad = [p for p in pols if p not in POLICIES]
    if bad or not pols:
        raise UserError(f"--policy {text!r}: allowed: {', '.join(POLICIES)} (comma-separated)")
    return pols


def split_top_level(text: str) -> list[str]:
    """Split at commas outside brackets, braces and quotes (``[1,2],3`` -> two values)."""
    parts, depth, quote, cur = [], 0, "", []
    for ch in text:
        if quote:
            quote = "" if ch == quote else quote
        elif ch in "'\"":
            quote = ch
        elif ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
        elif ch == "," and depth == 0:
            parts.append("".join(cur))
            cur = []
            continue
        cur.append(ch)
    parts.append("".join(cur))
    return parts


def parse_axes(items: Sequence[str]) -> tuple[tuple[str, tuple[Any, ...]], ...]:
    """``["weather.fog_mor_m=40,80"]`` -> ``(("weather.fog_mor_m", (40, 80)),)`` (YAML values)."""
    axes: dict[str, tuple[Any, ...]] = {}
    for item in items:
        key, sep, raw = item.partition("=")
        key = key.strip()
        if not sep or not key or len(item) > MAX_AXIS_CHARS:
            raise UserError(
                f"--set {item!r}: expected KEY.PATH=V1,V2,..., e.g. weather.fog_mor_m=40,80"
            )
        if key in axes or key in ("seed", "episode.policy", "episode.steps"):
            raise UserError(
                f"--set {item!r}: {key} is given twice (seeds, policy and steps have "
                "their own options)"
            )
        values = []
        for v in split_top_level(raw):
            try:
                values.append(yaml.safe_load(v) if v.strip() else None)
            except yaml.YAMLError:
                raise UserError(f"--set {item!r}: {v!r} is not valid YAML") from None
        axes[key] = tuple(values)
    return tuple(axes.items())


def config_key(scene_dict: dict[str, Any]) -> str:
    """The stable key of a resolved scene: SHA-256 of its canonical JSON (no description)."""
    canon = {k: v for k, v in scene_dict.items() if k != "description"}
    blob = json.dumps(canon, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(blob.encode()).hexdigest()[:HASH_CHARS]


def build_cells(grid: Grid) -> list[Cell]:
    """Every cell of the grid, each with its resolved scene (validated here, before any run).

    Raises:
        UserError / SceneError: a value the scene rejects, or a grid above ``MAX_CELLS``.
    """
    if grid.size > MAX_CELLS:
        raise UserError(f"the grid has {grid.size} cells; at most {MAX_CELLS} in one sweep")
    keys = [k for k, _ in grid.axes]
    pols: tuple[str | None, ...] = grid.policies or (None,)
    cells: list[tuple[tuple[int, int, int], Cell]] = []
    seen: set[str] = set()
    for ci, combo in enumerate(itertools.product(*(vs for _, vs in grid.axes))):
        base = dict(zip(keys, combo, strict=True))
        if grid.steps is not None:
            base["episode.steps"] = grid.steps
        for pi, pol in enumerate(pols):
            ov = {**base, "seed": grid.seeds[0]}
            if pol is not None:
                ov["episode.policy"] = pol
            # validated once per (axes, policy); the seed is a top-level integer in range
            resolved = load_scene(grid.scene, ov).model_dump(mode="json")
            coords0 = {"policy": resolved["episode"]["policy"], **base}
            coords0.pop("episode.steps", None)
            for si, seed in enumerate(grid.seeds):
                sc = {**resolved, "seed": seed}
                key = config_key(sc)
                if key in seen:
                    continue  # two spellings of one episode
                seen.add(key)
                cells.append(((ci, si, pi), Cell(key, {"seed": seed, **coords0}, sc)))
    cells.sort(key=lambda c: c[0])  # axes, then seed, then policy: a seed's policies together
    return [c for _, c in cells]
