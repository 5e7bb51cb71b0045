"""The operator PIN gate: which browser clients may command the vehicle.

viser has no authentication and runs the callback of any element a client names, so the gate is
checked by the session on every operator command, by client id, not by what the page shows.
"""

from __future__ import annotations

import hmac
import secrets
import threading
import time
from dataclasses import dataclass

__all__ = ["OperatorGate", "UnlockResult", "generate_pin"]


def generate_pin(digits: int = 6) -> str:
    """A random numeric PIN for a local demo started without one."""
    return "".join(str(secrets.randbelow(10)) for _ in range(digits))


@dataclass(frozen=True, slots=True)
class UnlockResult:
    """Outcome of one unlock attempt."""

    ok: bool
    reason: str


class OperatorGate:
    """PIN check with per-client state and a lock-out after repeated failures.

    Args:
        pin: the operator PIN; an empty PIN unlocks nobody.
        max_failures: failed attempts before a client is locked out.
        lockout_s: how long a locked-out client must wait.
    """

    def __init__(self, pin: str, *, max_failures: int = 5, lockout_s: float = 30.0) -> None:
        self._pin = pin
        self._unlocked: set[int] = set()
        self._failures: dict[int, int] = {}
        self._locked_until: dict[int, float] = {}
        self._lock = threading.Lock()
        self.max_failures = max_failures
        self.lockout_s = lockout_s

    @property
    def enabled(self) -> bool:
        """False when no PIN is set (operator control impossible)."""
        return bool(self._pin)

    def try_unlock(self, client_id: int, pin: str) -> UnlockResult:
        """Check a PIN typed by one client; compares in constant time."""
        now = time.monotonic()
        with self._lock:
            if not self._pin:
                return UnlockResult(False, "no operator PIN configured")
            if self._locked_until.get(client_id, 0.0) > now:
                return UnlockResult(False, "too many wrong PINs; wait and retry")
            if hmac.compare_digest(pin.strip().encode(), self._pin.encode()):
                self._unlocked.add(client_id)
                self._failures.pop(client_id, None)
                return UnlockResult(True, "unlocked")
            n = self._failures.get(client_id, 0) + 1
            self._failures[client_id] = n
            if n >= self.max_failures:
                self._locked_until[client_id] = now + self.lockout_s
                self._failures[client_id] = 0
            return UnlockResult(False, "wrong PIN")

    def is_unlocked(self, client_id: int) -> bool:
        """True when this client entered the PIN (and has not disconnected since)."""
        with self._lock:
            return client_id in self._unlocked

    def forget(self, client_id: int) -> None:
        """Drop a client's state (on disconnect; a reconnect is a new client)."""
        with self._lock:
            self._unlocked.discard(client_id)
            self._failures.pop(client_id, None)
            self._locked_until.pop(client_id, None)

    def unlocked_clients(self) -> frozenset[int]:
        """Clients currently unlocked."""
        with self._lock:
            return frozenset(self._unlocked)
