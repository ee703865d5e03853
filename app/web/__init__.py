"""The built-in dashboard page: server-rendered (Jinja2), plots as inline SVG, no external
requests. ``install(app)`` adds its routes under /dashboard, its static files and the security
headers of its responses."""

from __future__ import annotations

from pathlib import Path

from fastapi import FastAPI
from fastapi.staticfiles import StaticFiles

from app.web.pages import router
from app.web.security import SecurityHeaders
from app.web.session import session_secret

STATIC_DIR = Path(__file__).parent / "static"


def install(app: FastAPI) -> None:
    """Mount the page on ``app``."""
    app.state.web_secret = session_secret()
    app.include_router(router)
    app.mount("/dashboard/static", StaticFiles(directory=STATIC_DIR), name="dashboard-static")
    app.add_middleware(SecurityHeaders, prefix="/dashboard")
