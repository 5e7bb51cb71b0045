"""What a browser may send: a guard over viser's per-connection message loop.

viser applies any property a client names in a `GuiUpdateMessage` (one message setting
`update_cb` to an empty list disabled a shared button for everyone) and a malformed frame ends
in a traceback on the server. `install()` replaces viser's message consumer (a module function it
looks up for every new connection) with one that

- decodes each frame and, when it is not a valid viser message, closes that client with one log
  line (close code 1003);
- lets a `GuiUpdateMessage` through only when it sets `value` alone (what the viser page sends for
  inputs and buttons); anything else (`update_cb`, `label`, `disabled`, `visible`, ...) is dropped
  with one log line per client;
- passes every other message on unchanged.

Per-client controls are still checked on the server by the session (see `webui.app`); this only
stops a forged message from rewriting an element's state.
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from typing import Any

__all__ = ["ALLOWED_CLIENT_PROPS", "install", "installed"]

#: the only GUI property a client may set
ALLOWED_CLIENT_PROPS = frozenset({"value"})
_state: dict[str, Any] = {"installed": False, "log": None}


def _log(line: str) -> None:
    sink = _state["log"]
    if sink is not None:
        sink(line)
    else:
        print(line, file=sys.stderr, flush=True)


def _peer(websocket: Any) -> str:
    addr = getattr(websocket, "remote_address", None)
    return f"{addr[0]}:{addr[1]}" if isinstance(addr, tuple) and len(addr) >= 2 else "?"


async def _guarded_consumer(
    websocket: Any, handle_message: Callable[[Any], None], message_class: Any
) -> None:
    """viser's `_message_consumer` with decoding and property checks (see the module doc)."""
    from viser import _messages

    warned = False
    while True:
        raw = await websocket.recv()
        try:
            if not isinstance(raw, bytes):
                raise TypeError("a text frame")
            message = message_class.deserialize(raw)
        except Exception as err:  # msgspec, KeyError, TypeError, ...: all the same to us
            _log(
                f"safeland: page: closing client {_peer(websocket)}: malformed message "
                f"({type(err).__name__})"
            )
            await websocket.close(1003, "malformed message")
            await websocket.recv()  # raises ConnectionClosed: viser's handler tears down
            return
        if isinstance(message, _messages.GuiUpdateMessage):
            updates = message.updates if isinstance(message.updates, dict) else {}
            extra = set(updates) - ALLOWED_CLIENT_PROPS
            if extra or not updates:
                if not warned:
                    _log(
                        f"safeland: page: client {_peer(websocket)} tried to set "
                        f"{sorted(map(str, extra)) or 'nothing'} on a control: dropped "
                        "(only values are accepted; further attempts dropped silently)"
                    )
                    warned = True
                continue
        handle_message(message)


def install(log: Callable[[str], None] | None = None) -> None:
    """Put the guard in place for every connection opened from now on (idempotent).

    Args:
        log: where the one-line notes go (default: stderr).
    """
    from viser.infra import _infra

    if log is not None:
        _state["log"] = log
    if _state["installed"]:
        return
    _infra._message_consumer = _guarded_consumer  # type: ignore[assignment]
    _state["installed"] = True


def installed() -> bool:
    """True once `install()` has run in this process."""
    return bool(_state["installed"])
