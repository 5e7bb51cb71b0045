"""Every command: bad input is one line on stderr and exit 2 (run in-process: fast)."""

from __future__ import annotations

import socket
from collections.abc import Iterator
from pathlib import Path

import pytest

from safeland.cli.main import main

REPO = Path(__file__).resolve().parents[3]
REPLAY = str(REPO / "replays" / "clean_landing.mcap")


def _run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, list[str]]:
    try:
        rc = main(list(argv))
    except SystemExit as exc:  # argparse
        rc = int(exc.code or 0)
    err = capsys.readouterr().err
    return rc, [ln for ln in err.splitlines() if ln.strip()]


def _one_line(capsys: pytest.CaptureFixture[str], what: str, *argv: str) -> None:
    rc, lines = _run(capsys, *argv)
    assert rc == 2, (argv, lines)
    assert len(lines) == 1, (argv, lines)
    assert lines[0].startswith("safeland: error:") and what in lines[0], (argv, lines)


@pytest.fixture
def busy_port() -> Iterator[int]:
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    s.listen()
    try:
        yield s.getsockname()[1]
    finally:
        s.close()


@pytest.mark.parametrize(
    "argv",
    [
        ("sim", "--seed", "-5"),
        ("campaign", "--seed", "-5", "--out", "x.json"),
        ("demo", "--seed", "-5", "--no-browser"),
        ("sim-vehicle", "--mavlink", "udpin:127.0.0.1:14540", "--seed", "-1"),
        ("train-segmenter", "--seed", "-2", "--out", "never"),
        ("sim", "--seed", str(2**40)),
    ],
)
def test_negative_or_huge_seed(capsys: pytest.CaptureFixture[str], argv: tuple[str, ...]) -> None:
    _one_line(capsys, "--seed", *argv)


@pytest.mark.parametrize(
    "argv",
    [
        ("sim", "--seed", "x"),
        ("sim", "--bogus"),
        ("campaign",),  # --out missing
        ("bench", "nothing"),
        ("nosuchcommand",),
    ],
)
def test_argument_errors_are_one_line(
    capsys: pytest.CaptureFixture[str], argv: tuple[str, ...]
) -> None:
    _one_line(capsys, "", *argv)


@pytest.mark.parametrize("command", ["process", "report", "replay", "export-rerun"])
def test_unreadable_flight(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, command: str
) -> None:
    folder = tmp_path / "a_folder.mcap"
    folder.mkdir()
    garbage = tmp_path / "garbage.mcap"
    garbage.write_bytes(b"\x00\xff" * 100)
    extra = {"export-rerun": ["--out", str(tmp_path / "o.rrd")], "replay": ["--port", "0"]}
    for flight in (folder, garbage, tmp_path / "absent.mcap"):
        _one_line(capsys, "", command, str(flight), *extra.get(command, []))


@pytest.mark.parametrize(
    "argv",
    [
        ("config",),
        ("sim", "--seed", "1"),
        ("process", REPLAY),
        ("report", REPLAY, "--out", "never.html"),
        ("demo", "--no-browser", "--port", "0"),
        ("replay", REPLAY, "--no-browser", "--port", "0"),
        ("campaign", "--trials", "1", "--out", "never.json"),
    ],
)
def test_non_utf8_config(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, argv: tuple[str, ...]
) -> None:
    cfg = tmp_path / "latin1.toml"
    cfg.write_bytes("[map]\n# r\xe9glage\n".encode("latin-1"))
    _one_line(capsys, "not UTF-8", *argv, "--config", str(cfg))


def test_port_in_use_is_refused_not_moved(
    capsys: pytest.CaptureFixture[str], busy_port: int
) -> None:
    for argv in (
        ("demo", "--no-browser", "--port", str(busy_port)),
        ("replay", REPLAY, "--no-browser", "--port", str(busy_port)),
    ):
        _one_line(capsys, f"--port {busy_port}", *argv)


def test_port_in_use_refused_by_the_page_itself(busy_port: int) -> None:
    from safeland.core.errors import ConfigError
    from webui.app import check_port_free

    with pytest.raises(ConfigError, match="in use"):
        check_port_free("127.0.0.1", busy_port)
    check_port_free("127.0.0.1", 0)


def test_out_of_range_ports(capsys: pytest.CaptureFixture[str]) -> None:
    _one_line(capsys, "--port", "demo", "--no-browser", "--port", "70000")
    _one_line(capsys, "--port", "replay", REPLAY, "--port", "-1")
