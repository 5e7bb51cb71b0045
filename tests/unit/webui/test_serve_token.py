"""`safeland serve`: on a non-loopback host uploads need a token, and the server refuses to start
without one (one line, exit 2, before anything binds or the library folder is made)."""

from __future__ import annotations

from pathlib import Path

import pytest

from safeland.cli.main import main
from safeland.core.errors import ConfigError
from webui.library_store import check_upload_host


def test_loopback_needs_no_token_but_the_network_does() -> None:
    check_upload_host("127.0.0.1", "")
    check_upload_host("::1", "")
    check_upload_host("localhost", "")
    with pytest.raises(ConfigError, match="--upload-token"):
        check_upload_host("0.0.0.0", "")
    with pytest.raises(ConfigError, match="--upload-token"):
        check_upload_host("192.0.2.7", "")
    check_upload_host("0.0.0.0", "a-long-enough-token")
    with pytest.raises(ConfigError, match="at least 12"):
        check_upload_host("0.0.0.0", "short")
    # behind a reverse proxy a loopback bind serves the network: the token is needed there too
    with pytest.raises(ConfigError, match="--behind-proxy: the page serves beyond this machine"):
        check_upload_host("127.0.0.1", "", behind_proxy=True)
    check_upload_host("127.0.0.1", "a-long-enough-token", behind_proxy=True)


def test_serve_on_a_network_without_a_token_refuses_to_start(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.delenv("SAFELAND_UPLOAD_TOKEN", raising=False)
    lib = tmp_path / "lib"
    argv = ["serve", "--data", str(lib), "--host", "0.0.0.0", "--port", "0", "--no-browser"]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err
    assert "--host 0.0.0.0: not a loopback address" in err and "--upload-token" in err
    assert not lib.exists()  # refused before the folder is made or a port is bound


def test_the_token_may_come_from_the_environment(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    lib = tmp_path / "lib"
    argv = ["serve", "--data", str(lib), "--host", "0.0.0.0", "--port", "0", "--no-browser"]
    monkeypatch.setenv("SAFELAND_UPLOAD_TOKEN", "tok")
    assert main(argv) == 2
    assert "--upload-token: use at least 12 characters" in capsys.readouterr().err
    monkeypatch.setenv("SAFELAND_UPLOAD_TOKEN", "a-long-enough-token")
    assert main(argv) == 2  # the token passes; plain HTTP beyond this machine still needs a proxy
    err = capsys.readouterr().err
    assert "--upload-token" not in err and "--behind-proxy" in err
    assert not lib.exists()


@pytest.mark.parametrize(
    ("flag", "value", "words"),
    [("--port", "70000", "--port"), ("--max-upload-mb", "0", "--max-upload-mb"),
     ("--rescan-s", "-1", "--rescan-s")],
)  # fmt: skip
def test_bad_options_are_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], flag: str, value: str, words: str
) -> None:
    argv = ["serve", "--data", str(tmp_path / "lib"), "--no-browser", flag, value]
    if flag != "--port":
        argv += ["--port", "0"]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and words in err and "Traceback" not in err


def test_serve_behind_a_proxy_without_a_token_refuses_to_start(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.delenv("SAFELAND_UPLOAD_TOKEN", raising=False)
    lib = tmp_path / "lib"
    argv = ["serve", "--data", str(lib), "--behind-proxy", "--port", "0", "--no-browser"]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--behind-proxy" in err and "--upload-token" in err
    assert not lib.exists()
