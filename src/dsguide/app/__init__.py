"""The browser app, ``dsguide serve`` (the extra ``app``): protocol, session, study mode, server, page."""

from __future__ import annotations

from .._names import APP_DEVICES as DEVICES

__all__ = ["DEVICES", "require_app"]


def require_app():
    """Import FastAPI and uvicorn (pydantic comes with FastAPI), or raise an ``ImportError`` that says what to install."""
    try:
        import fastapi
        import pydantic  # noqa: F401  (the protocol's validation)
        import uvicorn
    except ImportError as exc:
        raise ImportError(
            f"dsguide serve needs the extra 'app': pip install 'dsguide[app]' (FastAPI, uvicorn, websockets; {exc})"
        ) from exc
    return fastapi, uvicorn
