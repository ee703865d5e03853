"""Where a webhook may point: http(s) hosts whose every address is public.

A webhook's URL is an admin's, but the deliverer runs inside the service's network: a URL
naming ``localhost``, ``10.0.0.5``, a link-local metadata address (``169.254.169.254``) or a
name resolving to one would let it reach what only the service should. So the host is resolved
(``socket.getaddrinfo``) when the webhook is created and again at every delivery (a name can
change what it resolves to), and every address must be global (:attr:`ipaddress.IPv4Address.
is_global`: not private, loopback, link-local, shared, reserved or multicast), unless
``RIDEWATCH_WEBHOOK_ALLOW_PRIVATE`` is set (tests, a receiver on the same network on purpose).

The delivery then connects to the address that was checked (:func:`pinned_request`), not to a
second resolution, so a name that answers a public address to the check and a private one to
the connection (DNS rebinding) gets nowhere: the URL's host goes in ``Host`` and, for https,
in the TLS server name that the certificate is verified against. Redirects are not followed.
"""

from __future__ import annotations

import ipaddress
import socket
from dataclasses import dataclass

import httpx

SCHEMES = ("http", "https")


class TargetRefused(ValueError):
    """A URL the service will not deliver to; the message says why."""


@dataclass(frozen=True)
class Target:
    """A URL and the checked address its delivery connects to."""

    url: httpx.URL
    address: str


def parse(url: str) -> httpx.URL:
    """The URL if it is absolute http(s) with a host and no credentials, else TargetRefused."""
    try:
        parsed = httpx.URL(url)
    except httpx.InvalidURL as exc:
        raise TargetRefused(f"not a URL: {exc}") from None
    if parsed.scheme not in SCHEMES:
        raise TargetRefused(f"scheme must be http or https, not {parsed.scheme or 'none'!r}")
    if not parsed.host:
        raise TargetRefused("the URL has no host")
    if parsed.userinfo:
        raise TargetRefused("credentials in the URL are not accepted; sign with the secret")
    return parsed


def resolve(url: str, allow_private: bool) -> Target:
    """Resolve the URL's host; every address must be public unless ``allow_private``."""
    parsed = parse(url)
    port = parsed.port or (443 if parsed.scheme == "https" else 80)
    try:
        infos = socket.getaddrinfo(parsed.host, port, type=socket.SOCK_STREAM)
    except (socket.gaierror, UnicodeError) as exc:
        raise TargetRefused(f"host {parsed.host!r} does not resolve: {exc}") from None
    addresses = list(dict.fromkeys(info[4][0] for info in infos))
    if not allow_private:
        for address in addresses:
            ip = ipaddress.ip_address(address.split("%", 1)[0])
            if not ip.is_global:
                raise TargetRefused(f"host {parsed.host!r} resolves to {ip}, a private, loopback "
                                    "or reserved address (RIDEWATCH_WEBHOOK_ALLOW_PRIVATE "
                                    "allows it)")
    return Target(parsed, addresses[0])


def pinned_request(client: httpx.Client, target: Target, body: bytes,
                   headers: dict[str, str]) -> httpx.Request:
    """A POST of ``body`` to the target's checked address, naming the URL's host in ``Host``
    and (https) as the TLS server name."""
    url = target.url
    host_header = url.netloc.decode("ascii")
    extensions = {"sni_hostname": url.host} if url.scheme == "https" else {}
    return client.build_request("POST", url.copy_with(host=target.address), content=body,
                                headers={**headers, "Host": host_header},
                                extensions=extensions)
