"""Pure pieces of the page: the PIN gate, the bind-host rule, map colours, rings, snapshots."""

from __future__ import annotations

import numpy as np
import pytest

from safeland.core.classes import PALETTE_RGB, UNKNOWN, Cls, colorize
from safeland.core.errors import ConfigError
from safeland.core.mapping import known_bounds
from webui.app import check_bind_host, is_loopback
from webui.gate import OperatorGate, generate_pin
from webui.scene import grid_segments, map_rgba, ring_segments


def test_gate_unlocks_only_with_the_pin_and_per_client() -> None:
    gate = OperatorGate("2468")
    assert not gate.try_unlock(1, "1111").ok
    assert not gate.is_unlocked(1)
    assert gate.try_unlock(1, " 2468 ").ok
    assert gate.is_unlocked(1) and not gate.is_unlocked(2)
    gate.forget(1)
    assert not gate.is_unlocked(1)


def test_gate_locks_out_after_repeated_failures() -> None:
    gate = OperatorGate("2468", max_failures=3, lockout_s=60.0)
    for _ in range(3):
        assert not gate.try_unlock(5, "0000").ok
    r = gate.try_unlock(5, "2468")
    assert not r.ok and "too many" in r.reason
    assert gate.try_unlock(6, "2468").ok  # another client is not affected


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
    check_bind_host(host, "1234")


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
