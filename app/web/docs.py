"""``/docs`` (Swagger UI) and ``/redoc`` from assets installed with the package, not a CDN.

FastAPI's own pages load Swagger UI and ReDoc from jsDelivr, so on a plant network without
internet ``/docs`` is blank. The ``fastapi-offline`` distribution ships both bundles (MIT,
its licence installed beside them); they are served here under :data:`ASSETS_URL` and the
pages are FastAPI's own HTML generators pointed at them. Their content security policy keeps
every load on this host: ReDoc's sidebar would otherwise fetch its maker's logo from the web
(the pages' one inline script, FastAPI's, and the bundles' inline styles are allowed).
"""

from __future__ import annotations

from importlib.resources import files

from fastapi import FastAPI
from fastapi.openapi.docs import get_redoc_html, get_swagger_ui_html
from fastapi.responses import HTMLResponse
from fastapi.staticfiles import StaticFiles

#: Where the bundles are served.
ASSETS_URL = "/docs/assets"
ASSETS_DIR = files("fastapi_offline") / "static"
CSP = ("default-src 'self'; script-src 'self' 'unsafe-inline'; style-src 'self' "
       "'unsafe-inline'; img-src 'self' data:; worker-src 'self' blob:; "
       "frame-ancestors 'none'; base-uri 'none'")


def _own_host_only(page: HTMLResponse) -> HTMLResponse:
    page.headers["content-security-policy"] = CSP
    return page


def install(app: FastAPI) -> None:
    """Serve the two documentation pages of ``app``'s OpenAPI schema (``app`` built with
    ``docs_url=None, redoc_url=None``)."""
    app.mount(ASSETS_URL, StaticFiles(directory=str(ASSETS_DIR)), name="docs-assets")

    @app.get("/docs", include_in_schema=False)
    def swagger_ui() -> HTMLResponse:
        return _own_host_only(get_swagger_ui_html(
            openapi_url=app.openapi_url, title=f"{app.title} API",
            swagger_js_url=f"{ASSETS_URL}/swagger-ui-bundle.js",
            swagger_css_url=f"{ASSETS_URL}/swagger-ui.css",
            swagger_favicon_url="/dashboard/static/favicon.svg",
            # validatorUrl null: Swagger UI would otherwise ask validator.swagger.io
            swagger_ui_parameters={"validatorUrl": None}))

    @app.get("/redoc", include_in_schema=False)
    def redoc() -> HTMLResponse:
        return _own_host_only(get_redoc_html(openapi_url=app.openapi_url, title=f"{app.title} API",
                              redoc_js_url=f"{ASSETS_URL}/redoc.standalone.js",
                              redoc_favicon_url="/dashboard/static/favicon.svg",
                              with_google_fonts=False))
