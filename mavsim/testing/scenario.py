"""``Scenario``: build a small, targeted scene by placing things, every other field at the
default scene's value.

    Scenario(fog_mor_m=60).ego(lane=1, speed_mps=25).helper("vehicle_1", ahead_m=40, lane=2)
        .truck(ahead_m=20, lane=1).pedestrian(ahead_m=70, side="right").build()

What you place replaces the default scene's random draw of that kind (place a vehicle: no PPP
traffic; place a pedestrian: no random pedestrians); what you do not place stays as the default
scene has it. Helpers are the volunteers, named ``vehicle_1`` (nearest ahead) .. in distance
order; ``cp.volunteers`` is their count and ``cp.select`` the default's M capped at it.
Every call returns a new ``Scenario`` (the one it was called on is unchanged), so one base
can be extended differently by each test.
"""

from __future__ import annotations

import copy
import re
from typing import Any, Literal

from mavsim.errors import UserError
from mavsim.scene import DEFAULT_SCENE, Scene, SceneError, load_scene, parse_scene

KEYWORDS = {
    "fog_mor_m": "weather.fog_mor_m",
    "steps": "episode.steps",
    "seed": "seed",
    "policy": "episode.policy",
    "share": "episode.share",
    "fusion": "episode.fusion",
    "lanes": "road.lanes",
    "road_kind": "road.kind",
    "interval_s": "cp.interval_s",
    "select": "cp.select",
    "ideal_radio": "radio.ideal",
    "name": "name",
}
"""``Scenario(**kw)`` shorthands -> scene paths (any other field: ``Scenario().set(path, v)``)."""


class ScenarioError(UserError):
    """A scenario that cannot become a valid scene; one line naming the call and the fix."""


class Scenario:
    """A scene built by explicit placements (see the module docstring).

    Args:
        base: the scene whose values unset fields take (default: the default scene).
        **kw: shorthands from ``KEYWORDS`` (``fog_mor_m=60``, ``steps=10``, ``policy=...``).
    """

    def __init__(self, base: Scene | str | None = None, **kw: Any) -> None:
        unknown = sorted(set(kw) - set(KEYWORDS))
        if unknown:
            raise ScenarioError(
                f"Scenario({unknown[0]}=...): unknown keyword; allowed: {', '.join(KEYWORDS)} "
                "(any other field: .set('section.field', value))"
            )
        scene = load_scene(DEFAULT_SCENE) if base is None else base
        if isinstance(scene, str):
            scene = load_scene(scene)
        self._data: dict[str, Any] = scene.model_dump(mode="json")
        self._helpers: list[tuple[str | None, dict[str, Any]]] = []
        self._others: list[tuple[str, dict[str, Any]]] = []
        self._pedestrians: list[dict[str, Any]] = []
        self._incidents: list[dict[str, Any]] = []
        self._set_paths: set[str] = set()
        self._faults: list[Any] = []
        for key, value in kw.items():
            self._set(KEYWORDS[key], value)

    # ---- fields ----------------------------------------------------------------------------
    def _copy(self) -> Scenario:
        return copy.deepcopy(self)

    def set(self, path: str, value: Any) -> Scenario:
        """Set any scene field by its dotted path (``radio.total_rbs``, ``camera.width_px``)."""
        new = self._copy()
        new._set(path, value)
        return new

    def _set(self, path: str, value: Any) -> None:
        node = self._data
        parts = path.split(".")
        for p in parts[:-1]:
            if not isinstance(node.get(p), dict):
                raise ScenarioError(f"set({path!r}): {p!r} is not a scene section")
            node = node[p]
        if parts[-1] not in node:
            raise ScenarioError(f"set({path!r}): no field {parts[-1]!r} (see mavsim scene schema)")
        node[parts[-1]] = value
        self._set_paths.add(path)

    def ego(
        self,
        lane: int | None = None,
        speed_mps: float | None = None,
        type: Literal["car", "van", "truck"] | None = None,
        start_m: float | None = None,
    ) -> Scenario:
        """The ego's lane, speed, type and start (arc length in m); unset: the default's."""
        self = self._copy()
        for key, value in (
            ("lane", lane),
            ("speed_mps", speed_mps),
            ("type", type),
            ("start_m", start_m),
        ):
            if value is not None:
                self._data["ego"][key] = value
        return self

    # ---- placements ------------------------------------------------------------------------
    def helper(
        self,
        name: str | None = None,
        *,
        ahead_m: float,
        lane: int = 0,
        speed_mps: float | None = None,
        type: Literal["car", "van", "truck"] = "car",
    ) -> Scenario:
        """A volunteer ``ahead_m`` ahead of the ego (negative: behind) in ``lane``; speed
        default: the ego's. ``name`` (optional) must be the one the distance order gives."""
        self = self._copy()
        row = {"ahead_m": ahead_m, "lane": lane, "type": type, "volunteer": True}
        if speed_mps is not None:
            row["speed_mps"] = speed_mps
        self._helpers.append((name, row))
        return self

    def vehicle(
        self,
        *,
        ahead_m: float,
        lane: int = 0,
        type: Literal["car", "van", "truck"] = "car",
        speed_mps: float | None = None,
    ) -> Scenario:
        """A vehicle that is traffic only (it never volunteers); speed default: the ego's."""
        self = self._copy()
        row = {"ahead_m": ahead_m, "lane": lane, "type": type, "volunteer": False}
        if speed_mps is not None:
            row["speed_mps"] = speed_mps
        call = f"vehicle(ahead_m={ahead_m}, lane={lane}, type={type!r})"
        self._others.append((call, row))
        return self

    def truck(self, *, ahead_m: float, lane: int = 0, speed_mps: float | None = None) -> Scenario:
        """A truck that is traffic only (an occluder)."""
        new = self.vehicle(ahead_m=ahead_m, lane=lane, type="truck", speed_mps=speed_mps)
        new._others[-1] = (f"truck(ahead_m={ahead_m}, lane={lane})", new._others[-1][1])
        return new

    def pedestrian(
        self,
        *,
        ahead_m: float,
        side: Literal["right", "left"] = "right",
        offset_m: float = 1.0,
        height_m: float = 1.75,
        crossing_mps: float = 0.0,
    ) -> Scenario:
        """A pedestrian ``ahead_m`` ahead of the ego's start, ``offset_m`` beyond the
        carriageway edge on ``side`` (negative: on the carriageway), crossing at
        ``crossing_mps`` (positive: towards the left)."""
        self = self._copy()
        self._pedestrians.append(
            {
                "ahead_m": ahead_m,
                "side": side,
                "offset_m": offset_m,
                "height_m": height_m,
                "crossing_mps": crossing_mps,
            }
        )
        return self

    def incident(
        self, *, ahead_m: float, lane: int = 0, vehicles: int = 2, pedestrians: int = 3
    ) -> Scenario:
        """Stopped vehicles with people around them (``incidents``), ``ahead_m`` ahead."""
        self = self._copy()
        self._incidents.append(
            {"at_m": ahead_m, "lane": lane, "vehicles": vehicles, "pedestrians": pedestrians}
        )
        return self

    def fault(self, *faults: Any) -> Scenario:
        """Radio faults (``mavsim.testing.dead_radio``, ``forced_drops``, ``extra_delay``)."""
        self = self._copy()
        self._faults = [*self._faults, *faults]
        return self

    # ---- the scene -------------------------------------------------------------------------
    def build(self) -> Scene:
        """The validated scene; ``ScenarioError`` naming the call that made it invalid."""
        data = copy.deepcopy(self._data)
        calls: list[str] = []
        placed: list[dict[str, Any]] = []
        order = sorted(range(len(self._helpers)), key=lambda i: self._helpers[i][1]["ahead_m"])
        ahead = [i for i in order if self._helpers[i][1]["ahead_m"] > 0]
        for rank, i in enumerate(ahead, start=1):
            name, row = self._helpers[i]
            if name is not None and name != f"vehicle_{rank}":
                raise ScenarioError(
                    f"helper({name!r}, ahead_m={row['ahead_m']}): it is the volunteer number "
                    f"{rank} by distance ahead, so it is 'vehicle_{rank}'; name helpers in "
                    "distance order (vehicle_1 the nearest) or leave the name out"
                )
        for name, row in self._helpers:
            if row["ahead_m"] <= 0:
                raise ScenarioError(
                    f"helper(ahead_m={row['ahead_m']}): helpers must be ahead of "
                    "the ego (ahead_m > 0); use vehicle(...) for traffic behind it"
                )
            named = f"{name!r}, " if name else ""
            calls.append(f"helper({named}ahead_m={row['ahead_m']}, lane={row['lane']})")
            placed.append(row)
        for call, row in self._others:
            calls.append(call)
            placed.append(row)
        speed = data["ego"]["speed_mps"]
        if placed:
            data["traffic"]["explicit"] = [{"speed_mps": speed, **row} for row in placed]
            n = len(self._helpers)
            if n == 0:
                raise ScenarioError(
                    "a Scenario with placed vehicles needs at least one helper(...): the ego "
                    "asks volunteers for help (cp.volunteers >= 1)"
                )
            if "cp.volunteers" not in self._set_paths:
                data["cp"]["volunteers"] = n
            if "cp.select" not in self._set_paths:
                data["cp"]["select"] = min(data["cp"]["select"], data["cp"]["volunteers"])
        if self._pedestrians:
            data["pedestrians"]["explicit"] = list(self._pedestrians)
        if self._incidents:
            data["incidents"] = [*data["incidents"], *self._incidents]
        scene = self._validate(data, calls)
        for f in self._faults:
            scene = f(scene)
        return scene

    @property
    def scene(self) -> Scene:
        """``build()``."""
        return self.build()

    def _validate(self, data: dict[str, Any], calls: list[str]) -> Scene:
        try:
            return parse_scene(data, "Scenario")
        except SceneError as exc:
            msg = str(exc)
        # name the builder call instead of the scene path of a placement
        msg = re.sub(r"traffic\.explicit\.(\d+)", lambda m: calls[int(m.group(1))], msg)
        msg = re.sub(
            r"pedestrians\.explicit\.(\d+)",
            lambda m: f"pedestrian(ahead_m={self._pedestrians[int(m.group(1))]['ahead_m']})",
            msg,
        )
        raise ScenarioError(msg) from None
