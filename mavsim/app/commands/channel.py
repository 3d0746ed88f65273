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
MONTECARLO_BIN_M = 10.0
MONTECARLO_MIN_RING_M = 5000.0  # shorter rings are not converged (docs/TRANSPORT.md)
MONTECARLO_INTERFERENCE_M = 1000.0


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


def add_montecarlo(result: dict, params: Cv2xParams, seeds: int, periods: int) -> dict:
    """Add ``pdr_montecarlo`` and the Monte Carlo's per-cause loss shares to every row.

    The ring holds vehicles at uniform random positions at ``params.density_per_m``, long enough
    for every tallied distance plus 1 km of interferers on each side (at least 5 km); each row
    reads the 10 m distance bin nearest its distance. Seeds 0..K-1 are independent runs;
    ``pdr_montecarlo_se`` is the standard error from their spread (null with one seed).
    """
    import numpy as np

    from transport.cv2x.sps_montecarlo import CAUSE_COLUMNS, SpsConfig, simulate_sps_seeds

    max_d = max(MONTECARLO_BIN_M, max(r["distance_m"] for r in result["rows"]))
    ring_m = max(MONTECARLO_MIN_RING_M, 2.0 * (max_d + MONTECARLO_INTERFERENCE_M))
    cfg = SpsConfig(
        n_vehicles=max(2, round(ring_m * params.density_per_m)),
        periods=periods,
        max_distance_m=max_d + MONTECARLO_BIN_M / 2,
        bin_m=MONTECARLO_BIN_M,
    )
    rngs = [np.random.default_rng(np.random.SeedSequence([28, k])) for k in range(seeds)]
    mc = simulate_sps_seeds(params, cfg, rngs)
    for row in result["rows"]:
        k = mc.at(max(row["distance_m"], MONTECARLO_BIN_M))
        row["pdr_montecarlo"] = float(mc.pdr[k])
        se = float(mc.pdr_standard_error[k])
        row["pdr_montecarlo_se"] = se if math.isfinite(se) else None
        row["montecarlo_shares"] = {c: float(mc.rate(c)[k]) for c in CAUSE_COLUMNS}
        row["montecarlo_packets"] = int(mc.sent[k])
    result["montecarlo"] = {
        "seeds": seeds,
        "periods": periods,
        "ring_m": ring_m,
        "n_vehicles": cfg.n_vehicles,
        "bin_m": MONTECARLO_BIN_M,
        "cbr": mc.cbr,
        "keep_probability": cfg.keep_probability,
        "placement": cfg.placement,
    }
    return result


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
    montecarlo: Annotated[
        bool, typer.Option("--montecarlo", help="Add the SPS Monte Carlo's PDR and causes.")
    ] = False,
    seeds: Annotated[int, typer.Option(min=1, max=64, help="Monte Carlo seeds.")] = 2,
    periods: Annotated[
        int, typer.Option(min=1, max=5000, help="Monte Carlo 100 ms periods per seed.")
    ] = 100,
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
    if montecarlo:
        result = add_montecarlo(result, params, seeds, periods)
    if as_json:
        print(json.dumps(result))
        return
    table = Table(
        title=f"C-V2X link at {tx_power_dbm:g} dBm ({pathloss}, collision {collision}, "
        f"{combination} causes)"
    )
    cols = ["distance m", "PL dB", "HD", "SEN", "PRO", "COL", "paper δEr", "PDR"]
    for col in cols + (["PDR MC"] if montecarlo else []):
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
            *([f"{r['pdr_montecarlo']:.4f}"] if montecarlo else []),
        )
    Console().print(table)
