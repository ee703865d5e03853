"""Typed dependencies: a route says in its signature what it needs.

``WriteSession`` is a transaction committed when the route function returns
and before the response is sent (``scope="function"``), so a 2xx always
means committed. The credential dependencies authenticate in a short read
transaction of their own, before the request body is read.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Annotated

from fastapi import Depends, Path, Request
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer
from sqlalchemy.orm import Session

from app.auth import service as auth
from app.auth.service import Principal
from app.core.config import Settings
from app.core.db import Database
from app.core.errors import RateLimited
from app.core.ratelimit import TokenBucket, retry_after_header

bearer = HTTPBearer(auto_error=False, description="A device token or an API key.")


def get_database(request: Request) -> Database:
    return request.app.state.database


def get_settings(request: Request) -> Settings:
    return request.app.state.settings


DatabaseDep = Annotated[Database, Depends(get_database)]
SettingsDep = Annotated[Settings, Depends(get_settings)]


def write_session(database: DatabaseDep) -> Iterator[Session]:
    with database.write() as session:
        yield session


def read_session(database: DatabaseDep) -> Iterator[Session]:
    with database.read() as session:
        yield session


WriteSession = Annotated[Session, Depends(write_session, scope="function")]
ReadSession = Annotated[Session, Depends(read_session, scope="function")]


def principal(request: Request, database: DatabaseDep,
              credentials: Annotated[HTTPAuthorizationCredentials | None, Depends(bearer)]
              ) -> Principal:
    with database.read() as session:
        return auth.authenticate(session, credentials.credentials if credentials else None,
                                 request.app.state.admin_token_hash)


PrincipalDep = Annotated[Principal, Depends(principal)]


def device(request: Request, caller: PrincipalDep) -> Principal:
    """A device token, within its upload rate."""
    auth.require_role(caller, "device")
    limiter: TokenBucket = request.app.state.upload_limiter
    wait_s = limiter.take(caller.key)
    if wait_s:
        raise RateLimited(f"more than {limiter.rate_per_s:g} uploads per second from this "
                          f"device; retry in {wait_s:.2f} s",
                          retry_after_s=retry_after_header(wait_s))
    return caller


def reader(caller: PrincipalDep) -> Principal:
    return auth.require_role(caller, "reader")


def admin(caller: PrincipalDep) -> Principal:
    return auth.require_role(caller, "admin")


Device = Annotated[Principal, Depends(device)]
Reader = Annotated[Principal, Depends(reader)]
Admin = Annotated[Principal, Depends(admin)]


#: The id of a row with an INTEGER key (credentials, webhooks), bounded as stored: a larger one
#: is 422, not a driver's overflow.
IntegerId = Annotated[int, Path(ge=1, le=2**31 - 1)]
