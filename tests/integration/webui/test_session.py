"""The session thread with the real closed loop: rate, gating of operator commands, recording."""

from __future__ import annotations

import time
from pathlib import Path

import pytest

from safeland.core.config import SafelandConfig
from webui.demo import demo_choices, loop_factory
from webui.gate import OperatorGate
from webui.operator_cmds import Abort, SelectSpot
from webui.session import DemoSettings, NewLanding, OperatorRequest, Session


def wait_for(cond, timeout_s: float, what: str) -> None:  # type: ignore[no-untyped-def]
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        if cond():
            return
        time.sleep(0.05)
    pytest.fail(f"timed out waiting for {what}")


@pytest.fixture
def session() -> Session:
    cfg = SafelandConfig()
    s = Session(
        loop_factory(cfg),
        DemoSettings(scene=demo_choices()["scene"][0], people=2),
        config=cfg,
        gate=OperatorGate("1357"),
        perception_hz=10.0,
    )
    s.start()
    yield s  # type: ignore[misc]
    s.stop()


def test_snapshots_flow_and_commands_are_gated(session: Session) -> None:
    wait_for(lambda: (session.latest() or None) is not None, 30, "a first snapshot")
    s0 = session.latest()
    assert s0 is not None and s0.map_classes is not None
    # a client that has not unlocked is refused, and the refusal is logged
    session.commands.put(OperatorRequest(7, Abort(client_id=7, stamp_ns=0)))
    wait_for(lambda: any(x.kind == "refused" for x in session.operator_log), 10, "refusal")
    refused = [x for x in session.operator_log if x.kind == "refused"][0]
    assert refused.data == {"client": 7, "command": "Abort"}
    # after unlocking, the same command reaches the tree and it answers
    assert session.gate.try_unlock(7, "1357").ok
    session.commands.put(OperatorRequest(7, SelectSpot(x_m=1.0, y_m=2.0, client_id=7, stamp_ns=0)))
    wait_for(
        lambda: any(x.kind == "operator" for x in session.operator_log), 10, "accepted command"
    )

    def tree_answered() -> bool:
        snap = session.latest()
        return snap is not None and any(
            line.kind == "operator" and line.text.startswith("operator:") for line in snap.log
        )

    wait_for(tree_answered, 10, "the tree's answer")
    seqs = [session.latest().seq]  # type: ignore[union-attr]
    time.sleep(1.0)
    seqs.append(session.latest().seq)  # type: ignore[union-attr]
    assert seqs[1] > seqs[0], "the session stopped publishing"


def test_new_landing_restarts_the_loop(session: Session) -> None:
    wait_for(lambda: session.latest() is not None, 30, "a first snapshot")
    first = session.loop
    session.commands.put(NewLanding(DemoSettings(seed=5, scene=demo_choices()["scene"][0])))
    wait_for(lambda: session.loop is not first, 20, "a new loop")
    wait_for(
        lambda: any(x.kind == "new_landing" for x in (session.latest() or session).log),  # type: ignore[union-attr]
        20,
        "the new landing in the log",
    )


def test_record_writes_operator_commands(tmp_path: Path) -> None:
    pytest.importorskip("safeland.recording.recorder")
    from webui.recording import recorder_factory

    cfg = SafelandConfig()
    s = Session(
        loop_factory(cfg),
        DemoSettings(scene=demo_choices()["scene"][0], people=1),
        config=cfg,
        gate=OperatorGate("9"),
        recorder_factory=recorder_factory(tmp_path / "op.mcap"),
    )
    s.start()
    try:
        wait_for(lambda: s.latest() is not None, 30, "a first snapshot")
        s.commands.put(OperatorRequest(3, Abort(client_id=3, stamp_ns=0)))  # refused
        s.gate.try_unlock(4, "9")
        s.commands.put(OperatorRequest(4, Abort(client_id=4, stamp_ns=0)))
        wait_for(lambda: len(s.operator_log) >= 2, 10, "both commands")
    finally:
        s.stop()
    from tests.integration.mavlink.support import read_events

    ev = [e for e in read_events(tmp_path / "op.mcap") if e.get("kind") == "operator"]
    mine = [e for e in ev if e.get("command") == "Abort" and "client" in e]
    assert {(e["client"], e["accepted"]) for e in mine} >= {("3", False), ("4", True)}
