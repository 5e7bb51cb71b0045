"""Pure pieces of the page: the PIN gate, the bind-host rule, map colours, rings, snapshots."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

import numpy as np
import pytest

from safeland.core.classes import PALETTE_RGB, UNKNOWN, Cls, colorize
from safeland.core.errors import ConfigError
from safeland.core.mapping import known_bounds
from webui.app import check_bind_host, is_loopback
from webui.gate import OperatorGate, check_pin_strength, generate_pin, pin_entropy_bits
from webui.network import NetworkPolicy, default_policy, set_default_policy
from webui.scene import grid_segments, map_rgba, ring_segments


@contextmanager
def _behind_proxy() -> Iterator[None]:
    """The page behind the TLS proxy (--behind-proxy), as the CLI sets it."""
    before = default_policy()
    set_default_policy(NetworkPolicy(behind_proxy=True))
    try:
        yield
    finally:
        set_default_policy(before)


class _Clock:
    def __init__(self) -> None:
        self.t = 1000.0

    def __call__(self) -> float:
        return self.t


def test_gate_unlocks_only_with_the_pin_and_per_client() -> None:
    clock = _Clock()
    gate = OperatorGate("2468", clock=clock)
    assert not gate.try_unlock(1, "1111").ok
    assert not gate.is_unlocked(1)
    clock.t += 1.0  # the back-off after a wrong PIN
    assert gate.try_unlock(1, " 2468 ").ok
    assert gate.is_unlocked(1) and not gate.is_unlocked(2)
    gate.forget(1)
    assert not gate.is_unlocked(1)


def test_gate_backs_off_per_address_and_reconnecting_does_not_reset_it() -> None:
    # was: 3 failures locked one client id out for 60 s, and a reconnect (a new id) was free
    clock = _Clock()
    gate = OperatorGate("2468", base_backoff_s=1.0, max_backoff_s=8.0, clock=clock)
    gate.bind_address(5, "10.0.0.9")
    assert not gate.try_unlock(5, "0000").ok
    r = gate.try_unlock(5, "2468")  # the right PIN during the wait: refused, not compared
    assert not r.ok and "retry in" in r.reason and r.retry_after_s == 1.0
    gate.forget(5)  # disconnect ...
    gate.bind_address(6, "10.0.0.9")  # ... and reconnect: same address, same wait
    assert not gate.try_unlock(6, "2468").ok
    waits = []
    for _ in range(5):
        clock.t += 100.0
        waits.append(gate.try_unlock(6, "1111").retry_after_s)
    assert waits == [2.0, 4.0, 8.0, 8.0, 8.0]  # doubles, capped
    assert gate.try_unlock(7, "2468", address="10.0.0.10").ok  # another address is not affected
    clock.t += 8.0
    assert gate.try_unlock(6, "2468").ok and gate.failures_of("10.0.0.9") == 0


def test_gate_global_budget_holds_against_many_addresses() -> None:
    clock = _Clock()
    gate = OperatorGate("2468", global_per_minute=10, clock=clock)
    checked = 0
    for step in range(60 * 32):  # 32 guesses a second for a minute, from 20 addresses
        clock.t += 1 / 32
        before = gate.failures_total
        gate.try_unlock(step, f"{step:04d}"[-4:] if step % 97 else "0000", address=f"h{step % 20}")
        checked += gate.failures_total - before
    assert checked <= 10  # the issue: 20 parallel connections checked 100 PINs in 0.39 s
    r = gate.try_unlock(9999, "2468", address="operator")
    assert not r.ok and "this server" in r.reason  # the budget is global (the price of it)
    clock.t += 61.0
    assert gate.try_unlock(9999, "2468", address="operator").ok


def test_gate_raises_an_alert_every_few_failures() -> None:
    clock = _Clock()
    gate = OperatorGate("2468", alert_every=3, clock=clock)
    alerts = []
    for k in range(7):
        clock.t += 1000.0
        alerts.append(gate.try_unlock(k, "0", address="x").alert)
    assert [bool(a) for a in alerts] == [False, False, True, False, False, True, False]
    assert "6 wrong operator PINs" in alerts[5]


def test_pin_strength_beyond_loopback() -> None:
    for weak in ("1", "123456", "1234567", "11111111111111", "12121212121212", "abcdefgh"):
        with pytest.raises(ConfigError, match="40 bits"):
            check_pin_strength(weak)
    for strong in ("8215339077412", "8215-3390-7741", "correct horse battery", "Tr0ub4dor&3x"):
        check_pin_strength(strong)
    assert 39.8 < pin_entropy_bits("821533907741") < 40  # 12 digits: just short
    with pytest.raises(ConfigError, match="40 bits"):
        check_bind_host("0.0.0.0", "1")  # the issue: a PIN of 1 was accepted for 0.0.0.0
    with _behind_proxy():
        check_bind_host("0.0.0.0", "correct horse battery")
    check_bind_host("127.0.0.1", "1")  # loopback: any PIN


def test_empty_pin_unlocks_nobody() -> None:
    gate = OperatorGate("")
    assert not gate.enabled
    assert not gate.try_unlock(1, "").ok


def test_generated_pins_are_numeric_and_vary() -> None:
    pins = {generate_pin() for _ in range(20)}
    assert all(len(p) == 6 and p.isdigit() for p in pins)
    assert len(pins) > 1


@pytest.mark.parametrize("host", ["127.0.0.1", "127.0.0.2", "::1", "localhost"])
def test_loopback_hosts_need_no_pin(host: str) -> None:
    assert is_loopback(host)
    check_bind_host(host, "")


@pytest.mark.parametrize("host", ["0.0.0.0", "192.168.1.10", "::"])
def test_non_loopback_host_needs_a_pin(host: str) -> None:
    assert not is_loopback(host)
    with pytest.raises(ConfigError, match="operator-pin"):
        check_bind_host(host, "")
    with pytest.raises(ConfigError, match="40 bits"):  # was accepted: a PIN must be strong here
        check_bind_host(host, "1234")
    with pytest.raises(ConfigError, match="behind-proxy"):  # a strong PIN, but in clear text
        check_bind_host(host, "8215-3390-7741")
    with _behind_proxy():
        check_bind_host(host, "8215-3390-7741")


def test_map_rgba_exact_class_colours_north_up() -> None:
    classes = np.full((4, 3), UNKNOWN, dtype=np.uint8)
    classes[0, 0] = Cls.GRASS  # row 0 is the southmost row
    classes[3, 2] = Cls.PERSON
    rgba = map_rgba(classes)
    assert rgba.shape == (4, 3, 4)
    assert tuple(rgba[3, 0, :3]) == tuple(PALETTE_RGB[Cls.GRASS]) and rgba[3, 0, 3] == 255
    assert tuple(rgba[0, 2, :3]) == tuple(PALETTE_RGB[Cls.PERSON])
    assert rgba[1, 1, 3] == 0  # unknown is transparent


def test_map_rgba_matches_colorize_for_every_id() -> None:
    ids = np.arange(256, dtype=np.uint8).reshape(16, 16)
    rgba = map_rgba(ids)
    assert rgba.dtype == np.uint8 and rgba.flags.c_contiguous
    np.testing.assert_array_equal(rgba, colorize(ids, alpha=255)[::-1])


def test_ring_segments_are_circles_of_the_radius() -> None:
    segs = ring_segments([(10.0, -5.0), (0.0, 0.0)], 3.0, 2.0, n=32)
    assert segs.shape == (64, 2, 3)
    first = segs[:32].reshape(-1, 3)
    r = np.hypot(first[:, 0] - 10.0, first[:, 1] + 5.0)
    np.testing.assert_allclose(r, 3.0, atol=1e-4)
    assert np.all(segs[:, :, 2] == 2.0)
    assert ring_segments([], 3.0, 0.0).shape == (0, 2, 3)


def test_grid_segments_span_the_square_every_cell_in_pieces() -> None:
    segs = grid_segments(20.0, 5.0, piece_m=10.0)
    assert segs.shape == (20, 2, 3) and segs.dtype == np.float32  # 5 + 5 lines, 2 pieces each
    assert not segs[..., 2].any()
    xs, ys = segs[:10], segs[10:]
    np.testing.assert_array_equal(xs[:, 0, 0], xs[:, 1, 0])  # constant x along each piece
    np.testing.assert_array_equal(np.unique(xs[:, 0, 0]), [-10, -5, 0, 5, 10])
    np.testing.assert_array_equal(np.unique(ys[:, 0, 1]), [-10, -5, 0, 5, 10])
    for x in (-10.0, 0.0, 10.0):  # each line's pieces cover -10..10 end to end
        pieces = sorted(xs[xs[:, 0, 0] == x][:, :, 1].tolist())
        assert pieces == [[-10.0, 0.0], [0.0, 10.0]]
    length = np.linalg.norm(segs[:, 1] - segs[:, 0], axis=1)
    assert length.max() <= 10.0 and length.sum() == pytest.approx(10 * 20.0)
    assert len(grid_segments(200.0, 5.0)) == 2 * 41 * 4  # the page's grid: 50 m pieces
    with pytest.raises(ValueError, match="positive"):
        grid_segments(10.0, 0.0)


def test_known_window_covers_every_known_cell_in_whole_blocks() -> None:
    classes = np.full((100, 120), UNKNOWN, dtype=np.uint8)
    assert known_bounds(classes) is None
    classes[40, 50] = int(Cls.GRASS)
    classes[70, 90] = int(Cls.ROAD)
    r0, r1, c0, c1 = known_bounds(classes, block=16)  # type: ignore[misc]
    assert (r0, r1, c0, c1) == (32, 80, 48, 96)
    win = classes[r0:r1, c0:c1]
    assert (win != UNKNOWN).sum() == (classes != UNKNOWN).sum()  # nothing known left out
    classes[99, 119] = int(Cls.GRASS)  # at the far corner: clipped to the map, not past it
    assert known_bounds(classes, block=16) == (32, 100, 48, 120)


def test_map_layer_draws_only_the_known_window_where_it_lies() -> None:
    from types import SimpleNamespace

    import viser

    from webui.scene import SceneLayers

    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    try:
        layers = SceneLayers(server)
        classes = np.full((400, 400), UNKNOWN, dtype=np.uint8)
        classes[100:140, 200:232] = int(Cls.GRASS)  # rows 100..139 (y), columns 200..231 (x)
        snap = SimpleNamespace(
            map_classes=classes, map_cell_m=0.25, map_origin_xy_m=(-50.0, -20.0), z_ground_m=1.0
        )
        layers._draw_map(snap)  # type: ignore[arg-type]
        m = layers.map
        assert m is not None and m.visible
        # window rows 96..160, columns 192..256 (32-cell blocks): 16 m x 16 m
        assert (m.render_width, m.render_height) == (16.0, 16.0)
        np.testing.assert_allclose(m.position, (-50 + 224 * 0.25, -20 + 128 * 0.25, 1.02))
        np.testing.assert_array_equal(m.image, map_rgba(classes[96:160, 192:256]))
        classes2 = classes.copy()
        classes2[300, 10] = int(Cls.ROAD)  # the window grows: rows 96..320, columns 0..256
        layers._draw_map(SimpleNamespace(**{**vars(snap), "map_classes": classes2}))  # type: ignore[arg-type]
        assert (m.render_width, m.render_height) == (64.0, 56.0)
        np.testing.assert_allclose(m.position[:2], (-50 + 128 * 0.25, -20 + 208 * 0.25))
        layers._draw_map(
            SimpleNamespace(**{**vars(snap), "map_classes": np.full_like(classes, UNKNOWN)})  # type: ignore[arg-type]
        )
        assert not m.visible  # nothing known: nothing drawn
    finally:
        server.stop()
