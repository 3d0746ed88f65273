"""The on-disk cache of the C-V2X interference tables (``transport.cache``): the same numbers
bit for bit from disk as computed, and a bad or unwritable cache only costs the computation."""

from __future__ import annotations

from dataclasses import asdict, replace
from pathlib import Path

import numpy as np
import pytest

from transport import cache
from transport.cv2x import collision
from transport.cv2x.params import Cv2xParams

GRID = (1500.0, 25.0)


@pytest.fixture
def params() -> Cv2xParams:
    return replace(Cv2xParams(), link_power_dbm=17.0)


@pytest.fixture
def cache_dir(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    monkeypatch.setenv(cache.CACHE_ENV, str(tmp_path))
    collision._interference_table.cache_clear()
    yield tmp_path / collision.INTERFERENCE_CACHE
    collision._interference_table.cache_clear()


def _fresh(params: Cv2xParams) -> np.ndarray:
    collision._interference_table.cache_clear()
    return collision._interference_table(params, *GRID)


def test_a_table_is_read_back_from_disk_bit_for_bit(cache_dir, params, monkeypatch) -> None:
    computed = _fresh(params)
    files = list(cache_dir.glob("*.npy"))
    assert len(files) == 1 and not list(cache_dir.glob("*.tmp"))

    def not_again(*args, **kwargs):
        raise AssertionError("computed again although the table is on disk")

    monkeypatch.setattr(collision, "interference_share", not_again)
    assert np.array_equal(_fresh(params), computed)
    # another link power is another table
    with pytest.raises(AssertionError, match="computed again"):
        _fresh(replace(params, link_power_dbm=18.0))


@pytest.mark.parametrize(
    "bad", ["garbage", "rows", "columns", "huge", "truncated", "pickle", "dtype", "folder"]
)
def test_a_bad_file_is_computed_again_and_replaced(cache_dir, params, bad) -> None:
    computed = _fresh(params)
    (path,) = cache_dir.glob("*.npy")
    if bad == "garbage":
        path.write_bytes(b"\x93NUMPY not really")
    elif bad == "rows":
        np.save(path, computed[:-1])
    elif bad == "columns":
        np.save(path, computed[:, :1])
    elif bad == "huge":  # a header that claims petabytes: refused before reading
        header = {"descr": "<f8", "fortran_order": False, "shape": (61, 2**44)}
        with open(path, "wb") as f:
            np.lib.format.write_array_header_1_0(f, header)
    elif bad == "truncated":
        path.write_bytes(path.read_bytes()[:-8])
    elif bad == "folder":  # a folder where the file should be: computed, not replaced
        path.unlink()
        path.mkdir()
        assert np.array_equal(_fresh(params), computed) and path.is_dir()
        return
    elif bad == "dtype":
        np.save(path, computed.astype(np.float32))
    else:
        np.save(path, np.array([{"a": 1}], dtype=object), allow_pickle=True)
    assert np.array_equal(_fresh(params), computed)
    assert np.array_equal(np.load(path, allow_pickle=False), computed)


def test_an_unwritable_cache_only_costs_the_computation(tmp_path, params, monkeypatch) -> None:
    blocked = tmp_path / "file"
    blocked.write_text("a file where the cache folder should be")
    monkeypatch.setenv(cache.CACHE_ENV, str(blocked))
    collision._interference_table.cache_clear()
    table = collision._interference_table(params, *GRID)
    collision._interference_table.cache_clear()
    grid = np.arange(0.0, GRID[0] + GRID[1] / 2, GRID[1])
    assert np.array_equal(table, collision.interference_share(grid, params))
    assert blocked.read_text().startswith("a file")


def test_the_key_names_every_parameter(params) -> None:
    a = cache.table_key(params=asdict(params), grid=list(GRID))
    b = cache.table_key(params=asdict(replace(params, shadowing_sigma_db=3.5)), grid=list(GRID))
    assert a != b and a == cache.table_key(grid=list(GRID), params=asdict(params))
