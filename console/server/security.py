"""Access control for the console: loopback by default, a shared token otherwise.

The console binds 127.0.0.1 unless told otherwise. Bound anywhere else, every UI and
API request must carry the token (``Authorization: Bearer T``, an ``X-CBPA-Token``
header, a ``?token=T`` query parameter or the ``cbpa_token`` cookie set after a
successful ``?token=``). Tokens are compared in constant time.
"""

from __future__ import annotations

import hmac
import ipaddress
import secrets
from collections.abc import Mapping

TOKEN_COOKIE = "cbpa_token"
TOKEN_HEADER = "x-cbpa-token"
TOKEN_QUERY = "token"


def is_loopback(host: str) -> bool:
    """True for 127.0.0.0/8, ::1 and ``localhost``."""
    if host.strip().lower() == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


def generate_token() -> str:
    """A fresh random token (URL-safe, 32 bytes of entropy)."""
    return secrets.token_urlsafe(32)


def resolve_token(host: str, token: str | None) -> str | None:
    """The token the server enforces: the given one, a new one off loopback, or None.

    Raises:
        ValueError: the token given is empty or too short to be worth having.
    """
    if token is not None:
        if len(token) < 8:
            raise ValueError("--token must be at least 8 characters")
        return token
    return None if is_loopback(host) else generate_token()


def token_matches(expected: str, given: str | None) -> bool:
    """Constant-time comparison of a presented token with the expected one."""
    if given is None:
        return False
    return hmac.compare_digest(expected.encode("utf-8"), given.encode("utf-8"))


def presented_token(headers: Mapping[str, str], query: Mapping[str, str],
                    cookies: Mapping[str, str]) -> str | None:
    """The token a request carries, from the header, bearer, query or cookie."""
    auth = headers.get("authorization", "")
    if auth.lower().startswith("bearer "):
        return auth[7:].strip()
    for source, key in ((headers, TOKEN_HEADER), (query, TOKEN_QUERY), (cookies, TOKEN_COOKIE)):
        v = source.get(key)
        if v:
            return v
    return None
