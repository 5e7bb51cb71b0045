"""The ground-station page: one viser server, scene layers, panels, controls and a draw thread.

Threads: the session (or replay) thread runs the pipeline; the draw thread here waits for the
latest snapshot and redraws; viser's callback pool runs the callbacks, which only enqueue.
"""

from __future__ import annotations

import ipaddress
import socket
import threading
import time
from collections.abc import Callable
from typing import Any

import viser

from safeland.core.errors import ConfigError
from webui import guard
from webui.gate import OperatorGate, check_pin_strength
from webui.network import NetworkPolicy, default_policy, serving
from webui.operator_cmds import Abort, ClearOverride, Pause, Resume, SelectSpot
from webui.panels import Panels
from webui.public_view import PublicView
from webui.scene import SceneLayers
from webui.session import DemoSettings, NewLanding, OperatorRequest, SnapshotSource, UnlockEvent
from webui.snapshot import Snapshot

__all__ = [
    "GroundStation",
    "check_bind_host",
    "check_network_bind",
    "check_port_free",
    "is_loopback",
    "remote_address",
]


def is_loopback(host: str) -> bool:
    """True for 127.0.0.0/8, ::1 and names that resolve only to loopback addresses."""
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        pass
    try:
        infos = socket.getaddrinfo(host, None)
    except OSError:
        return False
    addrs = {str(i[4][0]) for i in infos}
    return bool(addrs) and all(ipaddress.ip_address(a.split("%")[0]).is_loopback for a in addrs)


def check_bind_host(host: str, pin: str) -> None:
    """Refuse to serve operator controls beyond this machine without a PIN.

    Raises:
        ConfigError: a non-loopback host and no operator PIN.
    """
    if not is_loopback(host) and not pin:
        raise ConfigError(
            f"--host {host} is not a loopback address: set --operator-pin PIN "
            "(or SAFELAND_OPERATOR_PIN) before serving the page beyond this machine"
        )
    if not is_loopback(host):
        check_pin_strength(pin)
        check_network_bind(host, behind_proxy=default_policy().behind_proxy)


def check_network_bind(host: str, *, behind_proxy: bool) -> None:
    """Refuse a non-loopback bind unless the page sits behind a TLS proxy (`--behind-proxy`).

    Raises:
        ConfigError: the PIN, the camera and the positions would cross the network in clear.
    """
    if not is_loopback(host) and not behind_proxy:
        raise ConfigError(
            f"--host {host}: the page speaks plain HTTP; serve it beyond this machine only "
            "behind a TLS reverse proxy (deploy/nginx.conf, README 'Serving on a network') "
            "and pass --behind-proxy"
        )


def remote_address(server: viser.ViserServer, client_id: int, *, behind_proxy: bool) -> str:
    """The remote IP of a connected client ("" when unknown).

    viser does not expose it, so this reads the websocket connection viser keeps per client.
    Behind a reverse proxy every client comes from the proxy: the proxy's X-Real-IP (set by
    `deploy/nginx.conf`, which overwrites whatever the client sent) is used instead.
    """
    ws = getattr(server, "_websock_server", None)
    conn = getattr(ws, "_live_connections", {}).get(client_id)
    if conn is None:
        return ""
    if behind_proxy:
        request = getattr(conn, "request", None)
        real = "" if request is None else str(request.headers.get("X-Real-IP", "")).strip()
        if real:
            return real
    addr = getattr(conn, "remote_address", None)
    return str(addr[0]) if isinstance(addr, tuple) and addr else ""


def check_port_free(host: str, port: int) -> None:
    """Refuse a port another process holds (viser would silently move to the next one).

    Raises:
        ConfigError: the port is in use (or the host cannot be bound).
    """
    if port == 0:
        return
    try:
        infos = socket.getaddrinfo(host or None, port, type=socket.SOCK_STREAM)
    except OSError as err:
        raise ConfigError(f"--host {host}: cannot resolve ({err.strerror or err})") from err
    family, _type, _proto, _name, addr = infos[0]
    with socket.socket(family, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as the server binds
        try:
            s.bind(addr)
        except OSError as err:
            raise ConfigError(
                f"--port {port}: cannot serve on {host}:{port} ({err.strerror or err}); "
                "another process holds it: stop it or pick another --port (0 = any free port)"
            ) from err


class _ClientControls:
    """The operator controls of one browser: a PIN box and Unlock, then the commands."""

    def __init__(self, station: GroundStation, client: viser.ClientHandle) -> None:
        self.station = station
        self.client = client
        self.client_id = client.client_id
        self.address = remote_address(
            station.server, client.client_id, behind_proxy=station.behind_proxy
        )
        station.gate.bind_address(client.client_id, self.address)
        self.handles: list[Any] = []
        self.pick_armed = False
        self.pick_button: Any = None
        self.status: Any = None
        self.show_people: Any = None
        self._build_session_controls()
        self._build_locked()

    def _refuse(self, what: str) -> None:
        """A session control used by a client that has not unlocked: say so, log it."""
        if self.status is not None:
            self.status.content = f"Locked: unlock to use {what}."
        self.station.source.commands.put(
            UnlockEvent(self.client_id, False, f"{what} refused: not unlocked")
        )

    def _build_session_controls(self) -> None:
        """Per-client controls that change the session for everyone, checked on each use."""
        st = self.station
        gui = self.client.gui
        with st.gui_lock, st.view_folder:
            show = gui.add_checkbox("Show people (truth)", initial_value=st.layers.show_people)
        self.show_people = show

        @show.on_update
        def _(event: viser.GuiEvent) -> None:
            if event.client_id != self.client_id:
                return
            if not st.may_change_session(self.client_id):
                show.value = st.layers.show_people  # type: ignore[misc]  # put it back
                self._refuse("Show people")
                return
            st.set_show_people(bool(show.value))
            for other in st.controls():
                if other is not self and other.show_people is not None:
                    other.show_people.value = bool(show.value)

        choices = st.demo_choices
        if choices is None or st.demo_folder is None:
            return
        s0: DemoSettings = getattr(st.source, "settings", DemoSettings())
        with st.gui_lock, st.demo_folder:
            seg = gui.add_dropdown(
                "Segmenter",
                choices["segmenter"],
                initial_value=s0.segmenter
                if s0.segmenter in choices["segmenter"]
                else choices["segmenter"][0],
            )
            scene = gui.add_dropdown(
                "Scene",
                choices["scene"],
                initial_value=s0.scene if s0.scene in choices["scene"] else choices["scene"][0],
            )
            people = gui.add_slider("People", min=0, max=10, step=1, initial_value=s0.people)
            seed = gui.add_number("Seed", initial_value=s0.seed, min=0, max=2**31 - 1, step=1)
            new = gui.add_button("New landing", icon=viser.Icon.PLANE_DEPARTURE)
        self.demo_handles = [seg, scene, people, seed, new]

        @new.on_click
        def _(event: viser.GuiEvent) -> None:
            if event.client_id != self.client_id:
                return
            if not st.may_change_session(self.client_id):
                self._refuse("New landing")
                return
            try:
                settings = DemoSettings(
                    seed=int(seed.value),
                    scene=str(scene.value),
                    people=int(people.value),
                    segmenter=str(seg.value),
                )
            except (TypeError, ValueError):
                return
            if (
                settings.scene not in choices["scene"]
                or settings.segmenter not in choices["segmenter"]
                or not 0 <= settings.people <= 10
                or not 0 <= settings.seed <= 2**31 - 1
            ):
                return  # a forged value the page never offers
            st.panels.reset_series()
            st.source.commands.put(NewLanding(settings, client_id=self.client_id))

    def _clear(self) -> None:
        for h in self.handles:
            h.remove()
        self.handles.clear()

    def _build_locked(self) -> None:
        gui = self.client.gui
        with self.station.gui_lock, self.station.operator_folder:
            if not self.station.gate.enabled:
                self.handles.append(gui.add_markdown("Operator control is off (no PIN)."))
                return
            pin = gui.add_text("Operator PIN", initial_value="")
            unlock = gui.add_button("Unlock", icon=viser.Icon.LOCK_OPEN)
            self.status = gui.add_markdown("Locked: enter the operator PIN.")
            self.handles += [pin, unlock, self.status]

        @unlock.on_click
        def _(event: viser.GuiEvent) -> None:
            if event.client_id != self.client_id:
                return
            result = self.station.gate.try_unlock(event.client_id, str(pin.value)[:256])
            self.station.source.commands.put(
                UnlockEvent(
                    event.client_id,
                    result.ok,
                    result.reason,
                    alert=result.alert,
                    address=self.address,
                )
            )
            if result.ok:
                self._build_unlocked()
            else:
                pin.value = ""  # type: ignore[misc]  # viser's setter; mypy misreads the generic
                if self.status is not None:
                    self.status.content = f"Locked: {result.reason}."

    def _build_unlocked(self) -> None:
        self._clear()
        gui = self.client.gui
        # the buttons are created hidden and shown only once their callbacks are in place: a
        # click in between (an operator, or a test, pressing Abort as soon as it appears)
        # would otherwise reach a button with no callback yet and be lost
        with self.station.gui_lock, self.station.operator_folder:
            self.status = gui.add_markdown(f"Unlocked (client {self.client_id}).")
            abort = gui.add_button(
                "Abort", color="red", icon=viser.Icon.ARROW_BIG_UP_LINES, visible=False
            )
            pause = gui.add_button("Pause", icon=viser.Icon.PLAYER_PAUSE, visible=False)
            resume = gui.add_button("Resume", icon=viser.Icon.PLAYER_PLAY, visible=False)
            self.pick_button = gui.add_button(
                "Pick spot on map", icon=viser.Icon.POINTER, visible=False
            )
            clear = gui.add_button("Clear override", icon=viser.Icon.X, visible=False)
            self.handles += [self.status, abort, pause, resume, self.pick_button, clear]

        def send(make: Callable[[int], Any]) -> Callable[[viser.GuiEvent], None]:
            def cb(event: viser.GuiEvent) -> None:
                if event.client_id != self.client_id:
                    return
                self.station.source.commands.put(
                    OperatorRequest(event.client_id, make(event.client_id))
                )

            return cb

        abort.on_click(send(lambda cid: Abort(client_id=cid, stamp_ns=0)))
        pause.on_click(send(lambda cid: Pause(client_id=cid, stamp_ns=0)))
        resume.on_click(send(lambda cid: Resume(client_id=cid, stamp_ns=0)))
        clear.on_click(send(lambda cid: ClearOverride(client_id=cid, stamp_ns=0)))

        @self.pick_button.on_click
        def _(event: viser.GuiEvent) -> None:
            if event.client_id != self.client_id:
                return
            self.pick_armed = not self.pick_armed
            self.pick_button.label = "Click the map…" if self.pick_armed else "Pick spot on map"

        with self.station.gui_lock:
            for b in (abort, pause, resume, self.pick_button, clear):
                b.visible = True


class GroundStation:
    """The page: viser server, scene, panels, per-client operator controls, the draw thread.

    Args:
        source: the session (demo, live) or replay the page draws and sends requests to.
        gate: the operator PIN gate (the same one the session checks).
        host, port: where to serve (port 0 picks a free port).
        title: shown at the top of the panel.
        demo_choices: segmenters and scenes offered by the demo controls (demo only).
        max_draw_hz: upper bound of the redraw rate.
    """

    def __init__(
        self,
        source: SnapshotSource,
        gate: OperatorGate,
        *,
        host: str = "127.0.0.1",
        port: int = 8080,
        title: str = "demo",
        demo_choices: dict[str, tuple[str, ...]] | None = None,
        max_draw_hz: float = 20.0,
        extra_controls: Callable[[viser.ViserServer], Any] | None = None,
        behind_proxy: bool = False,
        policy: NetworkPolicy | None = None,
    ) -> None:
        self.source = source
        self.gate = gate
        self.policy = policy if policy is not None else default_policy()
        self.behind_proxy = behind_proxy or self.policy.behind_proxy
        if not is_loopback(host):
            check_network_bind(host, behind_proxy=self.behind_proxy)
            gate.check_remote_strength()
        check_port_free(host, port)
        guard.install()
        #: reachable from a network (a non-loopback bind, or behind a proxy): viewers without
        #: the PIN get `policy.public_view` (webui.public_view); on loopback everyone gets all
        self.exposed = not is_loopback(host) or self.behind_proxy
        self.public_view = self.policy.public_view
        view = PublicView(self.view_level) if self.exposed and source.mode != "replay" else None
        with serving(self.policy, host, view) as keeper:
            self.server = viser.ViserServer(host=host, port=port, label="SafeLand", verbose=False)
        #: the network checks of this server (refusals, stalled clients dropped)
        self.gatekeeper = keeper
        if port and self.server.get_port() != port:  # taken between the check and the bind
            self.server.stop()
            raise ConfigError(f"--port {port}: in use (another process took it); pick another")
        self.server.gui.configure_theme(control_width="large", dark_mode=False)
        self.layers = SceneLayers(self.server)
        self.operator_folder: Any = None
        self.extra: Any = None

        def top() -> None:
            if source.mode != "replay":  # a replay executes nothing: no operator controls
                self.operator_folder = self.server.gui.add_folder("Operator")
            if extra_controls is not None:
                self.extra = extra_controls(self.server)

        self.panels = Panels(self.server, title=title, top=top)
        config = getattr(source, "config", None)  # the session's or replay's SafelandConfig
        if config is not None:  # the 2D map's guard ring around the selected spot
            self.panels.map2d.guard_m = float(config.behavior.guard_m)
        self._clients: dict[int, _ClientControls] = {}
        self._lock = threading.Lock()
        #: serialises per-client GUI building: a shared folder is one `with` context at a time
        self.gui_lock = threading.RLock()
        self._stop = threading.Event()
        self._draw_thread: threading.Thread | None = None
        self.min_draw_period_s = 1.0 / max_draw_hz
        self.draw_count = 0
        self.draw_wall_s: list[float] = []
        self._draw_hz = 0.0
        self.demo_choices = demo_choices if source.mode == "demo" else None
        self.view_folder = self.server.gui.add_folder("View", expand_by_default=False)
        self.demo_folder: Any = None
        if self.operator_folder is None:
            # a replay changes no flight and is served on loopback only: one shared control.
            # Elsewhere every control that changes what others see is built per client.
            with self.view_folder:
                people = self.server.gui.add_checkbox("Show people (truth)", initial_value=True)

            @people.on_update
            def _(_: viser.GuiEvent) -> None:
                self.set_show_people(bool(people.value))

        elif self.demo_choices is not None:
            self.demo_folder = self.server.gui.add_folder("Demo", expand_by_default=True)
        if self.operator_folder is not None:
            self.server.on_client_connect(self._on_connect)
            self.server.on_client_disconnect(self._on_disconnect)
            self.server.scene.on_click()(self._on_scene_click)
        self.server.initial_camera.position = (-25.0, -35.0, 45.0)
        self.server.initial_camera.look_at = (0.0, 5.0, 0.0)
        self.server.initial_camera.up = (0.0, 0.0, 1.0)
        if view is not None:  # the operator folder (PIN box) and the phase panel
            folder: Any = self.operator_folder  # set by top() above (not a replay)
            pin_box = {folder._impl.uuid}
            phase = self.panels.status.handle._impl
            view.publish(status={phase.uuid, phase.parent_container_id}, none=pin_box)

    def view_level(self, client_id: int) -> str:
        """What this client is sent of the shared elements: everything once it has unlocked
        (or on loopback), else the public view."""
        if not self.exposed or self.gate.is_unlocked(client_id):
            return "full"
        return self.public_view

    # -- controls -----------------------------------------------------------------------------
    def set_show_people(self, show: bool) -> None:
        """Draw the simulator-truth people (3D and map) or not; the same for every viewer."""
        self.layers.show_people = show
        map2d = getattr(self.panels, "map2d", None)
        if map2d is not None:
            map2d.show_people = show

    def may_change_session(self, client_id: int) -> bool:
        """Whether this client may change what every viewer sees (New landing, Show people):
        an unlocked operator, or anyone when operator control is off (loopback without a PIN)."""
        return not self.gate.enabled or self.gate.is_unlocked(client_id)

    def _on_connect(self, client: viser.ClientHandle) -> None:
        controls = _ClientControls(self, client)
        with self._lock:
            self._clients[client.client_id] = controls

    def _on_disconnect(self, client: viser.ClientHandle) -> None:
        with self._lock:
            self._clients.pop(client.client_id, None)
        self.gate.forget(client.client_id)

    def _on_scene_click(self, event: viser.SceneClickEvent) -> None:
        with self._lock:
            controls = self._clients.get(event.client_id)
        unlocked = self.gate.is_unlocked(event.client_id)
        if unlocked and (controls is None or not controls.pick_armed):
            return  # an operator orbiting the view, not picking
        snap = self.source.latest()
        z = 0.0 if snap is None else snap.z_ground_m
        xy = self.layers.ground_point(event.ray_origin, event.ray_direction, z)
        if xy is None:
            return
        if controls is not None and unlocked:
            controls.pick_armed = False
            if controls.pick_button is not None:
                controls.pick_button.label = "Pick spot on map"
        # the session refuses (and logs) a click from a client that has not unlocked
        self.source.commands.put(
            OperatorRequest(
                event.client_id,
                SelectSpot(x_m=xy[0], y_m=xy[1], client_id=event.client_id, stamp_ns=0),
            )
        )

    # -- drawing ------------------------------------------------------------------------------
    @property
    def port(self) -> int:
        """The port actually bound."""
        return int(self.server.get_port())

    @property
    def url(self) -> str:
        """http URL of the page."""
        host = self.server.get_host()
        if host in ("0.0.0.0", "::", ""):
            host = "127.0.0.1"
        return f"http://{host}:{self.port}/"

    def controls(self) -> list[_ClientControls]:
        """The per-client controls of the connected browsers."""
        with self._lock:
            return list(self._clients.values())

    def client_ids(self) -> list[int]:
        """Connected browsers."""
        with self._lock:
            return list(self._clients)

    def start(self) -> None:
        """Start the draw thread."""
        self._draw_thread = threading.Thread(
            target=self._draw_loop, name="safeland-draw", daemon=True
        )
        self._draw_thread.start()

    def stop(self) -> None:
        """Stop drawing and the server."""
        self._stop.set()
        if self._draw_thread is not None:
            self._draw_thread.join(timeout=5.0)
        self.server.stop()

    def _draw_loop(self) -> None:
        last_seq = -1
        last_heavy = 0.0
        last_draw = 0.0
        settled = True  # the last snapshot drawn has had its heavy panels drawn too
        while not self._stop.is_set():
            snap = self.source.wait_new(last_seq, 0.25)
            if snap is None:
                continue
            now = time.perf_counter()
            if snap.seq == last_seq:
                # no new snapshot for a while (a paused replay, a flight over): finish the last
                # one (not between two frames of a running flight: that would delay the next)
                if not settled and now - last_draw >= 0.5:
                    self._draw(snap, heavy=True, force_camera=True)
                    last_heavy = now
                    settled = True
                continue
            if now - last_draw < self.min_draw_period_s:
                self._stop.wait(self.min_draw_period_s - (now - last_draw))
                continue
            heavy = now - last_heavy >= 0.2
            if heavy:
                last_heavy = now
            settled = heavy
            self._draw(snap, heavy=heavy, force_camera=False)
            if last_draw:
                period = now - last_draw
                self._draw_hz = (
                    1.0 / period
                    if not self._draw_hz
                    else (0.9 * self._draw_hz + 0.1 / max(period, 1e-6))
                )
            last_draw = now
            last_seq = snap.seq
            self.draw_count += 1

    def _draw(self, snap: Snapshot, *, heavy: bool, force_camera: bool) -> None:
        """One atomic update of every layer and panel (the browser applies it as one batch)."""
        t0 = time.perf_counter()
        try:
            with self.server.atomic():
                self.layers.draw(snap, heavy=heavy)
                self.panels.draw(
                    snap,
                    heavy=heavy,
                    draw_hz=self._draw_hz,
                    clients=len(self._clients),
                    force_camera=force_camera,
                )
                if self.extra is not None and hasattr(self.extra, "draw"):
                    self.extra.draw(snap)
            # The update is complete: send it now. Without this viser's sender, woken by the
            # update, first waits out its 1/60 s message window (to batch streamed updates).
            self.server.flush()
        except Exception as err:  # the UI never takes the flight loop down with it
            print(f"safeland: draw error: {err!r}")
        self.draw_wall_s.append(time.perf_counter() - t0)
        if len(self.draw_wall_s) > 2000:
            del self.draw_wall_s[:1000]
