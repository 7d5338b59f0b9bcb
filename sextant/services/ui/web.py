"""The HTTP side of the operator's page: the page itself, login and logout, the state, the websocket,
and the command endpoint.

Sessions ride in an ``HttpOnly; SameSite=Strict`` cookie (``Secure`` under TLS). Commands (``/api/command``)
must be JSON (a cross-site form cannot send that without the page's consent); every request that changes
something (commands, login, logout) must, when the browser names an ``Origin``, come from the page's own
origin; the page may not be framed.

With client certificates on (``[ui] tls_client_ca``), a browser's certificate is tied to the account of
its name (the certificate's common name, as ``sextant certs robot <operator>`` makes it): it logs in
as that account only, and a session is honoured only over a connection holding that certificate.
"""

from __future__ import annotations

import json
import logging
import threading
from http import cookies
from http.server import BaseHTTPRequestHandler
from pathlib import Path
from typing import Any
from urllib.parse import parse_qs, urlsplit

from sextant.services.ui import websocket
from sextant.services.ui.service import Ui, serve_websocket

log = logging.getLogger(__name__)
HERE = Path(__file__).parent
STATIC = {"/": ("page.html", "text/html; charset=utf-8"), "/page.js": ("page.js", "text/javascript")}
COOKIE = "sx_session"
MAX_BODY_BYTES = 64 * 1024
SILENT_CLIENT_S = 60.0
"""A connection silent this long is dropped (an open page says it is there every 20 s)."""
SECURITY_HEADERS = {
    "Cache-Control": "no-store",
    "X-Frame-Options": "DENY",
    "X-Content-Type-Options": "nosniff",
    "Referrer-Policy": "no-referrer",
    "Content-Security-Policy": "default-src 'self'; img-src 'self' data:; style-src 'self' 'unsafe-inline'; "
    "frame-ancestors 'none'",
}


class HttpError(Exception):
    def __init__(self, code: int, message: str) -> None:
        super().__init__(message)
        self.code = code


def handler_for(ui: Ui, stop: threading.Event, tls: bool) -> type[BaseHTTPRequestHandler]:
    client_certs = tls and bool(ui.config.tls_client_ca)

    class Handler(BaseHTTPRequestHandler):
        protocol_version = "HTTP/1.1"  # browsers accept a websocket upgrade only from HTTP/1.1
        timeout = SILENT_CLIENT_S

        def log_message(self, fmt: str, *args: Any) -> None:  # paths only: no secret is ever in a URL
            log.debug("http %s: " + fmt, self.client_address[0], *args)

        # -- helpers -----------------------------------------------------------------------------

        def _token(self) -> str | None:
            jar = cookies.SimpleCookie()
            try:
                jar.load(self.headers.get("Cookie", ""))
            except cookies.CookieError:
                return None
            return jar[COOKIE].value if COOKIE in jar else None

        def _session(self):
            session = ui.session(self._token())
            if session is None:
                raise HttpError(401, "login required")
            name = self._cert_name()
            if name is not None and name != session.user:
                raise HttpError(
                    401,
                    f"this browser's certificate belongs to {name!r}, not to the session's {session.user!r}",
                )
            return session

        def _cert_name(self) -> str | None:
            """The common name of the browser's certificate when client certificates are on, else None
            (the handshake is done: the request has been read)."""
            if not client_certs:
                return None
            cert = self.connection.getpeercert() or {}  # type: ignore[attr-defined]
            names = [v for rdn in cert.get("subject", ()) for k, v in rdn if k == "commonName"]
            return names[0] if names else ""

        def _same_origin(self) -> None:
            origin = self.headers.get("Origin")
            if origin is not None and urlsplit(origin).netloc != self.headers.get("Host", ""):
                raise HttpError(403, f"request from another origin ({origin}) refused")

        def _body(self) -> bytes:
            try:
                length = int(self.headers.get("Content-Length", "0"))
            except ValueError:
                raise HttpError(400, "Content-Length is not a number") from None
            if not 0 <= length <= MAX_BODY_BYTES:
                raise HttpError(413, f"request body of {length} bytes (at most {MAX_BODY_BYTES})")
            return self.rfile.read(length)

        def _json_body(self) -> Any:
            raw = self._body()
            if self.headers.get("Content-Type", "").split(";")[0].strip() != "application/json":
                raise HttpError(415, "send the request as application/json")
            try:
                return json.loads(raw)
            except (ValueError, UnicodeDecodeError) as exc:
                raise HttpError(400, f"request body is not JSON: {exc}") from None

        def _send(
            self, code: int, body: bytes, kind: str = "application/json", extra: dict[str, str] | None = None
        ):
            self.send_response(code)
            self.send_header("Content-Type", kind)
            self.send_header("Content-Length", str(len(body)))
            for k, v in {**SECURITY_HEADERS, **(extra or {})}.items():
                self.send_header(k, v)
            self.end_headers()
            self.wfile.write(body)

        def _json(self, code: int, value: Any, extra: dict[str, str] | None = None) -> None:
            self._send(code, json.dumps(value, default=float).encode(), extra=extra)

        def _route(self, routes: dict[str, Any]) -> None:
            path = urlsplit(self.path).path
            try:
                if path not in routes:
                    raise HttpError(404, f"no {self.command} {path}")
                routes[path]()
            except HttpError as exc:
                self.close_connection = True  # an unread request body must not pass for the next request
                self._json(exc.code, {"error": str(exc)})

        # -- GET ---------------------------------------------------------------------------------

        def do_GET(self) -> None:
            self._route({"/": self._static, "/index.html": self._static, "/page.js": self._static,
                         "/api/me": self._me, "/api/map": self._map, "/api/state": self._state,
                         "/ws": self._websocket})  # fmt: skip

        def _static(self) -> None:
            name, kind = STATIC.get(urlsplit(self.path).path, STATIC["/"])
            self._send(200, (HERE / name).read_bytes(), kind)

        def _me(self) -> None:
            session = self._session()
            self._json(200, {"user": session.user, "role": session.role})

        def _map(self) -> None:
            self._session()
            self._send(200, ui.map_json.encode())

        def _state(self) -> None:
            self._session()
            self._json(200, ui.state())

        def _websocket(self) -> None:
            self._same_origin()
            problem = websocket.handshake_error({k.lower(): v for k, v in self.headers.items()})
            if problem:
                raise HttpError(400, f"not a websocket upgrade: {problem}")
            token, session = self._token(), self._session()
            self.send_response(101, "Switching Protocols")
            self.send_header("Upgrade", "websocket")
            self.send_header("Connection", "Upgrade")
            self.send_header("Sec-WebSocket-Accept", websocket.accept_key(self.headers["Sec-WebSocket-Key"]))
            self.end_headers()
            self.wfile.flush()
            self.close_connection = True
            assert token is not None
            ws = websocket.WebSocket(self.rfile, self.wfile)  # type: ignore[arg-type]
            try:
                serve_websocket(ui, ws, token, session, stop)
            except OSError:
                ws.closed.set()  # the page went away

        # -- POST --------------------------------------------------------------------------------

        def do_POST(self) -> None:
            self._route({"/login": self._login, "/logout": self._logout, "/api/command": self._command})

        def _login(self) -> None:
            self._same_origin()
            raw = self._body()
            client = self.client_address[0]
            wait_s = ui.throttle.wait_s(client)
            if wait_s > 0:
                raise HttpError(429, f"too many failed logins: try again in {wait_s:.0f} s")
            form = parse_qs(raw.decode("utf-8", "replace"))
            user, password = form.get("user", [""])[0], form.get("password", [""])[0]
            name = self._cert_name()
            if name is not None and name != user:
                raise HttpError(
                    403, f"this browser's certificate belongs to {name!r}: log in as that account"
                )
            found = ui.login(user, password)
            if found is None:
                ui.throttle.failed(client)
                # Never the name typed when it is no account: it may be a password typed in the wrong box.
                who = repr(user) if user in ui.sessions.accounts else "an unknown name"
                log.warning("login refused for %s from %s", who, client)
                raise HttpError(403, "wrong user name or password")
            token, session = found
            log.info("%s logged in as %s from %s", session.user, session.role, client)
            secure = "; Secure" if tls else ""
            max_age = int(ui.config.session_lifetime_s)
            cookie = f"{COOKIE}={token}; HttpOnly; SameSite=Strict; Path=/; Max-Age={max_age}{secure}"
            self._json(200, {"user": session.user, "role": session.role}, {"Set-Cookie": cookie})

        def _logout(self) -> None:
            self._same_origin()
            self._body()
            ui.sessions.logout(self._token())
            self._json(
                200, {"ok": True}, {"Set-Cookie": f"{COOKIE}=; HttpOnly; SameSite=Strict; Path=/; Max-Age=0"}
            )

        def _command(self) -> None:
            self._same_origin()
            body = self._json_body()
            session = self._session()
            if not session.may_command:
                raise HttpError(403, f"{session.user} is a {session.role}: only an operator may command")
            try:
                text = ui.command(body, session)
            except (ValueError, TypeError) as exc:
                raise HttpError(400, str(exc)) from None
            self._json(200, {"ok": True, "message": text})

    return Handler
