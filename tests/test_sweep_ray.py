"""The Ray engine against a real two-node Ray cluster on loopback (one CPU per node, dashboard
off), reused by every test of this module: the same sweep table and the same
reproduce results as the local engine, a worker per node, models loaded once per worker, and
nothing of Ray listening beyond loopback. Teardown kills exactly the processes this module's
cluster started (found by a marker in their environment)."""

from __future__ import annotations

import json
import os
import shutil
import tempfile
import time
import uuid
from pathlib import Path

import psutil
import pyarrow.parquet as pq
import pytest

ray = pytest.importorskip("ray")

from mavsim.app.engines import run_tasks  # noqa: E402
from mavsim.app.engines.ray_engine import LOOPBACK_ENV, actors, release  # noqa: E402
from mavsim.app.reproduce.plan import TABLE1_OVERRIDES  # noqa: E402
from mavsim.app.reproduce.plan import run_tasks as reproduce_run_tasks  # noqa: E402
from mavsim.app.sweep.command import run_sweep  # noqa: E402
from mavsim.app.sweep.grid import Grid, build_cells  # noqa: E402

SCENE = "clear_highway"
STEPS = 3
MARKER = "MAVSIM_RAY_TEST_CLUSTER"
START_ATTEMPTS = 2
NODE_REGISTER_S = 180.0
"""Ray gives a new node a fixed 30 s to register with the GCS (``ray/_private/node.py``); on
this shared machine at load 35 on two cores both nodes missed it. The fixture lets Ray's own
``services.get_node`` keep asking for up to this long, and tries the cluster twice."""
REPO = Path(__file__).resolve().parents[1]


def _ours(marker: str) -> list[psutil.Process]:
    """Processes whose environment carries this module's marker (the cluster's, not others')."""
    out = []
    for p in psutil.process_iter():
        try:
            if p.pid != os.getpid() and p.environ().get(MARKER) == marker:
                out.append(p)
        except (psutil.NoSuchProcess, psutil.AccessDenied, psutil.ZombieProcess):
            continue
    return out


def _patient(get_node):
    """``get_node`` retried for ``NODE_REGISTER_S`` before it raises."""

    def wrapper(*args, **kwargs):
        deadline = time.monotonic() + NODE_REGISTER_S
        while True:
            try:
                return get_node(*args, **kwargs)
            except RuntimeError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.5)

    return wrapper


def _stop(cl, marker: str) -> None:
    """Disconnect, shut the cluster down, then end any process of ours it left behind."""
    if ray.is_initialized():
        release()
        ray.shutdown()
    if cl is not None:
        cl.shutdown()
    procs = _ours(marker)
    for p in procs:
        p.terminate()
    _gone, alive = psutil.wait_procs(procs, timeout=10)
    for p in alive:
        p.kill()


@pytest.fixture(scope="module")
def cluster():
    """A head node and a second node (one CPU each) on 127.0.0.1, dashboard off, started with
    Ray's own multi-node harness (``ray.cluster_utils.Cluster``: real GCS, raylets and worker
    processes); the driver connects by address. Yields the head's address."""
    from ray._private import ray_constants, services
    from ray.cluster_utils import Cluster

    marker = uuid.uuid4().hex
    saved = {k: os.environ.get(k) for k in (*LOOPBACK_ENV, MARKER)}
    os.environ.update({**LOOPBACK_ENV, MARKER: marker})
    os.environ["PYTHONPATH"] = os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")])
    was_cluster = ray_constants.ENABLE_RAY_CLUSTER
    ray_constants.ENABLE_RAY_CLUSTER = False  # node addresses stay 127.0.0.1
    temp = tempfile.mkdtemp(prefix="mvray")
    node = {"num_cpus": 1, "include_dashboard": False, "object_store_memory": 80 * 2**20}
    cl = None
    patient = pytest.MonkeyPatch()
    patient.setattr(services, "get_node", _patient(services.get_node))
    try:
        for attempt in range(START_ATTEMPTS):
            try:
                cl = Cluster(initialize_head=True, head_node_args={**node, "temp_dir": temp})
                cl.add_node(**node)
                break
            except Exception:  # Ray gives a node 30 s to register (fixed in Ray's node.py)
                _stop(cl, marker)
                cl = None
                if attempt == START_ATTEMPTS - 1:
                    raise
        ray.init(address=cl.address, configure_logging=False, log_to_driver=False)
        cl.wait_for_nodes()
        yield cl.address
    finally:
        patient.undo()
        _stop(cl, marker)
        ray_constants.ENABLE_RAY_CLUSTER = was_cluster
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
        shutil.rmtree(temp, ignore_errors=True)


def _strip(rows: list[dict]) -> str:
    """The rows without wall times, as JSON (NaN compares equal to NaN there)."""
    kept = [{k: v for k, v in r.items() if k not in ("wall_s", "episode_wall_s")} for r in rows]
    return json.dumps(kept, sort_keys=True)


def test_two_nodes_two_workers_models_loaded_once(cluster):
    """Two actors land on the two one-CPU nodes; one worker runs two cells with one detector."""
    nodes = [n for n in ray.nodes() if n["Alive"]]
    assert len(nodes) == 2 and all(n["Resources"]["CPU"] == 1 for n in nodes)
    a, b = actors(2)
    where = ray.get([a.where.remote(), b.where.remote()])
    assert where[0]["node_id"] != where[1]["node_id"]
    cells = build_cells(Grid(SCENE, (0, 1), (), (), STEPS))
    tasks = [{"key": c.key, "scene": c.scene} for c in cells]
    ray.get([a.run.remote("mavsim.app.sweep.task:run_cell", t, False) for t in tasks])
    loaded = ray.get(a.run.remote("mavsim.app.sweep.task:loaded_detectors", {}, False))
    assert loaded == {"loads": 1, "classes": [cells[0].scene["episode"]["agents"]["detector"]]}
    assert ray.get(a.where.remote())["tasks_run"] == 3


def test_ray_sweep_equals_local_sweep(cluster, tmp_path):
    """The same 2-cell grid on both engines gives the same results table (wall times aside)."""
    grid = Grid(SCENE, (0,), ("proposed", "random"), (), STEPS)
    ray_meta = run_sweep(grid, tmp_path / "ray", engine="ray", workers=2)
    local_meta = run_sweep(grid, tmp_path / "local", engine="local", workers=1)
    assert ray_meta["failed"] == local_meta["failed"] == 0 and ray_meta["ran"] == 2
    a = pq.read_table(tmp_path / "ray" / "results.parquet").to_pylist()
    b = pq.read_table(tmp_path / "local" / "results.parquet").to_pylist()
    assert len(a) == 2 and _strip(a) == _strip(b)


def test_reproduce_tasks_on_ray_equal_local(cluster):
    """Reproduce's task kinds on Ray return exactly the local engine's results."""
    tasks = [
        {
            "kind": "episode",
            "group": "table1",
            "label": "all",
            "seed": 1,
            "overrides": {**TABLE1_OVERRIDES, "episode.steps": STEPS},
        },
        {"kind": "selection", "seed": 3, "n": 8, "ms": [1, 2], "fog_mor_m": 80.0},
        {
            "kind": "sps",
            "seed": 2,
            "periods": 5,
            "n_vehicles": 20,
            "max_distance_m": 300.0,
            "tx_power_dbm": 23.0,
        },
    ]
    on_ray = reproduce_run_tasks(tasks, 2, engine="ray")
    local = reproduce_run_tasks(tasks, 1, engine="local")
    assert [r["task"]["kind"] for r in on_ray] == ["episode", "selection", "sps"]
    for r in (*on_ray, *local):
        r["result"].pop("episode_wall_s", None)
        for row in r["result"].get("methods", {}).values():
            row.pop("time_ms", None)
    assert _strip(on_ray) == _strip(local)


def test_a_failing_cell_on_ray_is_an_error_result(cluster):
    res = run_tasks(
        [{"key": "x", "scene": {"weather": {"fog_mor_m": -1}}}],
        "mavsim.app.sweep.task:run_cell",
        engine="ray",
        workers=1,
        catch_errors=True,
    )
    assert "fog_mor_m" in res[0]["error"] and "traceback" in res[0]


def test_nothing_listens_beyond_loopback(cluster):
    ports = []
    for p in psutil.process_iter():
        try:
            if p.environ().get(MARKER) is None:
                continue
            conns = p.net_connections(kind="inet")
        except (psutil.NoSuchProcess, psutil.AccessDenied, psutil.ZombieProcess):
            continue
        ports += [(p.name(), c.laddr) for c in conns if c.status == psutil.CONN_LISTEN]
    assert ports, "no listening sockets found for the test cluster"
    wide = [(n, a) for n, a in ports if a.ip not in ("127.0.0.1", "::ffff:127.0.0.1", "::1")]
    assert not wide, wide
