"""``dsguide serve``: the browser app's web server (FastAPI + uvicorn; the extra ``app``).

``GET /`` is the page (plain HTML, JavaScript and a canvas shipped in ``dsguide/app/static``; no
build step), ``/static/...`` its files, ``GET /api/status`` a JSON health check, and ``/ws`` the
websocket: the page sends validated messages (:mod:`dsguide.app.protocol`), the server replies and
streams the live state at :data:`FRAME_HZ`. The haptic loop runs in its own thread at the device
rate, never in the event loop; a ticker of the server's own watches every trial for its goal,
collision and time limit whether or not a page is connected.

**Who may talk to it** (:class:`Access`): the server binds to 127.0.0.1 unless told otherwise. Every
request's ``Host`` must name this machine when it listens on loopback (a page elsewhere cannot reach
it by DNS rebinding), a websocket's ``Origin`` must be the app's own page (any other web page open in
the browser is refused), and off loopback every request but the page's static files needs the token
``dsguide serve`` prints in its URL. **Who controls**: one session (one device) is shared by the
connected pages, as one device would be; the first page holds the controls, the others watch (they
see everything and are told why their actions are refused) and the oldest takes over when it closes.
"""

# no ``from __future__ import annotations`` here: FastAPI reads the endpoint's annotations (WebSocket)

import asyncio
import contextlib
import hmac
import ipaddress
import json
import logging
import math
import re
import secrets
import socket
from importlib import resources
from pathlib import Path
from urllib.parse import parse_qs

from ..io import atomic_write_json
from . import require_app
from .protocol import MAX_FRAME_BYTES, ProtocolError, parse_message
from .session import AppSession

__all__ = ["DEFAULT_HOST", "DEFAULT_PORT", "FRAME_HZ", "LOOPBACK_HOSTS", "Access", "create_app", "new_token", "serve"]

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8765
FRAME_HZ = 60.0
"""Rate of the state stream to the pages and of the trial watcher [Hz] (the loop runs at the device rate)."""
LOOPBACK_HOSTS = ("127.0.0.1", "localhost", "::1")
_PRIVATE = ("error", "pong")
"""Replies only the page that sent the message gets; every other reply is shown on every page."""
_log = logging.getLogger("dsguide.app")


def _clean(obj):
    """JSON-safe: NaN and inf become null (the page's JSON.parse refuses them)."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    return obj


def new_token() -> str:
    """A fresh access token (128 random bits, URL-safe)."""
    return secrets.token_urlsafe(16)


def _hostname(host_header: str) -> str:
    """``Host`` without its port (``[::1]:8765`` -> ``::1``)."""
    if host_header.startswith("["):
        return host_header[1 : host_header.find("]")]
    return host_header.rsplit(":", 1)[0] if host_header.count(":") == 1 else host_header


def is_loopback(name: str) -> bool:
    """``localhost`` or an IP literal of the loopback network (``127.0.0.1``, ``127.1.2.3``, ``::1``) — not a
    name that merely starts with ``127.`` (``127.evil.example`` is anyone's)."""
    if name == "localhost":
        return True
    try:
        return ipaddress.ip_address(name).is_loopback
    except ValueError:
        return False


class Access:
    """The checks every request passes (see the module).

    Parameters
    ----------
    host : str
        The interface the server binds.
    token : str, optional
        Required (``?token=``) on the page, the status and the websocket; default: a new one off
        loopback, none on loopback.
    """

    def __init__(self, host: str = DEFAULT_HOST, token: str | None = None):
        self.loopback = is_loopback(host)
        self.token = token if token is not None else (None if self.loopback else new_token())

    def refuse(self, headers: dict, query: str, *, websocket: bool, static: bool = False) -> str | None:
        """Why this request is refused, or None."""
        host = headers.get("host", "")
        if self.loopback and not is_loopback(_hostname(host)):
            return f"the Host {host!r} is not this machine: the app answers only requests for 127.0.0.1, localhost or [::1]"
        origin = headers.get("origin")
        if websocket and origin is not None and origin not in (f"http://{host}", f"https://{host}"):
            return f"the page at {origin!r} is not this app's page: only the page the app serves may connect"
        if self.token and not static:
            given = parse_qs(query).get("token", [""])[0]
            if not hmac.compare_digest(given.encode(), self.token.encode()):
                return "this server needs its token: open the URL `dsguide serve` printed (it ends in ?token=...)"
        return None

    def middleware(self, app):
        """An ASGI wrapper that applies :meth:`refuse` to every HTTP request and websocket."""

        async def guarded(scope, receive, send):
            if scope["type"] not in ("http", "websocket"):
                return await app(scope, receive, send)
            headers = {k.decode("latin-1").lower(): v.decode("latin-1") for k, v in scope.get("headers", [])}
            path = scope.get("path", "")
            static = path.startswith("/static/") or path == "/favicon.ico"
            why = self.refuse(
                headers, scope.get("query_string", b"").decode("latin-1"), websocket=scope["type"] == "websocket", static=static
            )
            if why is None:
                return await app(scope, receive, send)
            _log.warning("refused %s %s: %s", scope["type"], path, why)
            if scope["type"] == "websocket":
                await receive()  # websocket.connect
                return await send({"type": "websocket.close", "code": 1008, "reason": why[:120]})
            body = (why + "\n").encode()
            await send(
                {"type": "http.response.start", "status": 403, "headers": [(b"content-type", b"text/plain; charset=utf-8")]}
            )
            await send({"type": "http.response.body", "body": body})

        return guarded


_CLIENT_ID = re.compile(r"[A-Za-z0-9_-]{8,64}")
"""A page's id (``?client=``: random, kept by the tab across its reloads)."""


def _kind(raw: str) -> str | None:
    """The ``type`` of a refused message, if it has one (the page learns what was refused)."""
    with contextlib.suppress(ValueError, TypeError, AttributeError, RecursionError):
        kind = json.loads(raw).get("type")
        return kind if isinstance(kind, str) and len(kind) <= 32 else None
    return None


class _Client:
    """One connected page: its id, its outbox (events in order, the latest state) and its sender task."""

    def __init__(self, ws, cid: str | None = None):
        self.ws = ws
        self.cid = cid
        self.events: list[dict] = []
        self.state: dict | None = None
        self.wake = asyncio.Event()
        self.task: asyncio.Task | None = None

    def push(self, payload: dict) -> None:
        self.events.append(payload)
        self.wake.set()

    async def run(self) -> None:
        while True:
            await self.wake.wait()
            self.wake.clear()
            events, self.events = self.events, []
            state, self.state = self.state, None
            for payload in (*events, *((state,) if state is not None else ())):
                await self.ws.send_text(json.dumps(_clean(payload), separators=(",", ":")))


def create_app(session: "AppSession", *, access: "Access | None" = None):
    """The ASGI application around ``session`` (``access``: default :class:`Access` on loopback)."""
    fastapi, _ = require_app()
    from fastapi import WebSocket, WebSocketDisconnect
    from fastapi.responses import HTMLResponse, JSONResponse, Response
    from fastapi.staticfiles import StaticFiles

    access = access or Access()
    static = resources.files(__package__) / "static"
    clients: list[_Client] = []  # in order of arrival; clients[0] holds the controls

    def broadcast(payload: dict) -> None:
        for c in clients:
            c.push(payload)

    async def ticker() -> None:
        """Watch the trial at FRAME_HZ (its goal, collision, time limit, hands off) and stream the state."""
        period, last_error = 1.0 / FRAME_HZ, None
        while True:
            try:
                state, events = await asyncio.to_thread(session.frame)
                for event in events:
                    broadcast(event)
                for c in clients:
                    c.state = state
                    c.wake.set()
                last_error = None
            except asyncio.CancelledError:
                raise
            except Exception as exc:  # never a silent freeze: the pages are told, the trial is void, the loop stopped
                _log.exception("the trial watcher failed")
                with contextlib.suppress(Exception):
                    await asyncio.to_thread(session.close)
                if str(exc) != last_error:
                    broadcast({"type": "error", "message": f"the server's trial watcher failed ({exc}); the trial was stopped"})
                last_error = str(exc)
            await asyncio.sleep(period)

    @contextlib.asynccontextmanager
    async def lifespan(_app):
        task = asyncio.create_task(ticker())
        try:
            yield
        finally:
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await task
            session.close()  # the server stops: the loop stops with zero force

    app = fastapi.FastAPI(title="dsguide", docs_url=None, redoc_url=None, openapi_url=None, lifespan=lifespan)
    app.mount("/static", StaticFiles(directory=str(static)), name="static")

    @app.get("/", response_class=HTMLResponse)
    def index() -> str:
        return (static / "index.html").read_text()

    @app.get("/favicon.ico")
    def favicon() -> Response:
        return Response(status_code=204)

    @app.get("/api/status")
    def status() -> JSONResponse:
        return JSONResponse(_clean({"ok": True, "clients": len(clients), "trial": session.trial is not None, **session.timing()}))

    owner_file = session.out / "control.json"  # the page (a tab's id) that holds the controls, across restarts
    try:
        owner = str(json.loads(owner_file.read_text())["client"])
    except (OSError, ValueError, KeyError, TypeError):
        owner = None
    control = {"client": None, "owner": owner}

    def role(client: _Client, text: str | None = None) -> dict:
        has = control["client"] is client
        text = text or ("this page has the controls" if has else "another page has the controls: this one watches")
        return {"type": "role", "role": "control" if has else "watch", "message": text}

    def grant(client: _Client, *, owner: bool, told: str | None = None) -> None:
        """Give ``client`` the controls (``owner``: it keeps them across its reloads and the server's restarts)."""
        before = control["client"]
        control["client"] = client
        if owner and client.cid is not None:
            control["owner"] = client.cid
            with contextlib.suppress(OSError):
                atomic_write_json(owner_file, {"client": client.cid})
        if before is not None and before is not client:
            before.push(role(before, told or "another page took the controls: this one watches"))
        client.push(role(client))

    async def handle(client: _Client, raw: str | None) -> None:
        if raw is None:  # a binary frame: refused with a reply, the connection goes on
            client.push({"type": "error", "message": "binary frames are not accepted: send JSON text messages"})
            return
        try:
            msg = parse_message(raw)
        except ProtocolError as exc:
            client.push({"type": "error", "message": str(exc), "for": _kind(raw)})
            return
        if msg.type == "take_control":  # a person's deliberate choice on a watching page, never mid-trial
            if control["client"] is client:
                client.push(role(client))
            elif session.trial is not None:
                why = "a trial is running on the controlling page: take the controls after it"
                client.push({"type": "error", "message": why, "for": "take_control"})
            else:
                grant(client, owner=True)
            return
        if control["client"] is not client and msg.type != "ping":
            why = "another page has the controls: this page only watches (press 'Take the controls' between trials)"
            client.push({"type": "error", "message": why, "for": msg.type, "watching": True})
            return
        try:
            replies = session.handle(msg) if msg.type in ("hand", "ping") else await asyncio.to_thread(session.handle, msg)
        except Exception as exc:  # a fault of the server's, not the page's: said, logged, and the connection goes on
            _log.exception("handling %s failed", msg.type)
            why = f"the server failed on '{msg.type}' ({type(exc).__name__}: {exc}); nothing was changed"
            replies = [{"type": "error", "message": why}]
        for reply in replies:
            if reply["type"] == "error":
                reply.setdefault("for", msg.type)
            (client.push if reply["type"] in _PRIVATE else broadcast)(reply)

    @app.websocket("/ws")
    async def websocket(ws: WebSocket) -> None:
        cid = ws.query_params.get("client")
        client = _Client(ws, cid if cid and _CLIENT_ID.fullmatch(cid) else None)
        try:
            await ws.accept()
            clients.append(client)
            client.task = asyncio.create_task(client.run())
            client.push(session.hello())  # its role follows (a "role" message) once it is decided
            client.push(await asyncio.to_thread(session.guidance))
            if control["client"] is None:
                grant(client, owner=control["owner"] is None or client.cid == control["owner"])
            elif client.cid is not None and client.cid == control["owner"] and session.trial is None:
                grant(client, owner=True, told="the page that holds the controls is back: this one watches")  # a reload
            else:
                client.push(role(client))
            client.push(session.study_message() if session.study is not None else {"type": "study", "participant": None})
            for note in (session.resume_error, session.notice):
                if note:
                    client.push({"type": "error", "message": note})
            session.resume_error = session.notice = None  # said once
            while True:
                message = await ws.receive()
                if message["type"] == "websocket.disconnect":
                    break
                await handle(client, message.get("text"))
                if client.task.done():  # the sender failed (the page went away mid-send)
                    break
        except (WebSocketDisconnect, ConnectionError, RuntimeError):
            pass  # the client went away (RuntimeError: under a send, e.g. mid-greeting): nothing to report
        finally:
            was_control = control["client"] is client
            with contextlib.suppress(ValueError):
                clients.remove(client)
            if client.task is not None:
                client.task.cancel()
            if was_control:  # its hand is released, its trial void; the oldest page left takes the controls
                control["client"] = None
                for event in await asyncio.to_thread(session.page_left):
                    broadcast(event)
                if clients:
                    grant(clients[0], owner=False)  # the owner, when it comes back, takes them again

    return access.middleware(app)


def page_url(host: str, port: int, token: str | None) -> str:
    """The URL a browser opens (an IPv6 address in brackets; every interface: this machine's)."""
    shown = {"0.0.0.0": "127.0.0.1", "::": "::1", "": "127.0.0.1"}.get(host, host)
    return f"http://{f'[{shown}]' if ':' in shown else shown}:{port}/" + (f"?token={token}" if token else "")


def serve(
    session: "AppSession", *, host: str = DEFAULT_HOST, port: int = DEFAULT_PORT, token: str | None = None, on_ready=None
) -> None:
    """Run the server until Ctrl-C (the loop is stopped with zero force on the way out)."""
    _, uvicorn = require_app()
    access = Access(host, token)
    app = create_app(session, access=access)
    config = uvicorn.Config(app, host=host, port=port, log_level="warning", ws_max_size=MAX_FRAME_BYTES, lifespan="on")
    server = uvicorn.Server(config)
    if on_ready is not None:
        original = server.startup

        async def startup(sockets=None):
            await original(sockets=sockets)
            bound = server.servers[0].sockets[0].getsockname()[1] if server.servers else port
            on_ready(page_url(host, bound, access.token))
            if host in ("0.0.0.0", "::", ""):  # from another machine: this one's name
                on_ready(page_url(socket.gethostname(), bound, access.token) + " (from another machine)")

        server.startup = startup
    try:
        server.run()
    finally:
        session.close()


def static_dir() -> "Path":
    """Where the page's files are (for documentation and tests)."""
    return Path(str(resources.files(__package__) / "static"))
