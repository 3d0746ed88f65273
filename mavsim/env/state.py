"""What the radio has told each agent so far: the helpers' grants and the ego's volunteer table.

The env updates this from every step's inboxes (``absorb``) and the observations expose it
(``ego_volunteers``, ``helper_status``); the fields are documented in ``mavsim.env.spaces``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mavsim.env import spaces as sp
from mavsim.env.names import EGO
from transport.messages import Grant, Message, RequestForHelp, Selection, Volunteer


@dataclass
class GrantState:
    """A helper's radio state as its received messages left it."""

    request_step: int = -1
    answered_step: int = -1
    selected: bool = False
    power_dbm: float = 0.0
    rbs: int = 0
    until_step: int = -1

    def valid(self, step: int) -> bool:
        return self.selected and self.rbs > 0 and step <= self.until_step

    def pending(self) -> bool:
        """A RequestForHelp this helper has not answered yet."""
        return self.request_step >= 0 and self.answered_step < self.request_step


class RadioState:
    """Every helper's ``GrantState`` and the ego's table of the latest Volunteer per vehicle_k."""

    def __init__(self, helpers: list[str], volunteers: int) -> None:
        self.grants = {a: GrantState() for a in helpers}
        self._volunteers = volunteers
        self._table = np.zeros((volunteers, len(sp.VOLUNTEER_FIELDS)), np.float32)
        self._table_step = np.full(volunteers, -1)

    def absorb(self, inbox: dict[str, list[Message]]) -> None:
        """Update the state from what each agent received (only the ego's messages count)."""
        for a, messages in inbox.items():
            if a == EGO:
                for m in messages:
                    if isinstance(m, Volunteer):
                        self._note_volunteer(m)
                continue
            g = self.grants[a]
            for m in messages:
                if isinstance(m, RequestForHelp) and m.sender == EGO:
                    g.request_step = m.step
                elif isinstance(m, Selection) and m.sender == EGO:
                    g.selected = a in m.helpers
                    if not g.selected:
                        g.rbs, g.until_step = 0, -1
                elif isinstance(m, Grant) and m.sender == EGO and m.helper == a:
                    g.selected = True
                    g.power_dbm, g.rbs, g.until_step = (
                        m.tx_power_dbm,
                        m.resource_blocks,
                        m.until_step,
                    )

    def _note_volunteer(self, m: Volunteer) -> None:
        name = m.sender
        if not name.startswith("vehicle_"):
            return
        try:
            k = int(name[8:]) - 1
        except ValueError:
            return
        if not 0 <= k < self._volunteers:
            return
        self._table[k] = (
            1.0,
            0.0,
            m.s_m,
            m.l_m,
            m.speed_mps,
            m.visual_range_m,
            m.channel.rssi_dbm,
        )
        self._table_step[k] = m.step

    def ego_volunteers(self, step: int) -> np.ndarray:
        """The ego's ``volunteers`` observation (N, 7) at ``step`` (ages filled in)."""
        table = self._table.copy()
        answered = self._table_step >= 0
        table[:, 1] = np.where(answered, step - self._table_step, 0)
        return table

    def helper_status(self, helper: str, step: int) -> np.ndarray:
        """A helper's ``status`` observation (5,) at ``step``."""
        g = self.grants[helper]
        return np.array(
            [
                float(g.pending()),
                float(g.valid(step)),
                g.power_dbm,
                g.rbs,
                max(0, g.until_step - step + 1) if g.selected else 0,
            ],
            np.float32,
        )
