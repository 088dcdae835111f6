"""``dsguide serve``: the browser app's web server (FastAPI + uvicorn; the extra ``app``).

``GET /`` is the page (plain HTML, JavaScript and a canvas shipped in ``dsguide/app/static``; no
build step), ``/static/...`` its files, ``GET /api/status`` a JSON health check, and ``/ws`` the
websocket: the page sends validated messages (:mod:`dsguide.app.protocol`), the server replies and
streams the live state at :data:`FRAME_HZ`. The haptic loop runs in its own thread at the device
rate, never in the event loop. The server binds to 127.0.0.1 unless told otherwise; one session
(one simulated device) is shared by the connected pages, as one device would be.
"""

# no ``from __future__ import annotations`` here: FastAPI reads the endpoint's annotations (WebSocket)

import asyncio
import contextlib
import json
import math
from importlib import resources
from pathlib import Path

from . import require_app
from .protocol import MAX_FRAME_BYTES, ProtocolError, parse_message
from .session import AppSession

__all__ = ["DEFAULT_HOST", "DEFAULT_PORT", "FRAME_HZ", "create_app", "serve"]

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8765
FRAME_HZ = 60.0
"""Rate of the state stream to the page [Hz] (the display rate; the loop runs at the device rate)."""


def _clean(obj):
    """JSON-safe: NaN and inf become null (the page's JSON.parse refuses them)."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    return obj


def create_app(session: "AppSession"):
    """The ASGI application around ``session``."""
    fastapi, _ = require_app()
    from fastapi import WebSocket, WebSocketDisconnect
    from fastapi.responses import HTMLResponse, JSONResponse, Response
    from fastapi.staticfiles import StaticFiles

    static = resources.files(__package__) / "static"

    @contextlib.asynccontextmanager
    async def lifespan(_app):
        yield
        session.close()  # the server stops: the loop stops with zero force

    app = fastapi.FastAPI(title="dsguide", docs_url=None, redoc_url=None, openapi_url=None, lifespan=lifespan)
    app.mount("/static", StaticFiles(directory=str(static)), name="static")
    clients: set = set()

    @app.get("/", response_class=HTMLResponse)
    def index() -> str:
        return (static / "index.html").read_text()

    @app.get("/favicon.ico")
    def favicon() -> Response:
        return Response(status_code=204)

    @app.get("/api/status")
    def status() -> JSONResponse:
        return JSONResponse(_clean({"ok": True, "clients": len(clients), "trial": session.trial is not None, **session.timing()}))

    async def send(ws, payload: dict) -> None:
        await ws.send_text(json.dumps(_clean(payload), separators=(",", ":")))

    @app.websocket("/ws")
    async def websocket(ws: WebSocket) -> None:
        streamer = None
        try:
            await ws.accept()
            clients.add(ws)
            await send(ws, session.hello())
            await send(ws, await asyncio.to_thread(session.guidance))
            if session.study is not None:
                await send(ws, session.study_message())

            async def stream() -> None:
                period = 1.0 / FRAME_HZ
                try:
                    while True:
                        state, events = await asyncio.to_thread(session.frame)
                        await send(ws, state)
                        for event in events:
                            for other in list(clients):
                                with contextlib.suppress(Exception):
                                    await send(other, event)
                        await asyncio.sleep(period)
                except (asyncio.CancelledError, WebSocketDisconnect):
                    raise
                except Exception as exc:  # never a silent freeze: the page is told, and the connection closed
                    with contextlib.suppress(Exception):
                        await send(ws, {"type": "error", "message": f"the server's state stream failed ({exc}); reload the page"})
                        await ws.close(code=1011)

            streamer = asyncio.create_task(stream())
            while True:
                message = await ws.receive()
                if message["type"] == "websocket.disconnect":
                    break
                raw = message.get("text")
                if raw is None:  # a binary frame: refused with a reply, the connection goes on
                    await send(ws, {"type": "error", "message": "binary frames are not accepted: send JSON text messages"})
                    continue
                try:
                    msg = parse_message(raw)
                except ProtocolError as exc:
                    await send(ws, {"type": "error", "message": str(exc)})
                    continue
                replies = session.handle(msg) if msg.type in ("hand", "ping") else await asyncio.to_thread(session.handle, msg)
                for reply in replies:
                    await send(ws, reply)
        except (WebSocketDisconnect, ConnectionError, RuntimeError):
            pass  # the client went away (RuntimeError: under a send, e.g. mid-greeting): nothing to report
        finally:
            if streamer is not None:
                streamer.cancel()
            clients.discard(ws)

    return app


def serve(session: "AppSession", *, host: str = DEFAULT_HOST, port: int = DEFAULT_PORT, on_ready=None) -> None:
    """Run the server until Ctrl-C (the loop is stopped with zero force on the way out)."""
    _, uvicorn = require_app()
    app = create_app(session)
    config = uvicorn.Config(app, host=host, port=port, log_level="warning", ws_max_size=MAX_FRAME_BYTES, lifespan="on")
    server = uvicorn.Server(config)
    if on_ready is not None:
        original = server.startup

        async def startup(sockets=None):
            await original(sockets=sockets)
            bound = server.servers[0].sockets[0].getsockname()[1] if server.servers else port
            shown = {"0.0.0.0": "127.0.0.1", "::": "::1", "": "127.0.0.1"}.get(host, host)  # every interface: this machine's
            on_ready(f"http://{f'[{shown}]' if ':' in shown else shown}:{bound}/")  # an IPv6 address in brackets

        server.startup = startup
    try:
        server.run()
    finally:
        session.close()


def static_dir() -> "Path":
    """Where the page's files are (for documentation and tests)."""
    return Path(str(resources.files(__package__) / "static"))
