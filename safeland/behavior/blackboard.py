"""A py_trees blackboard client whose keys are resolved once, not on every access.

py_trees' `Client.__getattr__` / `__setattr__` work out a key's absolute name, check it against
the client's read / write / exclusive registrations and look up its remapping on every access;
the landing tree's behaviours read and write their keys some 40 times a tick. `KeyClient` checks
the same registrations and reads and writes the same `Blackboard.storage` entries, but caches
each key's resolution on its first use (the cache is dropped whenever a key is registered or
unregistered). An access that is not allowed, or of a key not yet set, goes to py_trees, which
raises its own error; with py_trees' activity stream on, every access goes through py_trees so
that it is recorded.
"""

from __future__ import annotations

from typing import Any

import py_trees
from py_trees.blackboard import Blackboard
from py_trees.common import Access

__all__ = ["KeyClient", "attach_key_client"]


class KeyClient(py_trees.blackboard.Client):
    """`py_trees.blackboard.Client` with each key's access resolved once (module docstring)."""

    def __init__(self, *, name: str | None = None, namespace: str | None = None) -> None:
        super().__init__(name=name, namespace=namespace)
        object.__setattr__(self, "_reads", {})
        object.__setattr__(self, "_writes", {})

    def _resolve(self, name: str, *, write: bool) -> str | None:
        """The storage key of `name` when this client may read (or write) it, else None."""
        get = super().__getattribute__
        key = Blackboard.absolute_name(get("namespace"), name)
        allowed = key in get("write") or key in get("exclusive")
        if not write:
            allowed = allowed or key in get("read")
        if not allowed:
            return None
        remapped: str = get("remappings")[key]
        get("_writes" if write else "_reads")[name] = remapped
        return remapped

    def __getattr__(self, name: str) -> Any:
        cache = object.__getattribute__(self, "__dict__").get("_reads")
        if cache is not None and Blackboard.activity_stream is None:
            key = cache.get(name) or self._resolve(name, write=False)
            if key is not None and key in Blackboard.storage:
                return Blackboard.storage[key]
        return super().__getattr__(name)

    def __setattr__(self, name: str, value: Any) -> None:
        cache = object.__getattribute__(self, "__dict__").get("_writes")
        if cache is not None and Blackboard.activity_stream is None:
            key = cache.get(name) or self._resolve(name, write=True)
            if key is not None:
                Blackboard.storage[key] = value
                return
        super().__setattr__(name, value)

    def _forget(self) -> None:
        d = object.__getattribute__(self, "__dict__")
        for cache in ("_reads", "_writes"):
            if cache in d:
                d[cache].clear()

    def register_key(
        self, key: str, access: Access, required: bool = False, remap_to: str | None = None
    ) -> None:
        super().register_key(key=key, access=access, required=required, remap_to=remap_to)
        self._forget()

    def unregister_key(
        self, key: str, clear: bool = True, update_namespace_cache: bool = True
    ) -> None:
        super().unregister_key(key=key, clear=clear, update_namespace_cache=update_namespace_cache)
        self._forget()

    def unregister(self, clear: bool = True) -> None:
        super().unregister(clear=clear)
        self._forget()


def attach_key_client(
    behaviour: py_trees.behaviour.Behaviour, *, name: str, namespace: str
) -> KeyClient:
    """`behaviour.attach_blackboard_client(name, namespace)` with a `KeyClient`."""
    client = KeyClient(name=name, namespace=namespace)
    behaviour.blackboards.append(client)
    return client
