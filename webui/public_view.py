"""What a viewer without the operator PIN is sent when the page can be reached from a network.

viser broadcasts every shared element (scene, map, camera, panels) to every connection, so hiding
an element in the page would still send its data. `install()` replaces viser's per-connection
sender with one that, for the shared (broadcast) stream only, asks the connection's `PublicView`
what that client may receive and drops the rest before it is serialised:

- ``full``: everything (as on loopback, and for a client that has unlocked);
- ``status``: the phase panel and the operator PIN box; no scene (3D view, positions, people,
  trajectory), no camera, no map, no plots, no event log;
- ``none``: the operator PIN box only.

A client's own elements (its PIN box, its controls) are sent as they are. When a client unlocks,
its sender first sends it the current state of everything it was not sent (viser keeps the
newest message of each element), then goes on with the full stream, in order.

The view is looked up per websocket: `webui.network.serving(..., view=...)` registers each
connection of that server with its view before viser's handler starts.
"""

from __future__ import annotations

import asyncio
import contextlib
import threading
import weakref
from collections.abc import AsyncIterator, Callable, Sequence
from typing import Any

from safeland.core.errors import ConfigError

__all__ = [
    "PUBLIC_VIEWS",
    "PublicView",
    "allows",
    "check_public_view",
    "install",
    "register_connection",
]

#: the choices of --public-view, widest first
PUBLIC_VIEWS = ("full", "status", "none")
_RANK = {"none": 0, "status": 1, "full": 2}
#: broadcast messages that carry no flight data (layout, theme, the end-of-backlog marker)
_HARMLESS = frozenset(
    {
        "ThemeConfigurationMessage",
        "ReplayDoneMessage",
        "ResetGuiMessage",
        "SetGuiPanelLabelMessage",
        "GuiSetPanelPositionMessage",
        "GuiSetPanelWidthMessage",
        "GuiSetPanelHeightMessage",
        "GuiSetPanelCollapsedMessage",
    }
)
#: how often a waiting sender looks whether its client's view has widened (unlock)
_POLL_S = 0.1

_views: weakref.WeakKeyDictionary[Any, PublicView] = weakref.WeakKeyDictionary()
_state: dict[str, Any] = {"installed": False}


def check_public_view(value: str) -> str:
    """The --public-view choice, or one line naming the choices.

    Raises:
        ConfigError: not one of `PUBLIC_VIEWS`.
    """
    if value not in PUBLIC_VIEWS:
        raise ConfigError(f"--public-view: one of {', '.join(PUBLIC_VIEWS)}, got {value!r}")
    return value


class PublicView:
    """Which shared elements each client of one page may receive.

    Args:
        level_of: the client's view ("full", "status" or "none"), asked before each window.
    """

    def __init__(self, level_of: Callable[[int], str]) -> None:
        self.level_of = level_of
        #: element uuids sent at "status" and at "none" (set by the page once it is built)
        self.uuids: dict[str, frozenset[str]] = {"status": frozenset(), "none": frozenset()}
        self._ready = threading.Event()

    def publish(self, *, status: set[str], none: set[str]) -> None:
        """Set the elements each restricted view gets; senders wait for this before sending."""
        self.uuids = {"status": frozenset(status | none), "none": frozenset(none)}
        self._ready.set()

    @property
    def ready(self) -> bool:
        return self._ready.is_set()


def allows(view: PublicView, level: str, message: Any) -> bool:
    """Whether a broadcast `message` may go to a client at `level`."""
    if level == "full":
        return True
    kind = getattr(message, "entity_type", None)
    if kind == "gui":
        return str(getattr(message, "uuid", "")) in view.uuids.get(level, frozenset())
    if kind is not None:  # scene nodes and their updates: positions, map, people
        return False
    return type(message).__name__ in _HARMLESS


def register_connection(connection: Any, view: PublicView) -> None:
    """Make `view` decide what this websocket connection is sent (called before viser's
    handler runs for it)."""
    _views[connection] = view


class _FilteredBuffer:
    """Looks like viser's broadcast buffer to its sender; yields only what the view allows."""

    def __init__(self, buffer: Any, view: PublicView) -> None:
        self._buffer = buffer
        self._view = view

    @property
    def done(self) -> bool:
        return bool(self._buffer.done)

    def window_generator(
        self, client_id: int, backlog_done_message: Any = None
    ) -> AsyncIterator[Sequence[Any]]:
        inner = self._buffer.window_generator(client_id, backlog_done_message=backlog_done_message)
        return self._windows(inner, client_id)

    def _catch_up(self, client_id: int, old: str, new: str) -> list[Any]:
        """The current state of what `old` held back and `new` allows, up to what was sent."""
        buf = self._buffer
        cursor = buf.generator_cursors.get(client_id, -1)
        with buf.buffer_lock:
            items = [(i, m) for i, m in buf.message_from_id.items() if i <= cursor]
        items.sort(key=lambda im: im[0])
        view = self._view
        return [
            m
            for _, m in items
            if getattr(m, "excluded_self_client", None) != client_id
            and not allows(view, old, m)
            and allows(view, new, m)
        ]

    async def _windows(self, inner: Any, client_id: int) -> AsyncIterator[Sequence[Any]]:
        view = self._view
        while not view.ready:  # the page is still being built: its elements are not known yet
            await asyncio.sleep(0.02)
        level = view.level_of(client_id)

        async def next_window() -> Sequence[Any] | None:
            try:
                return await inner.__anext__()  # type: ignore[no-any-return]
            except StopAsyncIteration:
                return None

        pending: asyncio.Task[Sequence[Any] | None] | None = None
        try:
            while True:
                if pending is None:
                    pending = asyncio.ensure_future(next_window())
                await asyncio.wait({pending}, timeout=None if level == "full" else _POLL_S)
                out: list[Any] = []
                now = view.level_of(client_id)
                if _RANK[now] > _RANK[level]:
                    out += self._catch_up(client_id, level, now)
                level = now
                if pending.done():
                    window = pending.result()
                    pending = None
                    if window is None:
                        if out:
                            yield out
                        return
                    out += [m for m in window if allows(view, level, m)]
                if out:
                    yield out
        finally:
            if pending is not None:
                pending.cancel()
                with contextlib.suppress(asyncio.CancelledError, Exception):
                    await pending
            with contextlib.suppress(RuntimeError):
                await inner.aclose()


def install() -> None:
    """Put the filtering sender in place for every connection opened from now on (idempotent).
    Connections without a registered view are sent everything, as viser does."""
    from viser.infra import _infra

    if _state["installed"]:
        return
    original = _infra._message_producer

    async def producer(
        websocket: Any, buffer: Any, client_id: int, backlog_done_message: Any = None
    ) -> None:
        view = _views.get(websocket)
        if view is not None and getattr(buffer, "persistent_messages", False):
            buffer = _FilteredBuffer(buffer, view)
        await original(websocket, buffer, client_id, backlog_done_message=backlog_done_message)

    _infra._message_producer = producer  # type: ignore[assignment]
    _state["installed"] = True
