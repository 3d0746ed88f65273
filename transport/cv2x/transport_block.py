"""Transport-block capacity of granted resource blocks (bits per RB by modulation and coding).

One LTE/NR sidelink RB is 12 subcarriers x 14 symbols; with 4 DMRS symbols and the last symbol
as guard, 9 symbols carry data: 108 resource elements per RB and subframe. Bits per RB =
108 x bits/symbol x code rate, rounded down; a transport block loses 24 CRC bits. QPSK r=0.7
over 10 RBs gives 185 bytes, close to the 190-byte packets of Gonzalez-Martin et al. The exact
3GPP TBS tables (TS 36.213 Table 7.1.7.2.1-1) differ by a few per cent.
"""

from __future__ import annotations

DATA_RESOURCE_ELEMENTS_PER_RB = 108
CRC_BITS = 24

MCS_TABLE: dict[str, tuple[int, float]] = {
    "qpsk_r0.5": (2, 0.5),
    "qpsk_r0.7": (2, 0.7),
    "16qam_r0.5": (4, 0.5),
    "16qam_r0.7": (4, 0.7),
    "64qam_r0.7": (6, 0.7),
}
"""MCS name -> (bits per symbol, code rate)."""
DEFAULT_MCS = "qpsk_r0.7"


def bits_per_rb(mcs: str = DEFAULT_MCS) -> int:
    """Data bits one RB carries in one subframe at ``mcs``."""
    if mcs not in MCS_TABLE:
        raise ValueError(f"unknown MCS {mcs!r}; known: {', '.join(MCS_TABLE)}")
    bits, rate = MCS_TABLE[mcs]
    return int(DATA_RESOURCE_ELEMENTS_PER_RB * bits * rate)


def transport_block_bytes(resource_blocks: int, mcs: str = DEFAULT_MCS) -> int:
    """Payload bytes of one transport block over ``resource_blocks`` RBs (at least 1)."""
    if resource_blocks < 1:
        raise ValueError(f"resource_blocks must be >= 1, not {resource_blocks}")
    return max(1, (resource_blocks * bits_per_rb(mcs) - CRC_BITS) // 8)


def split_payload(payload: bytes, capacity_bytes: int) -> list[bytes]:
    """``payload`` cut into transport blocks of at most ``capacity_bytes`` (one for b"")."""
    if capacity_bytes < 1:
        raise ValueError("capacity_bytes must be >= 1")
    if not payload:
        return [b""]
    return [payload[i : i + capacity_bytes] for i in range(0, len(payload), capacity_bytes)]
