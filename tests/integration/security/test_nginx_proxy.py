"""The page through deploy/nginx.conf (Debian nginx) with TLS and a certificate the test makes."""

from __future__ import annotations

import shutil
import ssl
import subprocess
import time
import urllib.request
from collections.abc import Iterator
from pathlib import Path

import pytest
from websockets.exceptions import InvalidStatus

from tests.integration.security.viser_client import PageClient, free_port, station
from webui.gate import OperatorGate
from webui.network import NetworkPolicy
from webui.session import UnlockEvent

REPO = Path(__file__).resolve().parents[3]
PIN = "8215-3390-7741"
pytestmark = pytest.mark.skipif(
    shutil.which("nginx") is None or shutil.which("openssl") is None,
    reason="needs Debian's nginx and openssl",
)


def _site_conf(tmp: Path, *, tls_port: int, upstream_port: int) -> Path:
    """deploy/nginx.conf with its placeholders filled in."""
    out = []
    for line in (REPO / "deploy" / "nginx.conf").read_text().splitlines():
        if "@UPSTREAM@" in line:
            line = f"    server 127.0.0.1:{upstream_port};"
        elif "@LISTEN@" in line:
            line = f"    listen 127.0.0.1:{tls_port} ssl;"
        elif "@SERVER_NAME@" in line:
            line = "    server_name localhost;"
        elif "@CERT@" in line:
            line = f"    ssl_certificate {tmp / 'cert.pem'};"
        elif "@KEY@" in line:
            line = f"    ssl_certificate_key {tmp / 'key.pem'};"
        out.append(line)
    site = tmp / "safeland.conf"
    site.write_text("\n".join(out) + "\n")
    main = tmp / "nginx.conf"
    temp = "".join(f"    {k}_temp_path {tmp / k};\n" for k in ("client_body", "proxy", "fastcgi"))
    temp += "".join(f"    {k}_temp_path {tmp / k};\n" for k in ("uwsgi", "scgi"))
    main.write_text(
        f"daemon off;\nmaster_process off;\nworker_processes 1;\npid {tmp / 'nginx.pid'};\n"
        f"error_log {tmp / 'error.log'} warn;\nevents {{ worker_connections 64; }}\n"
        f"http {{\n    access_log {tmp / 'access.log'};\n{temp}    include {site};\n}}\n"
    )
    return main


@pytest.fixture
def certificate(tmp_path: Path) -> Path:
    subprocess.run(
        ["openssl", "req", "-x509", "-newkey", "rsa:2048", "-nodes", "-days", "1"]
        + ["-keyout", str(tmp_path / "key.pem"), "-out", str(tmp_path / "cert.pem")]
        + ["-subj", "/CN=localhost", "-addext", "subjectAltName=DNS:localhost"],
        check=True,
        capture_output=True,
        timeout=60,
    )
    return tmp_path / "cert.pem"


@pytest.fixture
def nginx(tmp_path: Path, certificate: Path) -> Iterator[tuple[int, int]]:
    """(tls_port, upstream_port): nginx running in front of a port the test then serves."""
    tls_port, upstream = free_port(), free_port()
    conf = _site_conf(tmp_path, tls_port=tls_port, upstream_port=upstream)
    test = subprocess.run(
        ["nginx", "-t", "-c", str(conf), "-p", str(tmp_path)], capture_output=True, timeout=30
    )
    assert test.returncode == 0, test.stderr.decode()
    proc = subprocess.Popen(
        ["nginx", "-c", str(conf), "-p", str(tmp_path)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    try:
        yield tls_port, upstream
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=10)


def test_page_and_websocket_through_tls_proxy(nginx: tuple[int, int], certificate: Path) -> None:
    tls_port, upstream = nginx
    ctx = ssl.create_default_context(cafile=str(certificate))
    policy = NetworkPolicy(behind_proxy=True)
    with station(OperatorGate(PIN), policy=policy, upstream_port=upstream) as (st, src):
        url = f"https://localhost:{tls_port}/"
        for _ in range(50):  # nginx may take a moment to listen
            try:
                with urllib.request.urlopen(url, context=ctx, timeout=5) as r:
                    body = r.read()
                    assert r.status == 200 and r.headers["Strict-Transport-Security"]
                break
            except OSError:
                time.sleep(0.1)
        assert b"<html" in body.lower()
        wss = f"wss://localhost:{tls_port}/"
        c = PageClient(0, url=wss, ssl=ctx, headers={"X-Real-IP": "6.6.6.6"})
        c.send_update(c.find("Operator PIN"), {"value": "wrong"})
        c.click(c.find("Unlock"))
        c.pump(0.4)
        ev = [e for e in src.drain() if isinstance(e, UnlockEvent)]
        # nginx overwrote the forged X-Real-IP: the failure counts for the real address
        assert ev and ev[-1].address == "127.0.0.1" and not ev[-1].ok
        assert gate_failures(st, "127.0.0.1") == 1
        c.close()
        with pytest.raises(InvalidStatus) as refused:
            PageClient(0, url=wss, ssl=ctx, headers={"Origin": "https://evil.example"}).close()
        assert refused.value.response.status_code == 403
        with pytest.raises(OSError):  # no plain HTTP on the TLS port
            urllib.request.urlopen(f"http://localhost:{tls_port}/", timeout=5).read()


def gate_failures(st: object, address: str) -> int:
    return int(st.gate.failures_of(address))  # type: ignore[attr-defined]
