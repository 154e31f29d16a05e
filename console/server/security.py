"""Access control for the console: loopback by default, a shared token otherwise.

The console binds 127.0.0.1 unless told otherwise. Bound anywhere else (any host but
127.0.0.1 and ::1, ``127.0.0.2`` and ``localhost`` included), every UI and API request
must carry the token (``Authorization: Bearer T``, an ``X-CBPA-Token`` header, a
``?token=T`` query parameter or the ``cbpa_token`` cookie set after a successful
``?token=``). Tokens are compared in constant time.

In every mode, every request (REST, the UI page, the UI websocket) must also name one of
the console's own addresses in ``Host`` (a DNS-rebinding page names its own domain), and
a browser's ``Origin``, when sent, must be one of the console's own origins or one the
operator allowed (``--allow-origin``): a page from another origin can neither command
the fleet nor open the UI's websocket. See :class:`OriginPolicy`.
"""

from __future__ import annotations

import hmac
import ipaddress
import secrets
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from urllib.parse import urlsplit

TOKEN_FREE_HOSTS = frozenset({"127.0.0.1", "::1"})
"""The only bind addresses served without a token."""
WILDCARD_HOSTS = frozenset({"0.0.0.0", "::", ""})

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


def needs_token(host: str) -> bool:
    """True unless ``host`` is 127.0.0.1 or ::1: every other bind address needs a token."""
    return host.strip().strip("[]").lower() not in TOKEN_FREE_HOSTS


def url_host(host: str) -> str:
    """How to write a bind address in a URL that reaches it from this machine: IPv6 in
    brackets, and a wildcard bind (0.0.0.0, ::) as the loopback address of its family."""
    h = host.strip().strip("[]")
    if h in WILDCARD_HOSTS:
        return "[::1]" if h == "::" else "127.0.0.1"
    return f"[{h}]" if ":" in h else h


def resolve_token(host: str, token: str | None) -> str | None:
    """The token the server enforces: the given one, a new one for any host but
    127.0.0.1 and ::1, or None.

    Raises:
        ValueError: the token given is empty or too short to be worth having.
    """
    if token is not None:
        if len(token) < 8:
            raise ValueError("--token must be at least 8 characters")
        return token
    return generate_token() if needs_token(host) else None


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


def _authority(host: str, port: int) -> str:
    h = host.strip().strip("[]").lower()
    return f"[{h}]:{port}" if ":" in h else f"{h}:{port}"


def normalise_origin(origin: str) -> str:
    """``scheme://host:port`` in lower case with the port always written.

    Raises:
        ValueError: not an http(s) origin.
    """
    parts = urlsplit(origin.strip())
    if parts.scheme not in ("http", "https") or not parts.hostname or (
            parts.path not in ("", "/")) or parts.query or parts.fragment:
        raise ValueError(f"not an http(s) origin: {origin!r}")
    port = parts.port or (443 if parts.scheme == "https" else 80)
    return f"{parts.scheme}://{_authority(parts.hostname, port)}"


@dataclass(frozen=True)
class OriginPolicy:
    """Which ``Host`` and ``Origin`` headers a server of the console accepts.

    Attributes:
        hosts: accepted ``Host`` values (``host:port``, lower case); None accepts any
            (a wildcard bind, whose names are unknown: the token protects it then).
        origins: origins accepted besides the page's own (``http://`` + an accepted
            Host), e.g. configured with ``--allow-origin``.
    """

    hosts: frozenset[str] | None = None
    origins: frozenset[str] = frozenset()

    @classmethod
    def for_server(cls, bind_host: str, ports: Iterable[int],
                   extra_origins: Iterable[str] = ()) -> OriginPolicy:
        """The policy of a console bound to ``bind_host`` serving ``ports``: its own
        addresses (and, on loopback, 127.0.0.1, localhost and [::1]) on those ports."""
        ports = [int(p) for p in ports]
        h = bind_host.strip().strip("[]").lower()
        names = {"127.0.0.1", "localhost", "::1"}
        hosts: frozenset[str] | None
        if h in WILDCARD_HOSTS:
            hosts = None
        else:
            hosts = frozenset(_authority(n, p) for n in names | {h} for p in ports)
        origins = frozenset(normalise_origin(o) for o in extra_origins)
        if hosts is not None:
            origins |= frozenset(f"http://{a}" for a in hosts)
        else:
            origins |= frozenset(f"http://{_authority(n, p)}" for n in names for p in ports)
        return cls(hosts=hosts, origins=origins)

    def refusal(self, headers: Mapping[str, str]) -> str | None:
        """Why a request with these headers (lower-case names) is refused, or None."""
        host = headers.get("host", "").strip().lower()
        if self.hosts is not None and host not in self.hosts:
            return (f"Host {host[:80]!r} is not this console's address (a DNS-rebinding "
                    "page?): use the URL cbpa serve printed")
        origin = headers.get("origin")
        if origin is None:
            return None  # not a browser's cross-origin request (scripts, curl, the page itself)
        try:
            given = normalise_origin(origin)
        except ValueError:
            return f"Origin {origin[:80]!r} is not allowed"
        if given in self.origins or (host and given == f"http://{host}" and (
                self.hosts is None or host in self.hosts)):
            return None
        return (f"Origin {origin[:80]!r} is not allowed: a page from another site cannot "
                "use this console (see --allow-origin)")
