"""``mavsim channel``: each C-V2X loss cause and the PDR per Tx-Rx distance."""

from __future__ import annotations

import json
import math
from typing import TYPE_CHECKING, Annotated

import typer
from rich.console import Console
from rich.table import Table

from mavsim.errors import UserError

if TYPE_CHECKING:
    from transport.cv2x import Cv2xParams

DEFAULT_DISTANCES = "0,50,100,150,200,250,300,350,400,450,500"


def _parse_distances(text: str) -> list[float]:
    try:
        values = [float(v) for v in text.replace(" ", "").split(",") if v]
    except ValueError:
        raise UserError(f"--distances: {text!r} is not a comma-separated list of metres") from None
    if not values or any(not math.isfinite(v) or v < 0 for v in values):
        raise UserError(f"--distances: {text!r} needs finite distances >= 0 m")
    return values


def channel_table(params: Cv2xParams, distances_m: list[float], n_transmitters: int) -> dict:
    """The link model evaluated at ``distances_m``, as a JSON-ready dict."""
    import numpy as np

    from transport.cv2x import LinkModel

    errors = LinkModel(params).evaluate(np.asarray(distances_m), n_transmitters=n_transmitters)
    rows = []
    for i, d in enumerate(distances_m):
        rows.append(
            {
                "distance_m": d,
                "pathloss_db": round(float(errors.pathloss_db[i]), 3),
                "delta_hd": float(errors.delta_hd[i]),
                "delta_sen": float(errors.delta_sen[i]),
                "delta_pro": float(errors.delta_pro[i]),
                "delta_col": float(errors.delta_col[i]),
                "delta_er_paper": float(errors.delta_er[i]),
                "pdr": float(errors.pdr[i]),
            }
        )
    return {
        "tx_power_dbm": params.tx_power_dbm,
        "pathloss_model": params.pathloss_model,
        "collision_model": params.collision_model,
        "combination": params.combination,
        "density_per_m": params.density_per_m,
        "packet_rate_hz": params.packet_rate_hz,
        "subchannels": params.subchannels,
        "rows": rows,
    }


def channel_command(
    distances: Annotated[
        str, typer.Option(help="Comma-separated Tx-Rx distances in metres.")
    ] = DEFAULT_DISTANCES,
    tx_power_dbm: Annotated[
        float, typer.Option(min=-30.0, max=33.0, help="Transmit power.")
    ] = 23.0,
    density_per_m: Annotated[
        float, typer.Option(min=0.01, max=1.0, help="Vehicles per metre (collision model).")
    ] = 0.1,
    packet_rate_hz: Annotated[float, typer.Option(min=1.0, max=100.0, help="Packets/s.")] = 10.0,
    subchannels: Annotated[int, typer.Option(min=1, max=10, help="Subchannels.")] = 4,
    pathloss: Annotated[str, typer.Option(help="winner_b1 or generic.")] = "winner_b1",
    collision: Annotated[str, typer.Option(help="gonzalez_martin or paper.")] = "gonzalez_martin",
    combination: Annotated[str, typer.Option(help="independent or paper.")] = "independent",
    n_transmitters: Annotated[
        int, typer.Option(min=1, max=1000, help="M of the paper's collision formula.")
    ] = 3,
    cbr: Annotated[float, typer.Option(min=0.0, max=0.99, help="CBR of the paper's w_T.")] = 0.0,
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object.")] = False,
) -> None:
    """Print each loss cause's probability and the PDR per distance."""
    from transport.cv2x import Cv2xParams

    try:
        params = Cv2xParams(
            tx_power_dbm=tx_power_dbm,
            density_per_m=density_per_m,
            packet_rate_hz=packet_rate_hz,
            subchannels=subchannels,
            pathloss_model=pathloss,
            collision_model=collision,
            combination=combination,
            channel_busy_ratio=cbr,
        )
    except ValueError as exc:
        raise UserError(str(exc)) from None
    result = channel_table(params, _parse_distances(distances), n_transmitters)
    if as_json:
        print(json.dumps(result))
        return
    table = Table(
        title=f"C-V2X link at {tx_power_dbm:g} dBm ({pathloss}, collision {collision}, "
        f"{combination} causes)"
    )
    for col in ("distance m", "PL dB", "HD", "SEN", "PRO", "COL", "paper δEr", "PDR"):
        table.add_column(col, justify="right")
    for r in result["rows"]:
        table.add_row(
            f"{r['distance_m']:g}",
            f"{r['pathloss_db']:.1f}",
            *(
                f"{r[k]:.4f}"
                for k in (
                    "delta_hd",
                    "delta_sen",
                    "delta_pro",
                    "delta_col",
                    "delta_er_paper",
                    "pdr",
                )
            ),
        )
    Console().print(table)
