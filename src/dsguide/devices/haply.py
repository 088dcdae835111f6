"""The Haply Inverse3 through the vendor's Inverse Service (its local WebSocket "simulation channel").

The service (``haply-inverse-service``, default ``ws://localhost:10001``) owns the device; a client
talks to it in JSON over one WebSocket:

* on connecting, the service sends one *inventory*: every device with its ``config``, ``state``
  (``cursor_position`` [m], ``cursor_velocity`` [m/s], ...) and ``status``;
* after that it sends **exactly one state update per client message**, nothing on its own: a
  client that stops sending stops receiving, so the loop must send a command every tick (a
  ``set_cursor_force``, zero when there is nothing to render, or a ``probe_position``).

This adapter is that exchange in lock-step, on one thread and one blocking socket: ``read()``
takes the reply to the previous command (or sends a probe first when nothing is outstanding),
``write_force()`` sends the next command. No second thread touches the device's data, so there is
nothing to hand off and nothing to race (Isaac Lab's client reads the state a background event
loop writes, behind a lock it once forgot). The WebSocket framing is the ``websockets`` library's
Sans-I/O protocol (``pip install "dsguide[haply]"``); the socket and its deadlines are ours, so
a service that stops answering is noticed within ``timeout_s`` and never blocks a tick longer.

Frame: the service's (right-handed, z up: x to the user's right, y forward, z up) [m, m/s, N].
A 2-D task uses x and z (``axes=(0, 2)``: the paper's plane, facing the user); the unused axis is
held by a spring to where it was at ``open()``, as on a Force Dimension device.
"""

from __future__ import annotations

import collections
import contextlib
import json
import math
import select
import socket
import time

import numpy as np

from .. import defaults
from ..errors import UserError
from .base import Device, DeviceError, device_axes, held_axes_force

__all__ = ["DEFAULT_MAX_FORCE", "DEFAULT_PORT", "DEFAULT_TIMEOUT_S", "DEFAULT_URL", "INSTALL_HINT", "REPLY_WAITS_KEPT",
           "WORKSPACE_HALF_WIDTH", "HaplyDevice", "check_url", "probe"]  # fmt: skip

DEFAULT_PORT = 10001
"""The Inverse Service's simulation-channel port (the vendor's default)."""
DEFAULT_URL = f"ws://127.0.0.1:{DEFAULT_PORT}"
"""The Inverse Service's simulation channel on this machine (the vendor's default port)."""
DEFAULT_MAX_FORCE = 6.0
"""dsguide's force cap on an Inverse3 by default [N]: a conservative guard chosen by dsguide, not the
vendor's rating; raise it (``max_force=``) only within what your device's documentation allows."""
WORKSPACE_HALF_WIDTH = 0.08
"""Half-width of the default guard box [m], centred where the handle is at ``open()`` (the Inverse3's
reach is not a box and its origin sits at the base, so no fixed box fits every mounting)."""
DEFAULT_TIMEOUT_S = 0.05
"""How long a ``read()`` waits for the service's reply by default [s] (50 periods at 1 kHz)."""
INSTALL_HINT = 'the Haply adapter needs the websockets library: pip install "dsguide[haply]"'
SERVICE_HINT = (
    "is the Haply Inverse Service running there? (Haply Hub installs and starts it; on Linux: "
    "systemctl start haply-inverse-service; docs/hardware.md)"
)


def check_url(url) -> tuple[str, int]:
    """``(host, port)`` of a ``ws://HOST[:PORT]`` address of the Inverse Service (:data:`DEFAULT_PORT` if none), or a
    :class:`~dsguide.errors.UserError` that says what is wrong with it."""
    from urllib.parse import urlsplit

    if not isinstance(url, str) or not url.startswith("ws://"):
        raise UserError(f"Haply Inverse3: the service address must be ws://HOST[:PORT], got {url!r}")
    parts = urlsplit(url)
    try:
        port = parts.port if parts.port is not None else DEFAULT_PORT
    except ValueError as exc:
        raise UserError(f"Haply Inverse3: the service address {url!r} has a bad port ({exc})") from None
    if not parts.hostname:
        raise UserError(f"Haply Inverse3: the service address {url!r} names no host ({DEFAULT_URL} on this machine)")
    if port == 0:
        raise UserError(f"Haply Inverse3: the service address {url!r} has port 0")
    return parts.hostname, port


def probe(url: str = DEFAULT_URL, timeout_s: float = 0.3) -> str:
    """What the service at ``url`` says without being asked anything: its inventory's Inverse3 devices, read
    after the handshake (no command is sent, so nothing moves). A sentence; never raises."""
    dev = HaplyDevice(url=url, connect_timeout_s=timeout_s)
    try:
        dev._connect()
        msg = json.loads(dev._receive(timeout_s, "inventory"))
        ids = [d.get("device_id") for d in msg.get("inverse3", []) if isinstance(d, dict)]
        return f"at {url}: " + (f"Inverse3 {', '.join(map(str, ids))}" if ids else "no Inverse3 listed")
    except (DeviceError, ValueError, AttributeError) as exc:
        return f"not at {url} ({exc})"
    finally:
        dev._drop()


REPLY_WAITS_KEPT = 100_000
"""Reply waits kept for :attr:`HaplyDevice.reply_wait_s` (100 s at 1 kHz: a long run does not grow without bound)."""
PROFILE = "dsguide"
"""The session profile name dsguide registers with the service (Haply Hub shows it)."""

_FORCE_FIELD = {"3.5": "vector", "3.1": "values"}
"""The field of ``set_cursor_force`` that carries the force, by service version (3.5 renamed it)."""
_PROBE = {"3.5": "probe_position", "3.1": "probe_cursor_position"}


class HaplyDevice(Device):
    """A Haply Inverse3 as a :class:`Device`, through the Inverse Service's WebSocket (translation only).

    Parameters
    ----------
    axes : sequence of int
        Device axes (0 = x right, 1 = y forward, 2 = z up) that carry the task's dimensions, in
        order: ``(0, 2)`` for a 2-D task in the plane facing the user, ``(0, 1, 2)`` in 3-D. The
        other axis is held by a spring to its position at ``open()``.
    url : str
        The service's simulation channel (default :data:`DEFAULT_URL`). ``ws://`` only.
    max_force : float
        The force limit the adapter enforces [N] (default :data:`DEFAULT_MAX_FORCE`).
    workspace : (array_like, array_like), optional
        Allowed box of the task axes [m], device frame (default: :data:`WORKSPACE_HALF_WIDTH` either
        side of the handle's position at ``open()``); the guard removes forces pushing farther out.
    rate_hz : float
        The control rate the loop runs at (the exchange rate: one command and one state per tick).
    timeout_s : float, optional
        The longest a ``read()`` waits for the service's reply [s] (default :data:`DEFAULT_TIMEOUT_S`,
        50 ms: 50 periods at 1 kHz); past it the service is taken as lost (:class:`DeviceError`).
    connect_timeout_s : float
        For the TCP connection, the WebSocket handshake and the inventory [s].
    device_id : str, optional
        The Inverse3 to drive (default: the first one the service lists).
    service_version : {"3.5", "3.1"}
        The JSON format the service speaks: 3.5 (current) names the force ``vector``, 3.1 ``values``.
    ramp_s, hold_stiffness, hold_damping : float
        As :class:`~dsguide.devices.ForceDimensionDevice`: forces ramp in over ``ramp_s`` after
        ``open()``; the unused axis is held by this spring and damper [N/m, N s/m].
    """

    name = "Haply Inverse3"

    def __init__(
        self,
        axes=(0, 2),
        *,
        url: str = DEFAULT_URL,
        max_force: float = DEFAULT_MAX_FORCE,
        workspace=None,
        rate_hz: float = 1000.0,
        timeout_s: float | None = None,
        connect_timeout_s: float = 2.0,
        device_id: str | None = None,
        service_version: str = "3.5",
        ramp_s: float = 1.0,
        hold_stiffness: float = defaults.HOLD_STIFFNESS,
        hold_damping: float = defaults.HOLD_DAMPING,
    ):
        axes = device_axes("HaplyDevice", axes)
        self._relative = workspace is None
        if workspace is None:  # placed around the handle at open(); a placeholder until then
            workspace = (-WORKSPACE_HALF_WIDTH * np.ones(len(axes)), WORKSPACE_HALF_WIDTH * np.ones(len(axes)))
        super().__init__(len(axes), workspace, max_force, rate_hz)
        check_url(url)
        if service_version not in _FORCE_FIELD:
            raise UserError(f"HaplyDevice: service_version must be one of {sorted(_FORCE_FIELD)}, got {service_version!r}")
        timeout_s = DEFAULT_TIMEOUT_S if timeout_s is None else timeout_s
        for name, value in (("timeout_s", timeout_s), ("connect_timeout_s", connect_timeout_s)):
            if not (math.isfinite(value) and value > 0):
                raise UserError(f"HaplyDevice: {name} must be a positive number of seconds, got {value!r}")
        if not (ramp_s >= 0 and hold_stiffness >= 0 and hold_damping >= 0):
            raise UserError("HaplyDevice: ramp_s, hold_stiffness and hold_damping must be non-negative")
        self.axes, self.url = axes, url
        self._ix = list(axes)  # the task axes as an index, made once (read every tick)
        self.timeout_s, self.connect_timeout_s = float(timeout_s), float(connect_timeout_s)
        self.device_id = device_id
        self.service_version = service_version
        self.ramp_s = float(ramp_s)
        self.hold_stiffness, self.hold_damping = float(hold_stiffness), float(hold_damping)
        self.session_id: int | None = None
        self.handedness = ""
        self.exchanges = 0
        """Commands sent and answered since ``open()``."""
        self.reply_wait_s: collections.deque[float] = collections.deque(maxlen=REPLY_WAITS_KEPT)
        """How long each of the last :data:`REPLY_WAITS_KEPT` ``read()`` calls blocked for the service's reply [s]:
        ~0 when the reply came while the loop slept to its next tick, the whole round trip when it runs unpaced."""
        self._sock: socket.socket | None = None
        self._proto = None
        self._send_errors: tuple = (OSError, RuntimeError)  # with websockets' InvalidState once connected
        self._pending = False
        self._sent_at = 0.0
        self._inbox: list[str] = []
        self._partial: list[bytes] = []
        self._t0 = 0.0
        self._hold = np.zeros(3)
        self._p3, self._v3 = np.zeros(3), np.zeros(3)
        self._first = True

    @classmethod
    def for_scene(cls, scene, **options) -> HaplyDevice:
        """The device for a scene's task: 2-D on x and z (the unused y held), 3-D on x, y, z; the
        scene's rate; the force limit the smaller of :data:`DEFAULT_MAX_FORCE` and the scene's."""
        options.setdefault("max_force", min(DEFAULT_MAX_FORCE, float(scene.device["max_force"])))
        options.setdefault("rate_hz", float(scene.device["rate"]))
        return cls(axes=(0, 2) if scene.dim == 2 else (0, 1, 2), **options)

    # ------------------------------------------------------------------ the wire
    def _flush(self) -> None:
        for chunk in self._proto.data_to_send():
            if chunk:
                self._sock.sendall(chunk)

    def _send(self, payload: dict) -> None:
        try:
            self._proto.send_text(json.dumps(payload, separators=(",", ":")).encode())
            self._flush()
        except self._send_errors as exc:  # the socket's, and websockets' refusal to send on a closed connection
            raise DeviceError(f"{self.name}: sending to the Inverse Service at {self.url} failed ({exc}): it is lost") from exc
        self._sent_at = time.perf_counter()
        self._pending = True

    def _receive(self, timeout: float, what: str) -> str:
        """The next text message, waiting at most ``timeout`` [s]."""
        from websockets.frames import Opcode

        deadline = time.perf_counter() + timeout
        while not self._inbox:
            left = deadline - time.perf_counter()
            ready = select.select([self._sock], [], [], max(0.0, left))[0] if left > 0 else []
            if not ready:
                raise DeviceError(
                    f"{self.name}: no {what} from the Inverse Service at {self.url} within {1e3 * timeout:.0f} ms; "
                    "the service is lost (stopped, busy or unplugged)"
                )
            try:
                data = self._sock.recv(1 << 16)
            except OSError as exc:
                raise DeviceError(f"{self.name}: reading from the Inverse Service at {self.url} failed ({exc})") from exc
            if data:
                self._proto.receive_data(data)
            else:
                self._proto.receive_eof()
            for event in self._proto.events_received():
                self._take(event, Opcode)
            self._flush()  # pongs, close replies
            if not self._inbox and (not data or self._proto.close_expected()):
                code = self._proto.close_code
                raise DeviceError(
                    f"{self.name}: the Inverse Service at {self.url} closed the connection"
                    + (f" (code {code}{': ' + self._proto.close_reason if self._proto.close_reason else ''})" if code else "")
                )
        return self._inbox.pop(0)

    def _state(self, text: str, *, inventory: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """``(position, velocity)`` of our Inverse3 in a service message, checked."""
        try:
            msg = json.loads(text)
        except ValueError as exc:
            raise DeviceError(f"{self.name}: the Inverse Service sent a message that is not JSON ({exc}): {text[:80]!r}") from exc
        devices = msg.get("inverse3") if isinstance(msg, dict) else None
        if not isinstance(devices, list):
            raise DeviceError(f"{self.name}: a service message without an 'inverse3' list: {text[:120]!r}")
        if inventory:
            if not devices:
                raise DeviceError(f"{self.name}: the service at {self.url} lists no Inverse3 (plugged in, powered, calibrated?)")
            ids = [d.get("device_id") for d in devices if isinstance(d, dict)]
            if self.device_id is None:
                self.device_id = ids[0]
            elif self.device_id not in ids:
                raise DeviceError(f"{self.name}: no Inverse3 {self.device_id!r} on the service (it lists {ids})")
            self.session_id = msg.get("session_id")
        mine = next((d for d in devices if isinstance(d, dict) and d.get("device_id") == self.device_id), None)
        if mine is None:
            raise DeviceError(f"{self.name}: the Inverse3 {self.device_id!r} is no longer on the service (unplugged?)")
        if inventory:
            self.handedness = str((mine.get("config") or {}).get("handedness", ""))
        status = mine.get("status") or {}
        if status.get("ready") is False:
            raise DeviceError(f"{self.name}: the Inverse3 {self.device_id!r} reports it is not ready (status {status})")
        state = mine.get("state") or {}
        try:
            p = np.array([float(state["cursor_position"][k]) for k in "xyz"])
            v = np.array([float(state["cursor_velocity"][k]) for k in "xyz"])
        except (KeyError, TypeError, ValueError) as exc:
            raise DeviceError(f"{self.name}: a state without a numeric cursor_position and cursor_velocity ({exc!r})") from exc
        if not (np.isfinite(p).all() and np.isfinite(v).all()):
            raise DeviceError(f"{self.name}: the service reported a non-finite position or velocity ({p}, {v})")
        return p, v

    def _command(self, force3: np.ndarray) -> dict:
        vec = {"x": float(force3[0]), "y": float(force3[1]), "z": float(force3[2])}
        command = {"set_cursor_force": {_FORCE_FIELD[self.service_version]: vec}}
        msg: dict = {"inverse3": [{"device_id": self.device_id, "commands": command}]}
        if self._first:  # a one-shot handshake: the service shows the session under this name
            msg["session"] = {"configure": {"profile": {"name": PROFILE}}}
            self._first = False
        return msg

    # ------------------------------------------------------------------ lifecycle
    def _connect(self) -> None:
        """The TCP connection and the WebSocket handshake (nothing sent on the channel yet)."""
        try:
            from websockets.client import ClientProtocol
            from websockets.exceptions import InvalidState
            from websockets.uri import parse_uri
        except ImportError as exc:
            raise DeviceError(f"{self.name}: {exc}; {INSTALL_HINT}") from exc
        self._send_errors = (OSError, RuntimeError, InvalidState)
        host, port = check_url(self.url)
        try:
            sock = socket.create_connection((host, port), timeout=self.connect_timeout_s)
        except OSError as exc:
            why = exc.strerror or exc
            raise DeviceError(f"{self.name}: nothing answers at {self.url} ({why}); {SERVICE_HINT}") from exc
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)  # one small frame per tick: never wait to coalesce
        sock.setblocking(True)
        sock.settimeout(None)  # deadlines are select()'s
        self._sock, self._proto = sock, ClientProtocol(parse_uri(self.url), max_size=1 << 22)
        self._inbox, self._partial, self._pending, self._first = [], [], False, True
        try:
            self._handshake()
        except BaseException:
            self._drop()
            raise

    def _open(self) -> None:
        self._connect()
        self.exchanges = 0
        self.reply_wait_s.clear()
        try:
            p, v = self._state(self._receive(self.connect_timeout_s, "inventory"), inventory=True)
            self._hold, self._p3, self._v3 = p.copy(), p, v
            if self._relative:
                c = p[self._ix]
                lo, hi = c - WORKSPACE_HALF_WIDTH, c + WORKSPACE_HALF_WIDTH
                lo.flags.writeable = hi.flags.writeable = False
                self.workspace = (lo, hi)
            self._last_x = p[self._ix]
            self._t0 = time.perf_counter()
            self._send(self._command(np.zeros(3)))  # the exchange starts with zero force
        except BaseException:
            self._drop()
            raise

    def _handshake(self) -> None:
        from websockets.frames import Opcode
        from websockets.http11 import Response

        proto = self._proto
        proto.send_request(proto.connect())
        self._flush()
        deadline = time.perf_counter() + self.connect_timeout_s
        while True:
            left = deadline - time.perf_counter()
            if left <= 0 or not select.select([self._sock], [], [], left)[0]:
                raise DeviceError(f"{self.name}: the WebSocket handshake with {self.url} timed out; is that the Inverse Service?")
            data = self._sock.recv(1 << 16)
            if not data:
                raise DeviceError(f"{self.name}: {self.url} closed the connection during the handshake")
            proto.receive_data(data)
            done = False
            for event in proto.events_received():
                if isinstance(event, Response):
                    if proto.handshake_exc is not None:
                        raise DeviceError(f"{self.name}: {self.url} refused the WebSocket handshake ({proto.handshake_exc})")
                    done = True
                else:  # a frame in the same packet as the response: the inventory
                    self._take(event, Opcode)
            if done:
                return

    def _take(self, frame, opcode) -> None:
        """Keep a text message (assembled from its fragments); control frames are the protocol's."""
        if frame.opcode in (opcode.TEXT, opcode.CONT):
            self._partial.append(frame.data)
            if frame.fin:
                self._inbox.append(b"".join(self._partial).decode("utf-8", "replace"))
                self._partial.clear()

    def _emergency(self) -> None:
        """After a failure: one zero-force command without waiting for its reply (a hung service may still
        take it), then the connection is closed; the original error is the one to report."""
        if self._sock is not None:
            with contextlib.suppress(DeviceError):
                self._send(self._command(np.zeros(3)))
        self._drop()

    def _drop(self) -> None:
        sock, self._sock = self._sock, None
        if sock is not None:
            with contextlib.suppress(OSError):
                sock.close()
        self._pending = False

    def _close(self) -> None:
        if self._sock is None:
            return
        with contextlib.suppress(Exception):
            self._proto.send_close()
            self._flush()
        self._drop()

    # ------------------------------------------------------------------ I/O
    def _answer(self) -> None:
        """Take the reply to the outstanding command (the state the next tick uses)."""
        t = time.perf_counter()
        text = self._receive(self.timeout_s, "reply")
        self.reply_wait_s.append(time.perf_counter() - t)
        self._pending = False
        self.exchanges += 1
        self._p3, self._v3 = self._state(text)

    def _read(self):
        if self._sock is None:
            raise DeviceError(f"{self.name}: the connection to the Inverse Service is closed (lost earlier)")
        try:
            if not self._pending:  # read twice without a write: ask for a fresh state without changing the force
                self._send({"inverse3": [{"device_id": self.device_id, "commands": {_PROBE[self.service_version]: {}}}]})
            self._answer()
        except DeviceError:
            self._emergency()  # a lost service: zero if it still listens; close() then finds the socket gone
            raise
        t = time.perf_counter() - self._t0
        return t, self._p3[self._ix], self._v3[self._ix]

    def device_force(self, f, p, v, hold, ramp: float) -> np.ndarray:
        """The 3-D force sent for the guarded task force ``f`` (:func:`~dsguide.devices.base.held_axes_force`)."""
        return held_axes_force(f, self.axes, p, v, hold, self.hold_stiffness, self.hold_damping,
                               ramp if self.ramp_s > 0 else 1.0, self.max_force)  # fmt: skip

    def _write(self, f):
        if self._sock is None:
            raise DeviceError(f"{self.name}: the connection to the Inverse Service is closed (lost earlier)")
        ramp = (time.perf_counter() - self._t0) / self.ramp_s if self.ramp_s > 0 else 1.0
        full = self.device_force(f, self._p3, self._v3, self._hold, ramp)
        try:
            if self._pending:  # two writes without a read: take the first one's reply, one message in flight at most
                self._answer()
            self._send(self._command(full))
        except DeviceError:
            self._emergency()
            raise

    def _zero(self) -> None:
        """Zero force on all three axes, confirmed by the service's reply (the service is lost otherwise)."""
        if self._sock is None:
            return  # the service is gone: nothing can be sent, and nothing it no longer runs can push
        try:
            if self._pending:
                with contextlib.suppress(DeviceError):
                    self._answer()
            self._send(self._command(np.zeros(3)))
            self._answer()
        except DeviceError:
            self._emergency()
            raise
