"""Radio faults applicable to a scene: ``fault(scene) -> scene`` with ``radio.faults`` extended.

    scene = dead_radio("vehicle_1")(scene)
    scene = forced_drops("collision", sender="vehicle_2", probability=0.5)(scene)
    scene = extra_delay(2, sender="vehicle_3")(scene)
    Scenario().helper(ahead_m=40).fault(dead_radio("vehicle_1")).build()

They are scene fields (``radio.faults``: docs/TESTING.md), decided by the real radio from the
seeded channel draws, so a faulty run is as deterministic as any other.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from mavsim.scene import Scene, SceneError, parse_scene
from mavsim.scene.schema import FORCED_CAUSES


@dataclass(frozen=True)
class RadioFault:
    """One fault: ``kind`` (dead, drops, delays) and its ``radio.faults`` entry."""

    kind: str
    entry: Any

    def __call__(self, scene: Scene) -> Scene:
        """``scene`` with this fault added (validated: unknown agents are a clear error)."""
        data = scene.model_dump(mode="json")
        data["radio"]["faults"][self.kind].append(self.entry)
        try:
            return parse_scene(data, "radio fault")
        except SceneError as exc:
            raise SceneError(f"{self!r}: {exc}") from None

    def __repr__(self) -> str:
        if self.kind == "dead":
            return f"dead_radio({self.entry!r})"
        args = ", ".join(f"{k}={v!r}" for k, v in self.entry.items())
        return f"{'forced_drops' if self.kind == 'drops' else 'extra_delay'}({args})"


def dead_radio(agent: str) -> RadioFault:
    """``agent``'s radio is dead: everything it sends or should receive is lost (cause
    ``dead_radio``)."""
    return RadioFault("dead", agent)


def forced_drops(
    cause: str, *, sender: str = "*", receiver: str = "*", probability: float = 1.0
) -> RadioFault:
    """Packets ``sender`` -> ``receiver`` (``*``: any) lost to ``cause`` (one of
    ``FORCED_CAUSES``) with ``probability``, on top of the link model's own losses."""
    if cause not in FORCED_CAUSES:
        raise SceneError(f"forced_drops: cause {cause!r}; allowed: {', '.join(FORCED_CAUSES)}")
    return RadioFault(
        "drops",
        {"cause": cause, "sender": sender, "receiver": receiver, "probability": probability},
    )


def extra_delay(steps: int, *, sender: str = "*", receiver: str = "*") -> RadioFault:
    """Messages ``sender`` -> ``receiver`` arrive ``steps`` steps (of cp.dt_s) late."""
    return RadioFault("delays", {"steps": steps, "sender": sender, "receiver": receiver})


def apply_faults(scene: Scene, *faults: RadioFault) -> Scene:
    """``scene`` with every fault added."""
    for f in faults:
        scene = f(scene)
    return scene
