"""Watchdogs and operator commands, ticking a pipeline with the tree by hand."""

from __future__ import annotations

import math

import numpy as np
import py_trees
import pytest

from safeland.behavior.tree import LandingTree
from safeland.core.camera import PinholeCamera
from safeland.core.decision import CommandKind, Decision, Phase
from safeland.core.geometry import T_body_cam_nadir, make_T
from safeland.core.operator import Abort, ClearOverride, Pause, Resume, SelectSpot
from safeland.core.pipeline import Frame, LandingPipeline
from safeland.segmentation.truth import TruthSegmenter
from safeland.sim.render import render_classes

from .scenes import F1, F2, TWO_FIELDS, field_world

S = 1_000_000_000


class Harness:
    """A pipeline with a LandingTree over a hand-made world; frames rendered from a pose."""

    def __init__(self) -> None:
        self.world = field_world(TWO_FIELDS)
        self.camera = PinholeCamera.from_hfov(640, 480, 60.0)
        self.tree = LandingTree()
        self.pipe = LandingPipeline(segmenter=TruthSegmenter(), behavior=self.tree)

    def frame(self, t_s: float, xyz: tuple[float, float, float], people=None) -> Decision:
        T = make_T(np.eye(3), xyz)
        truth = render_classes(self.world, self.camera, T @ T_body_cam_nadir(), people)
        f = Frame(
            stamp_ns=int(t_s * S),
            camera=self.camera,
            T_world_body=T,
            agl_m=xyz[2],
            truth_classes=truth,
        )
        return self.pipe.step(f)

    def tick(self, t_s: float, xyz: tuple[float, float, float], agl: float | None = None):
        return self.pipe.tick(int(t_s * S), make_T(np.eye(3), xyz), xyz[2] if agl is None else agl)


def ops(d: Decision) -> list:
    return [e for e in d.events if e.kind == "operator"]


def test_stale_perception_holds_and_recovers() -> None:
    h = Harness()
    d = h.frame(0.0, (0.0, 0.0, 40.0))
    assert d.phase is Phase.APPROACH
    d = h.tick(0.9, (1.0, 0.0, 40.0))
    assert d.phase is Phase.APPROACH and d.command.kind is CommandKind.SETPOINT
    d = h.tick(1.05, (1.0, 0.0, 40.0))
    assert d.phase is Phase.FAILSAFE_HOLD and d.command.kind is CommandKind.HOLD
    assert [e.kind for e in d.events] == ["watchdog"] and "stale" in d.events[0].reason
    d = h.tick(2.0, (1.0, 0.0, 40.0))
    assert d.phase is Phase.FAILSAFE_HOLD and d.events == ()
    d = h.frame(2.1, (1.0, 0.0, 40.0))
    assert d.phase is Phase.APPROACH and d.command.kind is CommandKind.SETPOINT
    assert any(e.kind == "watchdog" and e.reason == "cleared" for e in d.events)


def test_stale_perception_while_descending_never_descends_blind() -> None:
    h = Harness()
    h.frame(0.0, (F1[0], F1[1], 20.0))
    d = h.frame(0.1, (F1[0], F1[1], 20.0))
    assert d.phase is Phase.DESCEND and d.command.z_m < 20.0
    for k in range(1, 30):
        d = h.tick(0.1 + 0.05 * k, (F1[0], F1[1], 20.0 - 0.1 * k))
        if d.phase is Phase.FAILSAFE_HOLD:
            break
    assert d.phase is Phase.FAILSAFE_HOLD and d.command.kind is CommandKind.HOLD
    assert (d.stamp_ns / S) - 0.1 <= 1.0 + 0.05 + 1e-9


@pytest.mark.parametrize("agl", [math.nan, -1.0, 0.0])
def test_invalid_agl_holds(agl: float) -> None:
    h = Harness()
    h.frame(0.0, (0.0, 0.0, 40.0))
    d = h.tick(0.05, (0.0, 0.0, 40.0), agl=agl)
    assert d.phase is Phase.FAILSAFE_HOLD and d.command.kind is CommandKind.HOLD
    assert "AGL invalid" in d.events[0].reason
    d = h.tick(0.1, (0.0, 0.0, 40.0))
    assert d.phase is Phase.APPROACH


def test_invalid_pose_holds() -> None:
    h = Harness()
    h.frame(0.0, (0.0, 0.0, 40.0))
    T = make_T(np.eye(3), (0.0, 0.0, 40.0))
    T[0, 0] = math.nan
    d = h.pipe.tick(int(0.05 * S), T, 40.0)
    assert d.phase is Phase.FAILSAFE_HOLD and "pose invalid" in d.events[0].reason
    # a frame with a NaN pose is not mapped and keeps the hold
    f = Frame(
        stamp_ns=int(0.1 * S),
        camera=h.camera,
        T_world_body=T,
        agl_m=40.0,
        truth_classes=np.full((480, 640), 4, np.uint8),
    )
    d = h.pipe.step(f)
    assert d.phase is Phase.FAILSAFE_HOLD and not d.perceived


def test_operator_abort_climbs_and_holds_then_resume_searches() -> None:
    h = Harness()
    d = h.frame(0.0, (F1[0], F1[1], 14.0))  # below the search altitude: climbs first
    assert d.phase is Phase.SEARCH and d.command.z_m == pytest.approx(15.0)
    d = h.frame(0.1, (F1[0], F1[1], 20.0))
    assert d.phase in (Phase.APPROACH, Phase.DESCEND) and d.selected is not None
    h.tree.submit(Abort(client_id="ui-1", stamp_ns=1))
    d = h.tick(0.15, (F1[0], F1[1], 13.0))
    op = ops(d)
    assert op and op[0].data["accepted"] and op[0].data["client_id"] == "ui-1"
    assert any(e.kind == "abort" and e.data["source"] == "operator" for e in d.events)
    assert d.phase is Phase.OPERATOR_HOLD and d.selected is None
    # climb to the search altitude and hold there
    assert d.command.kind is CommandKind.SETPOINT and d.command.z_m == pytest.approx(15.0)
    d = h.frame(0.2, (F1[0], F1[1], 15.0))
    assert d.phase is Phase.OPERATOR_HOLD and d.command.z_m == pytest.approx(15.0)
    h.tree.submit(Resume())
    d = h.frame(0.3, (F1[0], F1[1], 15.0))
    assert ops(d)[0].data["accepted"]
    # the aborted spot is rejected and F2 is out of view: it searches along its heading
    assert d.candidates and d.phase is Phase.SEARCH and d.selected is None


def test_operator_pause_and_resume() -> None:
    h = Harness()
    h.frame(0.0, (0.0, 0.0, 40.0))
    h.tree.submit(Pause(client_id=7))
    d = h.tick(0.05, (0.5, 0.0, 40.0))
    assert ops(d)[0].data["accepted"] and d.phase is Phase.OPERATOR_HOLD
    assert d.command.kind is CommandKind.HOLD
    h.tree.submit(Pause(client_id=7))
    d = h.frame(0.1, (0.5, 0.0, 40.0))
    assert not ops(d)[0].data["accepted"] and "already" in ops(d)[0].reason
    h.tree.submit(Resume())
    d = h.tick(0.15, (0.5, 0.0, 40.0))
    assert ops(d)[0].data["accepted"] and d.phase is Phase.APPROACH
    h.tree.submit(Resume())
    d = h.tick(0.2, (0.5, 0.0, 40.0))
    assert not ops(d)[0].data["accepted"] and ops(d)[0].reason == "nothing to resume"


def test_operator_select_spot_is_validated() -> None:
    h = Harness()
    h.frame(0.0, (0.0, 0.0, 40.0))
    h.frame(0.1, (0.0, 0.0, 40.0))
    cases = [
        (SelectSpot(0.0, 10.0), False, "unsafe ground"),  # road
        (SelectSpot(500.0, 0.0), False, "outside the map"),
        (SelectSpot(0.0, 40.0), False, "not observed"),  # in the map, out of view
        (SelectSpot(F2[0], F2[1]), True, "accepted"),
    ]
    t = 0.1
    for cmd, ok, why in cases:
        t += 0.05
        h.tree.submit(cmd)
        d = h.tick(t, (0.0, 0.0, 40.0))
        op = ops(d)[0]
        assert op.data["accepted"] is ok, (cmd, op.reason)
        assert why in op.reason
    assert d.phase is Phase.APPROACH and d.selected is not None
    assert (d.selected.x_m, d.selected.y_m) == F2
    assert any(e.kind == "spot_selected" and e.data["source"] == "operator" for e in d.events)
    assert d.command.x_m == F2[0]
    # a person on the operator's spot: the spot is validated like any other, the tree aborts
    d = h.frame(t + 0.05, (0.0, 0.0, 40.0), people=np.array([F2]))
    assert any(e.kind == "abort" for e in d.events)
    h.tree.submit(ClearOverride())
    d = h.tick(t + 0.1, (0.0, 0.0, 40.0))
    assert not ops(d)[0].data["accepted"]


def test_operator_clear_override_returns_to_automatic_choice() -> None:
    h = Harness()
    h.frame(0.0, (0.0, 0.0, 40.0))
    h.tree.submit(SelectSpot(F2[0], F2[1]))
    d = h.frame(0.1, (0.0, 0.0, 40.0))
    assert d.selected is not None and d.selected.x_m == F2[0]
    h.tree.submit(ClearOverride())
    d = h.frame(0.2, (0.0, 0.0, 40.0))
    assert ops(d)[0].data["accepted"]
    assert d.selected is not None and math.hypot(d.selected.x_m - F1[0], d.selected.y_m) < 1.0


def test_trees_share_no_state() -> None:
    a, b = Harness(), Harness()
    assert a.tree.namespace != b.tree.namespace
    a.frame(0.0, (0.0, 0.0, 40.0))
    a.tree.submit(Pause())
    a.tick(0.05, (0.0, 0.0, 40.0))
    assert a.tree.state.op_pause and not b.tree.state.op_pause
    assert b.tree.state.phase is Phase.SEARCH and b.tree.state.spot is None
    # the memory is several keys under the tree's namespace; every behaviour has a client
    board = py_trees.blackboard.Blackboard
    storage, clients = board.storage, board.clients
    keys_a = [k for k in storage if k.startswith(a.tree.namespace + "/")]
    keys_b = [k for k in storage if k.startswith(b.tree.namespace + "/")]
    assert a.tree.namespace + "/target" in keys_a and a.tree.namespace + "/pause" in keys_a
    assert len(keys_a) == len(keys_b) >= 10
    n_clients = len(clients)
    a.tree.close()
    assert not [k for k in storage if k.startswith(a.tree.namespace + "/")]
    assert len(clients) < n_clients - 20  # the behaviours' clients went with it
    assert all(k in storage for k in keys_b)
    d = b.frame(0.0, (0.0, 0.0, 40.0))  # b still works
    assert d.phase is Phase.APPROACH


def test_search_flies_a_square_spiral_when_nothing_is_in_view() -> None:
    h = Harness()
    h.world = field_world([])  # all road: no spot anywhere
    pos = (0.0, 0.0, 30.0)
    dirs = []
    for k in range(40):
        d = h.frame(0.1 * k, pos)
        assert d.phase is Phase.SEARCH and d.command.kind is CommandKind.SETPOINT
        assert d.command.z_m == pytest.approx(30.0)  # searches at its altitude (>= 15 m)
        dx, dy = d.command.x_m - pos[0], d.command.y_m - pos[1]
        dirs.append(round(math.degrees(math.atan2(dy, dx))) % 360)
        pos = (d.command.x_m, d.command.y_m, 30.0)  # the vehicle follows the carrot
    turns = [b for a, b in zip(dirs, dirs[1:]) if a != b]
    assert turns[:3] == [90, 180, 270]  # legs of 20, 20, 40 m, turning left
    assert max(math.hypot(*pos[:2]), 0) < 60.0
