"""The ``mavsim channel`` and ``mavsim bench transport`` commands on their own typer apps."""

from __future__ import annotations

import json

import numpy as np
import pytest
import typer
from typer.testing import CliRunner

from mavsim.app.bench.transport import bench_transport_command
from mavsim.app.commands.channel import channel_command
from mavsim.errors import UserError
from transport.cv2x import Cv2xParams, LinkModel


def _app(command) -> typer.Typer:
    app = typer.Typer()
    app.command()(command)
    return app


def test_channel_json_matches_the_link_model():
    result = CliRunner().invoke(
        _app(channel_command), ["--distances", "0,100,500", "--tx-power-dbm", "20", "--json"]
    )
    assert result.exit_code == 0, result.output
    data = json.loads(result.output)
    e = LinkModel(Cv2xParams(tx_power_dbm=20.0)).evaluate(np.array([0.0, 100.0, 500.0]))
    assert [r["distance_m"] for r in data["rows"]] == [0, 100, 500]
    assert np.allclose([r["pdr"] for r in data["rows"]], e.pdr)
    assert np.allclose([r["delta_sen"] for r in data["rows"]], e.delta_sen)


def test_channel_montecarlo_rows_carry_pdr_causes_and_standard_error():
    result = CliRunner().invoke(
        _app(channel_command),
        [
            "--distances",
            "100",
            "--density-per-m",
            "0.03",
            "--montecarlo",
            "--seeds",
            "2",
            "--periods",
            "3",
            "--json",
        ],
    )
    assert result.exit_code == 0, result.output
    out = json.loads(result.output)
    row = out["rows"][0]
    assert 0.0 <= row["pdr_montecarlo"] <= 1.0 and row["montecarlo_packets"] > 0
    assert row["pdr_montecarlo_se"] is not None and row["pdr_montecarlo_se"] >= 0.0
    assert set(row["montecarlo_shares"]) == {"half_duplex", "sensing", "propagation", "collision"}
    assert out["montecarlo"]["ring_m"] == 5000.0


def test_channel_table_and_paper_options():
    result = CliRunner().invoke(
        _app(channel_command), ["--collision", "paper", "--combination", "paper"]
    )
    assert result.exit_code == 0
    assert "PDR" in result.output and "500" in result.output


@pytest.mark.parametrize(
    "args", [["--distances", "a,b"], ["--distances", "-5"], ["--pathloss", "nope"]]
)
def test_channel_bad_input_is_a_user_error(args):
    result = CliRunner().invoke(_app(channel_command), args)
    assert isinstance(result.exception, UserError)


def test_bench_transport_json():
    result = CliRunner().invoke(_app(bench_transport_command), ["--messages", "60", "--json"])
    assert result.exit_code == 0, result.output
    data = json.loads(result.output)
    buses = {(b["bus"], b["size_bytes"]) for b in data["buses"]}
    assert buses == {(bus, s) for bus in ("inprocess", "zenoh") for s in (1024, 65536)}
    assert all(b["messages_per_s"] > 0 and b["p99_us"] >= b["p50_us"] for b in data["buses"])
    link = data["link"]  # the floor is reported, not asserted (a loaded machine misses it)
    assert link["link_evaluations_per_s"] > 0 and isinstance(link["meets_floor"], bool)
