"""A page fit for a network: who may open the websocket, how many, and who gets dropped.

viser serves its page and websocket with `websockets.asyncio.server.serve` and offers no hook, so
`serving(policy)` wraps that call while one `ViserServer` starts (viser calls it from its server
thread before the constructor returns) and adds, for that server only:

- a Host and Origin allow-list checked on every HTTP request and websocket upgrade (default: the
  bind address, localhost, 127.0.0.1 and ::1; behind a proxy add its public name with
  `--allow-host`); anything else gets 403 before a byte of the page is sent. A missing Origin
  (a non-browser client) is allowed: the PIN gate still stands;
- at most `max_clients` websockets at once (503 beyond);
- a watchdog per connection that drops a client whose send buffer stays above the high-water
  mark for `stall_s` (a connected browser that never reads), with one log line;
- optionally a `PublicView` for each connection: what a viewer without the PIN is sent.

`NetworkPolicy` is set once at the edge (`set_default_policy`, from the CLI), like the config.
"""

from __future__ import annotations

import asyncio
import contextlib
import http
import sys
import threading
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any
from urllib.parse import urlsplit

from safeland.core.errors import ConfigError
from webui.public_view import PublicView, check_public_view, register_connection
from webui.public_view import install as install_public_view

__all__ = ["NetworkPolicy", "default_policy", "serving", "set_default_policy"]

_LOCAL_NAMES = ("localhost", "127.0.0.1", "::1")


@dataclass(frozen=True, slots=True)
class NetworkPolicy:
    """How the page meets the network.

    Attributes:
        max_clients: websockets open at once (the page, each tab, each script).
        allowed_hosts: names and addresses accepted in Host / Origin beyond the defaults.
        behind_proxy: the page sits behind a TLS reverse proxy (deploy/nginx.conf): a
            non-loopback bind is allowed and the proxy's X-Real-IP names each client.
        stall_s: a client whose send buffer stays full this long is dropped.
        write_limit_bytes: the send buffer's high-water mark per client.
        public_view: what a viewer without the PIN is sent when the page can be reached from
            a network (a non-loopback bind or behind a proxy): "full", "status" (the phase,
            no camera, no positions, no map) or "none" (the PIN box); `webui.public_view`.
    """

    max_clients: int = 16
    allowed_hosts: tuple[str, ...] = ()
    behind_proxy: bool = False
    stall_s: float = 5.0
    write_limit_bytes: int = 256 * 1024
    public_view: str = "status"
    log: Callable[[str], None] | None = field(default=None, compare=False)

    def __post_init__(self) -> None:
        check_public_view(self.public_view)
        if not 1 <= self.max_clients <= 10_000:
            raise ConfigError(f"--max-clients: must be in 1..10000, got {self.max_clients}")
        if not self.stall_s > 0:
            raise ConfigError(f"stall_s: must be positive, got {self.stall_s}")
        for h in self.allowed_hosts:
            if not h or any(c.isspace() or c in "/@" for c in h):
                raise ConfigError(f"--allow-host: a host name or address, got {h!r}")

    def hosts_for(self, bind_host: str) -> frozenset[str]:
        """Host names accepted for a server bound to `bind_host` (lower case, no port)."""
        names = {*_LOCAL_NAMES, *(h.lower().strip("[]") for h in self.allowed_hosts)}
        if bind_host not in ("", "0.0.0.0", "::"):
            names.add(bind_host.lower().strip("[]"))
        return frozenset(names)


_default: list[NetworkPolicy] = [NetworkPolicy()]
_serve_lock = threading.Lock()


def set_default_policy(policy: NetworkPolicy) -> None:
    """Set the policy the pages of this process use unless given one (the CLI does, once)."""
    _default[0] = policy


def default_policy() -> NetworkPolicy:
    """The policy set by `set_default_policy` (else the defaults)."""
    return _default[0]


def _hostname(value: str) -> str:
    """'Example.org:8080' -> 'example.org'; '[::1]:80' -> '::1'; '' when unparsable."""
    try:
        return (urlsplit("//" + value).hostname or "").lower()
    except ValueError:
        return ""


class _Gatekeeper:
    """The checks for one server (see the module doc)."""

    def __init__(
        self, policy: NetworkPolicy, bind_host: str, view: PublicView | None = None
    ) -> None:
        self.policy = policy
        self.view = view
        self.hosts = policy.hosts_for(bind_host)
        self.open = 0
        self.dropped_stalled = 0
        self.refused = 0

    def log(self, line: str) -> None:
        if self.policy.log is not None:
            self.policy.log(line)
        else:
            print(line, file=sys.stderr, flush=True)

    def check(self, request: Any) -> tuple[http.HTTPStatus, str] | None:
        headers = request.headers
        hosts = headers.get_all("Host")
        host = _hostname(str(hosts[0])) if len(hosts) == 1 else ""
        if host not in self.hosts:
            return http.HTTPStatus.FORBIDDEN, f"host {host or '?'} not allowed"
        origins = headers.get_all("Origin")
        if len(origins) > 1:
            return http.HTTPStatus.FORBIDDEN, "several Origin headers"
        if origins:
            origin = str(origins[0])
            o = _hostname(urlsplit(origin).netloc) if "://" in origin else ""
            if o not in self.hosts:
                return http.HTTPStatus.FORBIDDEN, f"origin {origin[:80]} not allowed"
        upgrade = str(headers.get("Upgrade", "")).lower() == "websocket"
        if upgrade and self.open >= self.policy.max_clients:
            return http.HTTPStatus.SERVICE_UNAVAILABLE, "too many clients"
        return None

    def wrap_process_request(self, inner: Any) -> Any:
        def process_request(connection: Any, request: Any) -> Any:
            refused = self.check(request)
            if refused is not None:
                status, why = refused
                self.refused += 1
                peer = getattr(connection, "remote_address", None)
                self.log(f"safeland: page: refused {peer[0] if peer else '?'}: {why}")
                return connection.respond(status, f"{why}\n")
            return inner(connection, request) if inner is not None else None

        return process_request

    def wrap_handler(self, handler: Any) -> Any:
        async def guarded(connection: Any) -> None:
            self.open += 1
            if self.view is not None:
                register_connection(connection, self.view)
            watchdog = asyncio.ensure_future(self._watch(connection))
            try:
                await handler(connection)
            finally:
                watchdog.cancel()
                self.open -= 1

        return guarded

    async def _watch(self, connection: Any) -> None:
        """Drop a client whose send buffer stays above the high-water mark for stall_s."""
        full_since: float | None = None
        loop = asyncio.get_running_loop()
        while True:
            await asyncio.sleep(0.25)
            transport = getattr(connection, "transport", None)
            if transport is None or transport.is_closing():
                return
            size = transport.get_write_buffer_size()
            if size < self.policy.write_limit_bytes:
                full_since = None
                continue
            now = loop.time()
            full_since = now if full_since is None else full_since
            if now - full_since >= self.policy.stall_s:
                self.dropped_stalled += 1
                peer = getattr(connection, "remote_address", None)
                self.log(
                    f"safeland: page: dropped {peer[0] if peer else '?'}: not reading "
                    f"({size >> 10} KiB unsent for {self.policy.stall_s:.0f} s)"
                )
                transport.abort()
                return


@contextlib.contextmanager
def serving(
    policy: NetworkPolicy, bind_host: str, view: PublicView | None = None
) -> Iterator[_Gatekeeper]:
    """Apply `policy` to the viser server started inside this block (one at a time); `view`
    (when given) decides what each of its clients is sent (`webui.public_view`)."""
    import websockets.asyncio.server as ws_server

    if view is not None:
        install_public_view()
    keeper = _Gatekeeper(policy, bind_host, view)
    with _serve_lock:
        original = ws_server.serve

        def serve(handler: Any, *args: Any, **kwargs: Any) -> Any:
            kwargs["process_request"] = keeper.wrap_process_request(kwargs.get("process_request"))
            hw = policy.write_limit_bytes
            kwargs["write_limit"] = (hw, hw // 4)
            return original(keeper.wrap_handler(handler), *args, **kwargs)

        ws_server.serve = serve  # type: ignore[misc,assignment]
        try:
            yield keeper
        finally:
            ws_server.serve = original  # type: ignore[misc]
