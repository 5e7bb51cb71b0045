"""The operator PIN gate: which browser clients may command the vehicle.

viser has no authentication and runs the callback of any element a client names, so the gate is
checked by the session on every operator command, by client id, not by what the page shows.

Guessing is throttled where reconnecting cannot reset it: failures are counted per remote
address (a reconnect is a new client id, never a new address) and for the whole server. Each
address waits `base_backoff_s * 2**(failures - 1)` (up to `max_backoff_s`) after a wrong PIN, and
the server as a whole accepts at most `global_per_minute` wrong PINs in any 60 s, however many
addresses they come from; while either waits, an attempt is refused without looking at the PIN.
Every `alert_every` failures server-wide the result carries an alert for the event log and the
recording. Beyond loopback the PIN must be at least 8 characters with 40 bits of entropy
(`check_pin_strength`).
"""

from __future__ import annotations

import hmac
import math
import secrets
import string
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

from safeland.core.errors import ConfigError

__all__ = [
    "OperatorGate",
    "UnlockResult",
    "check_pin_strength",
    "generate_pin",
    "pin_entropy_bits",
]

#: a PIN for a page served beyond loopback needs this many characters and bits
MIN_REMOTE_PIN_CHARS = 8
MIN_REMOTE_PIN_BITS = 40.0


def generate_pin(digits: int = 6) -> str:
    """A random numeric PIN for a local demo started without one."""
    return "".join(str(secrets.randbelow(10)) for _ in range(digits))


def pin_entropy_bits(pin: str) -> float:
    """A conservative entropy estimate: log2(alphabet) per character, counting at most two
    characters per distinct one (so `11111111` or `12121212` score as two or four characters).

    The alphabet is the union of the classes used: digits (10), lower (26), upper (26), others
    (33, printable ASCII punctuation and space; any non-ASCII character counts as "other")."""
    if not pin:
        return 0.0
    pool = 0
    if any(c in string.digits for c in pin):
        pool += 10
    if any(c in string.ascii_lowercase for c in pin):
        pool += 26
    if any(c in string.ascii_uppercase for c in pin):
        pool += 26
    if any(not (c in string.ascii_letters or c in string.digits) for c in pin):
        pool += 33
    effective = min(len(pin), 2 * len(set(pin)))
    return effective * math.log2(pool)


def check_pin_strength(pin: str, *, what: str = "--operator-pin") -> None:
    """Refuse a PIN too weak to guard a page served beyond this machine.

    Raises:
        ConfigError: fewer than 8 characters or under 40 bits (see `pin_entropy_bits`).
    """
    bits = pin_entropy_bits(pin)
    if len(pin) < MIN_REMOTE_PIN_CHARS or bits < MIN_REMOTE_PIN_BITS:
        raise ConfigError(
            f"{what}: a page served beyond this machine needs a PIN or passphrase of at least "
            f"{MIN_REMOTE_PIN_CHARS} characters and {MIN_REMOTE_PIN_BITS:.0f} bits of entropy "
            f"(this one: {len(pin)} characters, about {bits:.0f} bits; e.g. 13 random digits "
            "or four random words)"
        )


@dataclass(frozen=True, slots=True)
class UnlockResult:
    """Outcome of one unlock attempt.

    Attributes:
        ok: the PIN was right (and checked).
        reason: one line for the client and the log.
        retry_after_s: seconds before this address may try again (0 when it may now).
        alert: non-empty when repeated failures call for an alert in every viewer's log.
    """

    ok: bool
    reason: str
    retry_after_s: float = 0.0
    alert: str = ""


@dataclass(slots=True)
class _AddressState:
    failures: int = 0
    next_try: float = 0.0


class OperatorGate:
    """PIN check, per-client unlock state, back-off per remote address and server-wide.

    Args:
        pin: the operator PIN; an empty PIN unlocks nobody.
        base_backoff_s: wait after an address's first wrong PIN; doubles with each further one.
        max_backoff_s: the longest wait for one address.
        global_per_minute: wrong PINs the whole server accepts in any 60 s.
        alert_every: an alert every this many wrong PINs server-wide.
        clock: monotonic seconds (tests pass a fake one).
    """

    def __init__(
        self,
        pin: str,
        *,
        base_backoff_s: float = 1.0,
        max_backoff_s: float = 300.0,
        global_per_minute: int = 10,
        alert_every: int = 5,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if not (base_backoff_s > 0 and max_backoff_s >= base_backoff_s):
            raise ValueError("OperatorGate: need 0 < base_backoff_s <= max_backoff_s")
        if global_per_minute < 1 or alert_every < 1:
            raise ValueError("OperatorGate: global_per_minute and alert_every must be >= 1")
        self._pin = pin
        self._unlocked: set[int] = set()
        self._address_of: dict[int, str] = {}
        self._addresses: dict[str, _AddressState] = {}
        self._recent_failures: deque[float] = deque()
        self._lock = threading.Lock()
        self._clock = clock
        self.base_backoff_s = base_backoff_s
        self.max_backoff_s = max_backoff_s
        self.global_per_minute = global_per_minute
        self.alert_every = alert_every
        #: wrong PINs since start, server-wide; attempts refused unchecked while waiting
        self.failures_total = 0
        self.throttled_total = 0

    @property
    def enabled(self) -> bool:
        """False when no PIN is set (operator control impossible)."""
        return bool(self._pin)

    def check_remote_strength(self) -> None:
        """Refuse to serve beyond loopback with a weak PIN (see `check_pin_strength`)."""
        if self._pin:
            check_pin_strength(self._pin)

    def bind_address(self, client_id: int, address: str) -> None:
        """Tie a client to its remote address (on connect); its attempts count there."""
        with self._lock:
            self._address_of[client_id] = address

    def _key(self, client_id: int, address: str | None) -> str:
        if address:
            return address
        return self._address_of.get(client_id) or f"client:{client_id}"

    def try_unlock(self, client_id: int, pin: str, *, address: str | None = None) -> UnlockResult:
        """Check a PIN typed by one client; compares in constant time.

        Args:
            client_id: the viser client.
            pin: what it typed.
            address: its remote address (else the one bound on connect, else the client id).
        """
        with self._lock:
            now = self._clock()
            if not self._pin:
                return UnlockResult(False, "no operator PIN configured")
            key = self._key(client_id, address)
            st = self._addresses.setdefault(key, _AddressState())
            window = self._recent_failures
            while window and now - window[0] >= 60.0:
                window.popleft()
            if st.next_try > now:
                self.throttled_total += 1
                wait = st.next_try - now
                return UnlockResult(False, f"too many wrong PINs; retry in {wait:.0f} s", wait)
            if len(window) >= self.global_per_minute:
                self.throttled_total += 1
                wait = 60.0 - (now - window[0])
                return UnlockResult(
                    False, f"too many wrong PINs on this server; retry in {wait:.0f} s", wait
                )
            if hmac.compare_digest(pin.strip().encode(), self._pin.encode()):
                self._unlocked.add(client_id)
                st.failures = 0
                st.next_try = 0.0
                return UnlockResult(True, "unlocked")
            st.failures += 1
            wait = min(self.max_backoff_s, self.base_backoff_s * 2.0 ** (st.failures - 1))
            st.next_try = now + wait
            window.append(now)
            self.failures_total += 1
            alert = ""
            if self.failures_total % self.alert_every == 0:
                alert = (
                    f"{self.failures_total} wrong operator PINs so far "
                    f"({st.failures} from {key}, {len(window)} in the last minute)"
                )
            return UnlockResult(False, f"wrong PIN; retry in {wait:.0f} s", wait, alert)

    def is_unlocked(self, client_id: int) -> bool:
        """True when this client entered the PIN (and has not disconnected since)."""
        with self._lock:
            return client_id in self._unlocked

    def forget(self, client_id: int) -> None:
        """Drop a client's unlock (on disconnect). Its address keeps its failures and wait."""
        with self._lock:
            self._unlocked.discard(client_id)
            self._address_of.pop(client_id, None)

    def unlocked_clients(self) -> frozenset[int]:
        """Clients currently unlocked."""
        with self._lock:
            return frozenset(self._unlocked)

    def failures_of(self, address: str) -> int:
        """Consecutive wrong PINs from one address (0 after a right one)."""
        with self._lock:
            st = self._addresses.get(address)
            return 0 if st is None else st.failures
