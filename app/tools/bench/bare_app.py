"""Baselines of ``ridewatch bench ingest``: bare FastAPI endpoints that parse and discard.

* ``/bare``: FastAPI as it comes, ``await request.json()`` (the standard
  library's parser): what a plain FastAPI endpoint costs to take the body in.
* ``/bare-orjson``: the same with the service's own parser (orjson), the
  strictest baseline: the ratio against it is everything the service adds
  beyond parsing (authentication, validation, conversion, fingerprint, SQL,
  commit).
"""

from __future__ import annotations

import orjson
from fastapi import FastAPI, Request


def create_bare_app() -> FastAPI:
    app = FastAPI()

    @app.post("/bare", status_code=201)
    async def bare(request: Request) -> dict:
        await request.json()
        return {"status": "discarded"}

    @app.post("/bare-orjson", status_code=201)
    async def bare_orjson(request: Request) -> dict:
        orjson.loads(await request.body())
        return {"status": "discarded"}

    @app.get("/readyz")
    async def readyz() -> dict:
        return {"status": "ready"}

    return app
