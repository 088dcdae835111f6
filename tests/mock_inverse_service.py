"""A mock Haply Inverse Service: its WebSocket simulation channel over a simulated Inverse3 (a point mass).

It keeps the service's contract that the adapter depends on: one inventory on connecting, then
exactly one state update per client message and nothing unasked; ``set_cursor_force`` (3.5:
``vector``, 3.1: ``values``) and ``probe_position``; a force kept until the next command and
dropped when the client goes. The handle is a point mass with viscous friction that advances one
device period per message, pushed by the commanded force and, when one is attached, a simulated
hand. Test hooks: :meth:`stall` (stops answering, as a hung service), :meth:`hang_up` (the service
stops: connections closed, no new ones), ``commands`` (every force received, in order),
``errors`` (what it could not take) and ``force_at_disconnect``.
"""

from __future__ import annotations

import json
import threading

import numpy as np
from websockets.exceptions import ConnectionClosed
from websockets.sync.server import serve


class MockInverseService:
    def __init__(
        self,
        *,
        position=(0.0, -0.12, 0.15),
        mass: float = 0.3,
        friction: float = 2.0,
        rate_hz: float = 1000.0,
        version: str = "3.5",
        device_id: str = "049D",
        no_device: bool = False,
        ready: bool = True,
    ):
        self.x = np.array(position, dtype=float)
        self.v = np.zeros(3)
        self.force = np.zeros(3)
        self.mass, self.friction, self.dt = float(mass), float(friction), 1.0 / rate_hz
        self.version, self.device_id, self.no_device, self.ready = version, device_id, no_device, ready
        self.t = 0.0
        self.hand = None
        self.tamper = None
        """``tamper(message: dict) -> str`` replaces the state updates sent (a malformed service)."""
        self.commands: list[np.ndarray] = []
        self.errors: list[str] = []
        self.messages = 0
        self.profiles: list[str] = []
        self.force_at_disconnect: np.ndarray | None = None
        self.connections = 0
        self._stalled = threading.Event()
        self._lock = threading.Lock()
        self._server = None
        self._thread: threading.Thread | None = None
        self._sockets: list = []

    # ------------------------------------------------------------ lifecycle
    def start(self) -> MockInverseService:
        self._server = serve(self._handle, "127.0.0.1", 0, compression=None)
        self._thread = threading.Thread(target=self._server.serve_forever, daemon=True)
        self._thread.start()
        return self

    @property
    def url(self) -> str:
        host, port = self._server.socket.getsockname()[:2]
        return f"ws://{host}:{port}"

    def stop(self) -> None:
        if self._server is not None:
            self._server.shutdown()
            self._thread.join(10)
            self._server = None

    def __enter__(self) -> MockInverseService:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    def stall(self) -> None:
        """Keep reading (and recording) commands but answer none: a hung service."""
        self._stalled.set()

    def hang_up(self) -> None:
        """The service stops: every connection is closed at once, no new one is taken."""
        for ws in list(self._sockets):
            ws.socket.close()  # abrupt, no closing handshake: as a killed process
        self.stop()

    def set_hand(self, hand) -> None:
        """``hand(t, x, v, f_prev) -> force`` [N], 3-D, called every period (None: nobody holds it)."""
        self.hand = hand

    # ------------------------------------------------------------ the channel
    def _device(self, config: bool) -> dict:
        vec = lambda a: {"x": float(a[0]), "y": float(a[1]), "z": float(a[2])}  # noqa: E731
        dev = {
            "device_id": self.device_id,
            "state": {
                "cursor_position": vec(self.x),
                "cursor_velocity": vec(self.v),
                "current_cursor_force": vec(self.force),
                "control_domain": "cartesian",
                "control_mode": "force",
            },
            "status": {"calibrated": True, "in_use": True, "power_supply": True, "ready": self.ready, "started": True},
        }
        if config:
            info = {"id": self.device_id, "device_type": 4, "major_version": 7, "minor_version": 4}
            dev["config"] = {"type": "inverse3", "handedness": "right", "basis": {"permutation": "XYZ"}, "device_info": info}
        return dev

    def _message(self, config: bool) -> str:
        with self._lock:
            devices = [] if self.no_device else [self._device(config)]
        msg = {"session_id": 7, "inverse3": devices, "wireless_verse_grip": []}
        return self.tamper(msg) if self.tamper is not None and not config else json.dumps(msg)

    def _take(self, text) -> None:
        field = "vector" if self.version == "3.5" else "values"
        probe = "probe_position" if self.version == "3.5" else "probe_cursor_position"
        try:
            msg = json.loads(text)
        except (TypeError, ValueError):
            self.errors.append(f"not JSON: {str(text)[:60]!r}")
            return
        name = ((msg.get("session") or {}).get("configure") or {}).get("profile", {}).get("name")
        if name:
            self.profiles.append(name)
        for dev in msg.get("inverse3", []):
            if dev.get("device_id") != self.device_id:
                self.errors.append(f"unknown device {dev.get('device_id')!r}")
                continue
            commands = dev.get("commands", {})
            for key, body in commands.items():
                if key == "set_cursor_force":
                    if field not in body:
                        self.errors.append(f"set_cursor_force without {field!r}: {body}")
                        continue
                    f = np.array([float(body[field][k]) for k in "xyz"])
                    with self._lock:
                        self.force = f
                        self.commands.append(f)
                elif key != probe:
                    self.errors.append(f"unknown command {key!r}")

    def _step(self) -> None:
        with self._lock:
            for _ in range(4):  # the device's own faster loop: 4 substeps per period
                h = self.dt / 4
                hand = np.zeros(3) if self.hand is None else np.asarray(self.hand(self.t, self.x, self.v, self.force), float)
                a = (self.force + hand - self.friction * self.v) / self.mass
                self.v = self.v + h * a
                self.x = self.x + h * self.v
            self.t += self.dt

    def _handle(self, ws) -> None:
        self.connections += 1
        self._sockets.append(ws)
        try:
            ws.send(self._message(config=True))
            for text in ws:
                self.messages += 1
                self._take(text)
                self._step()
                if not self._stalled.is_set():
                    ws.send(self._message(config=False))
        except (ConnectionClosed, OSError):
            pass
        finally:
            with self._lock:
                self.force_at_disconnect = self.force.copy()
                self.force = np.zeros(3)  # the service drops a client's force when the client goes
            self._sockets.remove(ws)


def main() -> None:
    """``python tests/mock_inverse_service.py [PORT]``: print the ``ws://`` URL, serve on 127.0.0.1 (PORT, default any
    free port) until stdin closes or Ctrl-C (the benchmark's service)."""
    import sys

    svc = MockInverseService()
    port = int(sys.argv[1]) if len(sys.argv) > 1 else 0
    svc._server = serve(svc._handle, "127.0.0.1", port, compression=None)
    svc._thread = threading.Thread(target=svc._server.serve_forever, daemon=True)
    svc._thread.start()
    print(svc.url, flush=True)
    try:
        sys.stdin.read()  # the parent closes stdin (or dies) to stop it
    except KeyboardInterrupt:
        pass
    svc.stop()


if __name__ == "__main__":
    main()
