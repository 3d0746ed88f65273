"""One error prefix everywhere: usage errors, bad ``--set`` values and bad scenes are each one
``mavsim: error: `` line with exit code 2; ``--help`` shows plain type names."""

from __future__ import annotations

import pytest

from mavsim.app import cli


def _fail(args: list[str], capsys: pytest.CaptureFixture[str]) -> str:
    with pytest.raises(SystemExit) as exc:
        cli.main(args)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1, err
    assert err.startswith("mavsim: error: "), err
    return err


def test_unknown_option_is_one_error_line(capsys: pytest.CaptureFixture[str]) -> None:
    err = _fail(["run", "--stepz", "3"], capsys)
    assert "--stepz" in err and "mavsim run --help" in err


def test_out_of_range_value_is_one_error_line(capsys: pytest.CaptureFixture[str]) -> None:
    err = _fail(["render", "--scale", "99"], capsys)
    assert "--scale" in err


def test_bad_set_value_names_the_set(capsys: pytest.CaptureFixture[str]) -> None:
    err = _fail(["run", "--set", "episode.steps=abc", "--no-record"], capsys)
    assert err.startswith("mavsim: error: --set episode.steps=abc ")
    assert "valid integer" in err


def test_bad_set_in_a_section_check_is_named(capsys: pytest.CaptureFixture[str]) -> None:
    err = _fail(["run", "--set", "cp.select=20", "--no-record"], capsys)
    assert "with --set cp.select=20" in err


def test_missing_scene_file_has_the_prefix(capsys: pytest.CaptureFixture[str]) -> None:
    err = _fail(["scene", "validate", "no_such_scene"], capsys)
    assert "no_such_scene: no such scene file" in err


@pytest.mark.parametrize("args", [["--help"], ["render", "--help"], ["run", "--help"]])
def test_help_has_plain_type_names(args: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        cli.main(args)
    assert exc.value.code == 0
    out = capsys.readouterr().out
    assert "Usage: mavsim" in out
    for odd in ("<bool>", "<str>", "<int", "<float", "<path>", "<list"):
        assert odd not in out, (odd, out)
