"""No shared control a viewer can break: forged updates for another client's elements change
nothing, and the session-changing controls are refused to clients that have not unlocked."""

from __future__ import annotations

from typing import Any

from tests.integration.security.viser_client import PageClient, station
from webui.gate import OperatorGate
from webui.session import NewLanding, UnlockEvent

PIN = "8215-3390-7741"
FORGERIES: tuple[dict[str, Any], ...] = (
    {"update_cb": []},
    {"sync_cb": None},
    {"label": "pwned"},
    {"disabled": True},
    {"visible": False},
    {"removed": True},
    {"value": True, "update_cb": []},
)


def _state(handle: Any) -> tuple[Any, ...]:
    impl = handle._impl
    props = impl.props
    return (
        impl.value,
        len(impl.update_cb),
        getattr(props, "label", None),
        getattr(props, "disabled", None),
        getattr(props, "visible", None),
        impl.removed,
    )


def test_forged_updates_for_another_clients_elements_change_nothing() -> None:
    gate = OperatorGate(PIN)
    with station(gate) as (st, src):
        victim = PageClient(st.port)
        victim.find("New landing")
        attacker = PageClient(st.port)
        attacker.find("New landing")
        (vctl,) = [c for c in st.controls() if c.client_id != max(st.client_ids())]
        victim_handles = [*vctl.handles, *vctl.demo_handles, vctl.show_people]
        before = [_state(h) for h in victim_handles]
        shared = list(st.server.gui._gui_input_handle_from_uuid.values())
        shared_before = [_state(h) for h in shared]
        # every element of the victim, every forged field, plus plain value updates
        for h in victim_handles:
            for forged in FORGERIES:
                attacker.send_update(h._impl.uuid, forged)
            attacker.send_update(h._impl.uuid, {"value": 0})
        # and the attacker's own elements: only values get through
        for uuid in list(attacker.elements):
            for forged in FORGERIES:
                attacker.send_update(uuid, forged)
        attacker.pump(0.5)
        assert [_state(h) for h in victim_handles] == before
        # the attacker's own New landing kept its callback: a click is still seen (and refused)
        attacker.click(attacker.find("New landing"))
        attacker.pump(0.3)
        assert any(
            isinstance(e, UnlockEvent) and "New landing refused" in e.reason for e in src.drain()
        )
        # shared (server-wide) elements kept their callbacks and properties
        shared = list(st.server.gui._gui_input_handle_from_uuid.values())
        assert [_state(h) for h in shared] == shared_before
        assert not any(isinstance(e, NewLanding) for e in src.drain())
        assert st.layers.show_people
        # the victim's own controls still work (its New landing still has its callback)
        victim.click(victim.find("New landing"))
        victim.pump(0.3)
        events = src.drain()
        assert any(isinstance(e, UnlockEvent) and "New landing refused" in e.reason for e in events)
        attacker.close()
        victim.close()


def test_session_controls_need_the_pin() -> None:
    gate = OperatorGate(PIN)
    with station(gate) as (st, src):
        viewer = PageClient(st.port)
        viewer.click(viewer.find("New landing"))
        viewer.send_update(viewer.find("Show people (truth)"), {"value": False})
        viewer.pump(0.4)
        assert st.layers.show_people  # refused and put back
        got = src.drain()
        assert not any(isinstance(e, NewLanding) for e in got)
        assert sum(isinstance(e, UnlockEvent) and "refused" in e.reason for e in got) == 2
        # once unlocked, the same browser changes the session for everyone
        viewer.send_update(viewer.find("Operator PIN"), {"value": PIN})
        viewer.click(viewer.find("Unlock"))
        viewer.pump(0.4)
        viewer.send_update(viewer.find("Seed"), {"value": 7})
        viewer.click(viewer.find("New landing"))
        viewer.send_update(viewer.find("Show people (truth)"), {"value": False})
        viewer.pump(0.4)
        landings = [e for e in src.drain() if isinstance(e, NewLanding)]
        assert len(landings) == 1 and landings[0].settings.seed == 7
        assert not st.layers.show_people
        viewer.close()
