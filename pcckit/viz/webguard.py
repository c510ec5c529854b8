"""The viewer's network guard: one listening socket bound before the server starts, WebSocket
handshakes only from the viewer's own page, and a token for anything beyond this machine.

- ``bind(host, port)`` resolves and binds the address itself, so a bad host or a busy port is one
  clear error, never a silent move to another port (``port_retries`` asks for the next free one).
- A non-loopback address needs ``allow_remote=True``. The URL then carries a random token, as
  Jupyter's does; a request with neither the token nor the cookie set from it gets 403.
- On loopback, requests must name a loopback host (``Host`` header): a page on another site that
  rebinds its DNS name to 127.0.0.1 is refused.
- A WebSocket handshake must come from the viewer's own origin: ``Origin`` present, ``http``, and
  the same host and port the request was sent to. Any other page open in the user's browser
  (another origin, a sandboxed frame's ``null``) is refused with 403.

viser opens its server inside its own thread; ``serving(guard)`` hands it the bound socket and
the guard through the ``websockets`` call it makes, and ``Guard.installed`` says whether that
happened, so that the viewer refuses to run unguarded rather than run open.
"""

from __future__ import annotations

import contextlib
import hmac
import ipaddress
import secrets
import socket
import threading
from dataclasses import dataclass, field
from http.cookies import CookieError, SimpleCookie
from urllib.parse import parse_qs, urlsplit

LOOPBACK_NAMES = ("localhost", "127.0.0.1", "::1")
COOKIE = "pcckit-view-token-{port}"
MAX_PORT_RETRIES = 100


class ServeError(ValueError):
    """An address the viewer cannot or may not serve on (one line, for the CLI)."""


@dataclass
class Listener:
    """A bound, listening socket and what the guard needs to know of it."""

    sock: socket.socket
    host: str
    port: int
    loopback: bool
    token: str | None = None

    @property
    def url(self) -> str:
        host = socket.gethostname() if self.host in ("0.0.0.0", "::", "") else self.host
        host = f"[{host}]" if ":" in host else host
        return f"http://{host}:{self.port}/" + (f"?token={self.token}" if self.token else "")

    def close(self) -> None:
        self.sock.close()


def bind(host: str, port: int, *, port_retries: int = 0, allow_remote: bool = False) -> Listener:
    """Bind ``host:port`` (or the next of ``port_retries`` ports). Raises ServeError with one line."""
    if not 0 <= port_retries <= MAX_PORT_RETRIES:
        raise ServeError(f"--port-retries must be in 0..{MAX_PORT_RETRIES}, got {port_retries}")
    if not 0 < port < 65536:
        raise ServeError(f"--port must be in 1..65535, got {port}")
    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM, flags=socket.AI_PASSIVE)
    except (socket.gaierror, UnicodeError) as exc:
        raise ServeError(f"--host {host}: cannot be resolved to an address ({getattr(exc, 'strerror', None) or exc})") from None
    family, _, _, _, sockaddr = infos[0]
    address = ipaddress.ip_address(sockaddr[0].split("%")[0])
    loopback = address.is_loopback
    if not loopback and not allow_remote:
        raise ServeError(f"--host {host} serves other machines too: add --allow-remote to do so "
                         "(the URL then carries a token)")
    error = None
    for candidate in range(port, min(port + port_retries, 65535) + 1):
        sock = socket.socket(family, socket.SOCK_STREAM)
        try:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            sock.bind((sockaddr[0], candidate) + tuple(sockaddr[2:]))
            sock.listen(100)
        except OSError as exc:
            sock.close()
            error = exc
            continue
        sock.setblocking(False)
        return Listener(sock, host, sock.getsockname()[1], loopback, None if loopback else secrets.token_urlsafe(24))
    tried = f"port {port}" if port_retries == 0 else f"ports {port}..{candidate}"
    hint = " (--port-retries N tries the next N ports)" if port_retries == 0 else ""
    raise ServeError(f"cannot serve on {host}, {tried}: {error.strerror or error}{hint}")


@dataclass
class Guard:
    """Checks every request to the viewer (``check``: the reason for a refusal, or None)."""

    listener: Listener
    installed: bool = False
    refused: list[str] = field(default_factory=list)  # the reasons, newest last (for tests and the log)

    def _host_of(self, value: str | None):
        """(hostname, port) of a Host header or an origin's netloc, or None if malformed."""
        if not value:
            return None
        try:
            parts = urlsplit("//" + value)
            port = parts.port
        except ValueError:
            return None
        if parts.hostname is None or parts.username is not None or parts.path or parts.query:
            return None
        return parts.hostname.lower(), port if port is not None else 80

    def _token_of(self, request) -> str | None:
        query = parse_qs(urlsplit(request.path).query).get("token")
        if query:
            return query[0]
        cookie = SimpleCookie()
        try:
            cookie.load(request.headers.get("Cookie", ""))
        except CookieError:
            return None
        morsel = cookie.get(COOKIE.format(port=self.listener.port))
        return morsel.value if morsel else None

    def check(self, request) -> str | None:
        listener = self.listener
        host = self._host_of(request.headers.get("Host"))
        if host is None:
            return "no valid Host header"
        if listener.loopback and (host[0] not in LOOPBACK_NAMES + (listener.host.lower(),) or host[1] != listener.port):
            return f"Host {request.headers.get('Host')!r} is not this viewer's"
        if listener.token is not None:
            token = self._token_of(request)
            if token is None or not hmac.compare_digest(token.encode(), listener.token.encode()):
                return "no valid token"
        if request.headers.get("Upgrade", "").lower() == "websocket":
            origin = request.headers.get("Origin")
            if not origin:
                return "WebSocket handshake without an Origin"
            parts = urlsplit(origin)
            if parts.scheme != "http" or self._host_of(parts.netloc) != host:
                return f"WebSocket handshake from another origin ({origin[:100]})"
        return None

    def process_request(self, inner):
        def guarded(connection, request):
            reason = self.check(request)
            if reason is not None:
                self.refused.append(reason)
                return connection.respond(403, f"pcckit view: forbidden: {reason}\n")
            return inner(connection, request) if inner is not None else None
        return guarded

    def process_response(self, connection, request, response):
        """The token given in the page's URL becomes a cookie, so that the page's WebSocket (whose
        URL has no query) carries it."""
        if self.listener.token is not None and response is not None and response.status_code == 200:
            if parse_qs(urlsplit(request.path).query).get("token"):
                response.headers["Set-Cookie"] = (f"{COOKIE.format(port=self.listener.port)}={self.listener.token}; "
                                                  "Path=/; HttpOnly; SameSite=Strict")
        return response


_PATCH_LOCK = threading.Lock()


@contextlib.contextmanager
def serving(guard: Guard):
    """While this is open, a ``websockets.asyncio.server.serve`` call (viser's) serves on the
    guard's socket, through the guard."""
    import websockets.asyncio.server as ws_server

    real = ws_server.serve

    def serve(handler, host=None, port=None, *, process_request=None, process_response=None, **kwargs):
        def respond(connection, request, response):
            if process_response is not None:
                response = process_response(connection, request, response) or response
            return guard.process_response(connection, request, response)

        guard.installed = True
        return real(handler, sock=guard.listener.sock, process_request=guard.process_request(process_request),
                    process_response=respond, **kwargs)

    with _PATCH_LOCK:
        ws_server.serve = serve
        try:
            yield
        finally:
            ws_server.serve = real
