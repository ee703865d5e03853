"""Routes of the dashboard page: sign-in, fleet, vehicle, faults, fault detail and its actions.

Pages read through the same services as the REST queries (:mod:`app.dashboard.service`); forms
POST urlencoded bodies (parsed here, no multipart dependency) with the session's CSRF token.
"""

from __future__ import annotations

import datetime as dt
import secrets
import urllib.parse
import uuid
from pathlib import Path
from typing import Annotated

from fastapi import APIRouter, Depends, Query, Request
from fastapi.responses import HTMLResponse, RedirectResponse, Response
from fastapi.templating import Jinja2Templates

from app.analysis import readback as analysis
from app.analysis.repository import OPEN_STATUSES
from app.api.body import FORM, has_body, read_body
from app.api.deps import DatabaseDep
from app.auth import service as auth
from app.core.errors import Conflict, Forbidden, InvalidInput, RidewatchError
from app.dashboard import service
from app.dashboard.schemas import RESOLUTIONS_S
from app.maintenance import service as maintenance
from app.models import utcnow
from app.web import charts, view
from app.web import session as sessions
from app.web.session import LOGIN_COOKIE, LOGIN_TTL_S, SESSION_COOKIE, SESSION_TTL_S, WebSession
from detectors import vocabulary
from detectors.prognosis import MIN_WINDOWS
from model.parameters import CORNERS

router = APIRouter(prefix="/dashboard", include_in_schema=False)
templates = Jinja2Templates(directory=Path(__file__).parent / "templates")
#: Faults listed on the fleet page (open and acknowledged, newest first).
FLEET_PAGE_FAULTS = 50
#: Windows listed on a vehicle's page (the span's latest).
PAGE_WINDOWS = 50
#: The faults page's default filter: open and acknowledged.
UNRESOLVED = "unresolved"
#: The largest form: a fault action's note (2000 characters, up to 9 bytes each urlencoded),
#: its CSRF token and the page to go back to.
FORM_MAX_BODY_BYTES = 24 * 1024
#: The most fields a form holds (ours hold at most three: csrf_token, note, back).
FORM_MAX_FIELDS = 20


def _when(value: dt.datetime | None) -> str:
    return value.strftime("%Y-%m-%d %H:%M UTC") if value else "—"


def _ago(value: dt.datetime | None) -> str:
    if value is None:
        return "never"
    s = (utcnow() - value).total_seconds()
    for unit, size in (("d", 86400), ("h", 3600), ("min", 60)):
        if abs(s) >= size:
            return f"{s / size:.0f} {unit} ago"
    return "just now"


def _signed(value: float, digits: int = 0) -> str:
    """+12 / −3 with a true minus sign."""
    return f"{value:+.{digits}f}".replace("-", "\u2212")


def _span(days: float | None) -> str:
    """A data-time span in days as words: 0.004 -> 6 min, 0.3 -> 7.2 h, 3 -> 3.0 days."""
    if days is None:
        return "—"
    for unit, size in (("days", 1.0), ("h", 1 / 24), ("min", 1 / 1440)):
        if days >= size:
            return f"{days / size:.1f} {unit}" if unit != "min" else f"{days / size:.0f} min"
    return f"{days * 86400:.0f} s"


def _quantity(name: str) -> str:
    """A column name as words: wheel_hop_frequency_hz -> wheel-hop frequency."""
    return name.removesuffix("_hz").replace("wheel_hop", "wheel-hop").replace("_", " ")


templates.env.filters.update(when=_when, ago=_ago, signed=_signed, quantity=_quantity,
                             span=_span, label=lambda s: str(s).replace("_", " ") if s else "")
#: The templates name the fault parameters, kinds and quantities from the one table.
templates.env.globals["vocabulary"] = vocabulary


def _web_session(request: Request, database: DatabaseDep) -> WebSession | None:
    with database.read() as session:
        return sessions.verify(request.app.state.web_secret, request.cookies.get(SESSION_COOKIE),
                               session, request.app.state.admin_token_hash)


WebSessionDep = Annotated[WebSession | None, Depends(_web_session)]


async def _form(request: Request) -> dict[str, str]:
    """The urlencoded form of a POST, read within :data:`FORM_MAX_BODY_BYTES` (413) and at most
    :data:`FORM_MAX_FIELDS` fields (422); an empty body is an empty form."""
    if not has_body(request.headers):
        return {}
    body = (await read_body(request, FORM_MAX_BODY_BYTES, FORM)).decode("utf-8", "replace")
    try:
        fields = urllib.parse.parse_qs(body, max_num_fields=FORM_MAX_FIELDS)
    except ValueError:
        raise InvalidInput(f"a form holds at most {FORM_MAX_FIELDS} fields") from None
    return {k: v[0] for k, v in fields.items()}


FormDep = Annotated[dict[str, str], Depends(_form)]


def _query(request: Request, changes: dict[str, str | None]) -> str:
    """The page's query string with ``changes`` (None removes a parameter)."""
    params = dict(request.query_params) | changes
    return urllib.parse.urlencode({k: v for k, v in params.items() if v is not None})


def _render(request: Request, name: str, web: WebSession | None, status_code: int = 200,
            **context) -> HTMLResponse:
    csrf = web.csrf_token(request.app.state.web_secret) if web else None
    return templates.TemplateResponse(request, name, {
        "web": web, "csrf": csrf, "is_admin": bool(web and web.principal.role == "admin"),
        "query": lambda changes: _query(request, changes), **context},
        status_code=status_code)


def _to_login() -> RedirectResponse:
    return RedirectResponse("/dashboard/login", status_code=303)


def _secure(request: Request) -> bool:
    return request.url.scheme == "https"


def _check_csrf(request: Request, web: WebSession, form: dict[str, str]) -> None:
    if not sessions.tokens_match(form.get("csrf_token"),
                                 web.csrf_token(request.app.state.web_secret)):
        raise Forbidden("the form's CSRF token is missing or wrong; reload the page",
                        field="csrf_token")


# --- sign-in ---------------------------------------------------------------------------------

@router.get("/login")
def login_form(request: Request, web: WebSessionDep, error: str | None = None) -> Response:
    nonce = secrets.token_urlsafe(16)
    response = _render(request, "login.html", None, error=error,
                       login_token=sessions.login_token(request.app.state.web_secret, nonce))
    response.set_cookie(LOGIN_COOKIE, nonce, max_age=LOGIN_TTL_S, httponly=True,
                        samesite="strict", secure=_secure(request), path="/dashboard")
    return response


@router.post("/login")
def login(request: Request, database: DatabaseDep, form: FormDep) -> Response:
    secret = request.app.state.web_secret
    nonce = request.cookies.get(LOGIN_COOKIE, "")
    if not nonce or not sessions.tokens_match(form.get("login_token"),
                                              sessions.login_token(secret, nonce)):
        return RedirectResponse("/dashboard/login?error=expired", status_code=303)
    key = form.get("api_key", "").strip()
    try:
        with database.read() as session:
            principal = auth.authenticate(session, key, request.app.state.admin_token_hash)
    except RidewatchError:
        return RedirectResponse("/dashboard/login?error=unknown", status_code=303)
    if principal.role not in ("reader", "admin"):
        return RedirectResponse("/dashboard/login?error=device", status_code=303)
    response = RedirectResponse("/dashboard", status_code=303)
    response.set_cookie(SESSION_COOKIE, sessions.issue(secret, principal, key),
                        max_age=SESSION_TTL_S, httponly=True, samesite="strict",
                        secure=_secure(request), path="/dashboard")
    response.delete_cookie(LOGIN_COOKIE, path="/dashboard")
    return response


@router.post("/logout")
def logout(request: Request, web: WebSessionDep, form: FormDep) -> Response:
    if web is not None:
        _check_csrf(request, web, form)
    response = _to_login()
    response.delete_cookie(SESSION_COOKIE, path="/dashboard")
    return response


# --- pages -----------------------------------------------------------------------------------

@router.get("")
def fleet_page(request: Request, web: WebSessionDep, database: DatabaseDep,
               status: str | None = None, sort: str = "status", cursor: str | None = None
               ) -> Response:
    if web is None:
        return _to_login()
    with database.read() as session:
        page = service.fleet(session, status=status or None, sort=sort, cursor=cursor, limit=100)
        open_faults = service.faults(session, status=OPEN_STATUSES, limit=FLEET_PAGE_FAULTS)
    return _render(request, "fleet.html", web, page=page, status=status, sort=sort,
                   open_faults=open_faults.items, more_faults=open_faults.next_cursor is not None)


@router.get("/vehicles/{vehicle_id}")
def vehicle_page(request: Request, vehicle_id: str, web: WebSessionDep, database: DatabaseDep,
                 position: str | None = None, resolution: str = view.AUTO,
                 preset: Annotated[str | None, Query(alias="range")] = None,
                 from_: Annotated[str | None, Query(alias="from")] = None,
                 to: str | None = None, refresh: int | None = None) -> Response:
    """A vehicle: corners, trends over the chosen span (a preset, or from/to), prognosis,
    transfer functions, the corner's windows (each opens its spectra), faults, coverage."""
    if web is None:
        return _to_login()
    with database.read() as session:
        health = analysis.health(session, vehicle_id)
        faults = service.faults(session, vehicle_id=vehicle_id, limit=20).items
        open_positions = [f.position for f in faults if f.status != "resolved"]
        position = (position if position in CORNERS else
                    open_positions[0] if open_positions else CORNERS[0])
        latest = health.analyzed_through or utcnow()
        shown = view.span(latest, preset, from_, to, service.MAX_RANGE)
        extent = service.window_extent(session, vehicle_id, position, shown.since, shown.until)
        chosen = (resolution if resolution in RESOLUTIONS_S else
                  view.auto_resolution(extent[1] - extent[0] if extent else dt.timedelta(0)))
        trend = service.trend(session, vehicle_id, position, chosen, since=shown.since,
                              until=shown.until)
        windows = service.corner_windows(session, vehicle_id, position, shown.since,
                                         shown.until, limit=PAGE_WINDOWS)
        coverage = service.coverage(session, vehicle_id, since=latest - dt.timedelta(days=14),
                                    until=latest + dt.timedelta(days=1))
        transfer = service.corner_transfer(session, vehicle_id, position)
        events = maintenance.list_events(session, vehicle_id, since=shown.since,
                                         until=shown.until + dt.timedelta(seconds=1)).items
        row = next((v for v in service.fleet(session, prefix=vehicle_id, limit=1000).items
                    if v.vehicle_id == vehicle_id), None)
    # every chart's annotations: the corner's faults and the vehicle's maintenance events
    annotations = (charts.fault_annotations([f for f in faults if f.position == position])
                   + charts.event_annotations(events))
    return _render(request, "vehicle.html", web, vehicle_id=vehicle_id, health=health, row=row,
                   faults=faults, position=position, positions=CORNERS, span=shown,
                   resolution=resolution if resolution in RESOLUTIONS_S else view.AUTO,
                   shown_resolution=chosen, resolutions=[view.AUTO, *RESOLUTIONS_S],
                   presets=list(view.PRESETS), refresh=view.refresh_s(refresh),
                   refresh_choices=view.REFRESH_S, windows=windows, max_windows=PAGE_WINDOWS,
                   min_windows=MIN_WINDOWS, coverage=coverage.days[::-1],
                   trend_charts=charts.trend_charts(trend, annotations),
                   transfer_charts=charts.transfer_charts(transfer, "latest window")
                   if transfer else [])


@router.get("/vehicles/{vehicle_id}/windows/{position}/{started_at}")
def window_page(request: Request, vehicle_id: str, position: str, started_at: dt.datetime,
                web: WebSessionDep, database: DatabaseDep) -> Response:
    """One window: its measured spectra against the fitted model and the baseline's."""
    if web is None:
        return _to_login()
    with database.read() as session:
        found = service.window_spectrum(session, vehicle_id, position, started_at)
    return _render(request, "window.html", web, vehicle_id=vehicle_id, spectrum=found,
                   spectrum_charts=charts.spectrum_charts(found))


@router.get("/faults")
def faults_page(request: Request, web: WebSessionDep, database: DatabaseDep,
                status: str | None = UNRESOLVED, cursor: str | None = None) -> Response:
    if web is None:
        return _to_login()
    status = status if status in (UNRESOLVED, "open", "acknowledged", "resolved") else None
    with database.read() as session:
        page = service.faults(session, status=OPEN_STATUSES if status == UNRESOLVED else status,
                              limit=50, cursor=cursor)
    return _render(request, "faults.html", web, page=page, status=status)


@router.get("/faults/{fault_id}")
def fault_page(request: Request, fault_id: uuid.UUID, web: WebSessionDep,
               database: DatabaseDep, message: str | None = None) -> Response:
    if web is None:
        return _to_login()
    with database.read() as session:
        detail = service.fault_detail(session, fault_id)
    return _render(request, "fault.html", web, fault=detail, message=message,
                   transfer_charts=charts.transfer_charts(detail.transfer_functions,
                                                          "fault's current level"))


@router.post("/faults/{fault_id}/{action}")
def fault_action(request: Request, fault_id: uuid.UUID, action: str, web: WebSessionDep,
                 database: DatabaseDep, form: FormDep) -> Response:
    if web is None:
        return _to_login()
    _check_csrf(request, web, form)
    if action not in ("acknowledge", "resolve"):
        return Response(status_code=404)
    auth.require_role(web.principal, "admin")
    note = form.get("note") or None
    message = "acknowledged" if action == "acknowledge" else "resolved"
    try:
        with database.write() as session:
            getattr(service, action)(session, fault_id, web.principal, note)
    except Conflict as exc:
        message = exc.message
    back = form.get("back", "")
    target = back if back.startswith("/dashboard/") and "//" not in back[1:] else \
        f"/dashboard/faults/{fault_id}"
    sep = "&" if "?" in target else "?"
    return RedirectResponse(f"{target}{sep}{urllib.parse.urlencode({'message': message})}",
                            status_code=303)
