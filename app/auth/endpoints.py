"""Credentials (admin): list, create API keys, revoke and rotate API keys and device tokens.

Secrets appear only in the answer that creates them; lists show ids, roles, vehicles and
labels. A revocation or rotation holds for API keys at once (they are looked up on every
request) and for device tokens on every worker within
``RIDEWATCH_CREDENTIAL_CHECK_INTERVAL_S`` (:class:`app.auth.service.TokenCache`).
"""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter

from app.api.body import json_body, request_body
from app.api.deps import Admin, IntegerId, ReadSession, WriteSession, admin
from app.api.errors import error_responses
from app.auth import service
from app.auth.schemas import ApiKeyIn, CredentialIssued, CredentialList, CredentialOut
from app.auth.service import Role

router = APIRouter(prefix="/api/v1/credentials", tags=["credentials"])
#: A key's role and label: a few hundred bytes at most.
API_KEY_MAX_BODY_BYTES = 16 * 1024


@router.get("", response_model=CredentialList, summary="Stored credentials",
            responses=error_responses(401, 403, 422, 503))
def list_credentials(_: Admin, session: ReadSession, role: Role | None = None,
                     vehicle_id: str | None = None) -> CredentialList:
    """Every credential (optionally of one role or vehicle), oldest first; never a secret."""
    return CredentialList(items=service.list_credentials(session, role, vehicle_id))


@router.post("", status_code=201, response_model=CredentialIssued, summary="Create an API key",
             responses=error_responses(401, 403, 408, 413, 415, 422, 503),
             openapi_extra=request_body(ApiKeyIn, API_KEY_MAX_BODY_BYTES))
def create_api_key(key: Annotated[ApiKeyIn, json_body(ApiKeyIn, API_KEY_MAX_BODY_BYTES, admin)],
                   session: WriteSession) -> CredentialIssued:
    """A reader or admin key, shown only in this answer."""
    return service.issue(session, key.role, label=key.label)


@router.delete("/{credential_id}", response_model=CredentialOut, summary="Revoke a credential",
               responses=error_responses(401, 403, 404, 422, 503))
def revoke_credential(credential_id: IntegerId, _: Admin,
                      session: WriteSession) -> CredentialOut:
    """Delete it; the answer describes what was revoked."""
    return service.revoke(session, credential_id)


@router.post("/{credential_id}/rotate", status_code=201, response_model=CredentialIssued,
             summary="Rotate a credential",
             responses=error_responses(401, 403, 404, 422, 503))
def rotate_credential(credential_id: IntegerId, _: Admin,
                      session: WriteSession) -> CredentialIssued:
    """A new secret with the same role, vehicle and label; the old one stops working (no grace
    period: a rotated secret may have leaked)."""
    return service.rotate(session, credential_id)
