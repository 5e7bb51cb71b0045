"""COMMAND_ACK bookkeeping and the PX4 offboard / ArduPilot GUIDED planners (time injected)."""

from __future__ import annotations

import math

import pytest

from safeland.core.decision import Command, CommandKind
from safeland.mavlink.commands import (
    MAV_CMD,
    AckTracker,
    Autopilot,
    CommandLong,
    CommandPlanner,
    FlightMode,
    Setpoint,
    px4_custom_mode,
)

ARMED = 128 | 1
PX4_LOITER = FlightMode(Autopilot.PX4, ARMED, px4_custom_mode(4, 3))
PX4_OFFBOARD = FlightMode(Autopilot.PX4, ARMED, px4_custom_mode(6))
PX4_POSCTL = FlightMode(Autopilot.PX4, ARMED, px4_custom_mode(3))
ARDU_LOITER = FlightMode(Autopilot.ARDUPILOT, ARMED, 5)
ARDU_GUIDED = FlightMode(Autopilot.ARDUPILOT, ARMED, 4)


def cmd(command: int = MAV_CMD.DO_SET_MODE, label: str = "x") -> CommandLong:
    return CommandLong(command, (1.0, 6.0, 0, 0, 0, 0, 0), label=label)


def test_ack_timeout_retry_and_give_up() -> None:
    tr = AckTracker(timeout_s=0.5, retries=2)
    tr.submit(cmd())
    assert [c.confirmation for c in tr.due(0.0)] == [0]
    assert tr.due(0.2) == []  # still waiting
    assert [c.confirmation for c in tr.due(0.5)] == [1]
    assert [c.confirmation for c in tr.due(1.0)] == [2]
    assert tr.due(1.5) == [] and tr.expire(1.4, 0) == []
    (rec,) = tr.expire(1.5, 7)
    assert rec.result is None and rec.result_name == "NO_ACK" and rec.attempts == 3
    assert rec.latency_ms == pytest.approx(1500.0) and tr.pending() == 0


def test_ack_matched_by_command_id_in_progress_and_strays() -> None:
    tr = AckTracker(timeout_s=0.5, retries=3)
    assert tr.on_ack(MAV_CMD.DO_SET_MODE, 0, 0.0, 0) is None  # nothing in flight
    tr.submit(cmd(label="mode"))
    tr.submit(cmd(MAV_CMD.NAV_LAND, label="land"))
    assert {c.label for c in tr.due(0.0)} == {"mode", "land"}
    rec = tr.on_ack(MAV_CMD.NAV_LAND, 2, 0.1, 0)
    assert rec is not None and rec.label == "land" and rec.result_name == "DENIED"
    assert not rec.accepted
    assert tr.on_ack(MAV_CMD.DO_SET_MODE, 5, 0.4, 0) is None  # IN_PROGRESS: keep waiting
    assert tr.due(0.8) == []  # its timeout restarted at 0.4
    rec = tr.on_ack(MAV_CMD.DO_SET_MODE, 0, 0.9, 0)
    assert rec is not None and rec.accepted and rec.label == "mode"


def test_same_command_id_is_serialised() -> None:
    tr = AckTracker()
    tr.submit(cmd(MAV_CMD.SET_MESSAGE_INTERVAL, "a"))
    tr.submit(cmd(MAV_CMD.SET_MESSAGE_INTERVAL, "b"))
    assert [c.label for c in tr.due(0.0)] == ["a"]  # one in flight per command id
    assert tr.due(0.1) == []
    tr.on_ack(MAV_CMD.SET_MESSAGE_INTERVAL, 0, 0.1, 0)
    assert [c.label for c in tr.due(0.2)] == ["b"]


def test_setpoint_enu_to_ned() -> None:
    sp = Setpoint.from_enu(1.0, 2.0, 3.0, 0.0)  # yaw east (ENU 0) = NED +90 deg
    assert (sp.north_m, sp.east_m, sp.down_m) == (2.0, 1.0, -3.0)
    assert sp.yaw_rad == pytest.approx(math.pi / 2)
    assert Setpoint.from_enu(0, 0, 1, math.pi / 2).yaw_rad == pytest.approx(0.0, abs=1e-12)
    assert math.isnan(Setpoint.from_enu(0, 0, 1).yaw_rad)
    assert Setpoint.from_enu(0, 0, 1).type_mask & 0x0400  # yaw ignored when NaN


def test_mode_names() -> None:
    assert PX4_OFFBOARD.name == "OFFBOARD" and PX4_OFFBOARD.external_control
    assert PX4_LOITER.name == "AUTO.LOITER" and not PX4_LOITER.external_control
    assert ARDU_GUIDED.name == "GUIDED" and ARDU_GUIDED.external_control
    assert FlightMode(Autopilot.PX4, 1, px4_custom_mode(4, 6)).landing
    assert not FlightMode(Autopilot.PX4, 1, 0).armed


def test_px4_streams_before_asking_for_offboard_and_clamps_the_carrot() -> None:
    pl = CommandPlanner(Autopilot.PX4, lead_z_m=1.0, lead_xy_m=3.0, prestream_s=0.5)
    pl.on_mode(PX4_LOITER, 0.0)
    pl.set_command(Command(CommandKind.SETPOINT, 10.0, 0.0, 2.0), (0.0, 0.0, 20.0))
    sp, cmds = pl.poll(0.0, (0.0, 0.0, 20.0))
    assert sp is not None and cmds == []  # setpoints flow before the mode request
    assert sp.down_m == pytest.approx(-19.0)  # at most 1 m below the vehicle
    assert sp.east_m == pytest.approx(3.0) and sp.north_m == pytest.approx(0.0)  # 3 m ahead
    assert pl.poll(0.3, (0.0, 0.0, 20.0))[1] == []
    _, cmds = pl.poll(0.55, (0.0, 0.0, 20.0))
    assert [c.label for c in cmds] == ["mode"] and cmds[0].params[1] == 6.0  # OFFBOARD
    assert pl.poll(0.6, (0.0, 0.0, 20.0))[1] == []  # not again while pending


def test_px4_disarmed_or_link_lost_sends_nothing() -> None:
    pl = CommandPlanner(Autopilot.PX4)
    pl.on_mode(FlightMode(Autopilot.PX4, 1, px4_custom_mode(4, 3)), 0.0)
    pl.set_command(Command(CommandKind.SETPOINT, 0.0, 0.0, 10.0), (0.0, 0.0, 10.0))
    assert pl.poll(1.0, (0, 0, 10)) == (None, [])
    pl.on_mode(PX4_OFFBOARD, 1.0)
    assert pl.poll(1.1, (0, 0, 10))[0] is not None
    pl.link_lost(1.2)
    assert pl.poll(1.3, (0, 0, 10)) == (None, [])  # the stream stops: PX4 holds on its own


def test_takeover_versus_failsafe() -> None:
    pl = CommandPlanner(Autopilot.PX4)
    pl.on_mode(PX4_OFFBOARD, 0.0)
    pl.set_command(Command(CommandKind.SETPOINT, 0.0, 0.0, 10.0), (0.0, 0.0, 10.0))
    # link lost, PX4 drops to AUTO.LOITER: a failsafe, the station may re-engage later
    pl.link_lost(1.0)
    pl.link_restored(2.0)
    pl.on_mode(PX4_LOITER, 2.1)  # first HEARTBEAT after the loss
    assert not pl.taken_over
    assert [e.kind for e in pl.drain_events()] == ["mode"]
    pl.on_mode(PX4_OFFBOARD, 6.0)
    # a pilot switches to POSCTL while the link is fine: a takeover; stop commanding
    pl.on_mode(PX4_POSCTL, 10.0)
    assert pl.taken_over
    assert [e.kind for e in pl.drain_events()] == ["takeover"]
    assert pl.poll(10.1, (0, 0, 10)) == (None, [])


def test_land_is_sent_once_and_a_rejection_is_retried() -> None:
    from safeland.mavlink.commands import AckRecord

    pl = CommandPlanner(Autopilot.PX4)
    pl.on_mode(PX4_OFFBOARD, 0.0)
    pl.set_command(Command(CommandKind.LAND), (0.0, 0.0, 2.0))
    sp, cmds = pl.poll(0.0, (0.0, 0.0, 2.0))
    assert [c.command for c in cmds] == [MAV_CMD.NAV_LAND]
    assert sp is not None and sp.down_m == pytest.approx(-2.0)  # hold until accepted
    assert pl.poll(0.1, (0.0, 0.0, 2.0))[1] == []
    pl.on_ack(AckRecord(21, "MAV_CMD_NAV_LAND", "land", 2, 1, 1.0, 0), 0.2)
    assert [e.kind for e in pl.drain_events()] == ["rejected"]
    assert [c.command for c in pl.poll(0.3, (0.0, 0.0, 2.0))[1]] == [MAV_CMD.NAV_LAND]
    pl.on_ack(AckRecord(21, "MAV_CMD_NAV_LAND", "land", 0, 1, 1.0, 0), 0.4)
    assert pl.land_committed and pl.poll(0.5, (0.0, 0.0, 2.0)) == (None, [])


def test_ardupilot_sends_setpoints_only_in_guided() -> None:
    pl = CommandPlanner(Autopilot.ARDUPILOT)
    pl.on_mode(ARDU_LOITER, 0.0)
    pl.set_command(Command(CommandKind.SETPOINT, 1.0, 1.0, 10.0), (0.0, 0.0, 10.0))
    sp, cmds = pl.poll(0.0, (0.0, 0.0, 10.0))
    assert sp is None and [c.params[1] for c in cmds] == [4.0]  # ask for GUIDED first
    assert pl.poll(0.1, (0.0, 0.0, 10.0)) == (None, [])
    pl.on_mode(ARDU_GUIDED, 0.5)
    sp, cmds = pl.poll(0.6, (0.0, 0.0, 10.0))
    assert sp is not None and cmds == [] and sp.north_m == pytest.approx(1.0)


def test_hold_latches_the_position_where_it_began() -> None:
    pl = CommandPlanner(Autopilot.PX4)
    pl.on_mode(PX4_OFFBOARD, 0.0)
    pl.set_command(Command(CommandKind.HOLD), (1.0, 2.0, 8.0))
    pl.set_command(Command(CommandKind.HOLD), (1.5, 2.5, 7.5))  # still the first point
    sp, _ = pl.poll(0.0, (1.5, 2.5, 7.5))
    assert sp is not None and (sp.east_m, sp.north_m, sp.down_m) == (1.0, 2.0, -8.0)


def test_a_failsafe_land_or_return_during_link_loss_is_never_overridden() -> None:
    pl = CommandPlanner(Autopilot.PX4)
    pl.on_mode(PX4_OFFBOARD, 0.0)
    pl.set_command(Command(CommandKind.SETPOINT, 0.0, 0.0, 10.0), (0.0, 0.0, 10.0))
    pl.link_lost(1.0)
    pl.on_mode(FlightMode(Autopilot.PX4, ARMED, px4_custom_mode(4, 5)), 1.5)  # AUTO.RTL
    assert pl.taken_over
    pl.link_restored(3.0)
    assert pl.poll(3.1, (0, 0, 10)) == (None, [])
