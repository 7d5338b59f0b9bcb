"""A small HTTP and WebSocket client for the operator page's tests: a session cookie, JSON requests, and
a client-side RFC 6455 connection (masked frames, as a browser sends them) over a real socket."""

from __future__ import annotations

import base64
import http.client
import json
import os
import socket
import struct
import threading
from typing import Any

from sextant.services.ui import websocket as wsp


class PageClient:
    def __init__(self, port: int) -> None:
        self.port = port
        self.cookie = ""

    def request(
        self, method: str, path: str, body: bytes = b"", headers: dict[str, str] | None = None
    ) -> tuple[int, Any]:
        conn = http.client.HTTPConnection("127.0.0.1", self.port, timeout=10)
        hdrs = {"Cookie": self.cookie} if self.cookie else {}
        conn.request(method, path, body=body or None, headers={**hdrs, **(headers or {})})
        resp = conn.getresponse()
        raw = resp.read()
        cookie = resp.getheader("Set-Cookie")
        if cookie:
            self.cookie = cookie.split(";", 1)[0]
        conn.close()
        kind = resp.getheader("Content-Type", "")
        return resp.status, json.loads(raw) if kind.startswith("application/json") else raw

    def login(self, user: str, password: str) -> tuple[int, Any]:
        body = f"user={user}&password={password}".encode()
        return self.request("POST", "/login", body, {"Content-Type": "application/x-www-form-urlencoded"})

    def command(self, body: dict[str, Any], headers: dict[str, str] | None = None) -> tuple[int, Any]:
        hdrs = {"Content-Type": "application/json", **(headers or {})}
        return self.request("POST", "/api/command", json.dumps(body).encode(), hdrs)

    def websocket(self, origin: str | None = None) -> ClientSocket:
        return ClientSocket(self.port, self.cookie, origin)


class UpgradeRefused(Exception):
    def __init__(self, status: int) -> None:
        super().__init__(f"upgrade refused with HTTP {status}")
        self.status = status


class ClientSocket:
    def __init__(self, port: int, cookie: str, origin: str | None) -> None:
        self.sock = socket.create_connection(("127.0.0.1", port), timeout=10)
        key = base64.b64encode(os.urandom(16)).decode()
        lines = [
            "GET /ws HTTP/1.1", f"Host: 127.0.0.1:{port}", "Upgrade: websocket", "Connection: Upgrade",
            f"Sec-WebSocket-Key: {key}", "Sec-WebSocket-Version: 13",
        ]  # fmt: skip
        if cookie:
            lines.append(f"Cookie: {cookie}")
        if origin:
            lines.append(f"Origin: {origin}")
        self.sock.sendall(("\r\n".join(lines) + "\r\n\r\n").encode())
        self.file = self.sock.makefile("rb")
        status = int(self.file.readline().split()[1])
        headers = {}
        while (line := self.file.readline().strip()) != b"":
            name, _, value = line.decode().partition(":")
            headers[name.strip().lower()] = value.strip()
        if status != 101:
            self.close()
            raise UpgradeRefused(status)
        assert headers["sec-websocket-accept"] == wsp.accept_key(key)

    def send(self, opcode: int, payload: bytes, masked: bool = True) -> None:
        mask = os.urandom(4) if masked else b""
        n = len(payload)
        size = bytes([n | (0x80 if masked else 0)]) if n < 126 else bytes([126 | (0x80 if masked else 0)])
        size += struct.pack("!H", n) if n >= 126 else b""
        body = bytes(b ^ mask[i % 4] for i, b in enumerate(payload)) if masked else payload
        self.sock.sendall(bytes([0x80 | opcode]) + size + mask + body)

    def frame(self) -> tuple[int, bytes]:
        b0, b1 = self.file.read(2)
        n = b1 & 0x7F
        if n == 126:
            n = struct.unpack("!H", self.file.read(2))[0]
        elif n == 127:
            n = struct.unpack("!Q", self.file.read(8))[0]
        return b0 & 0x0F, self.file.read(n)

    def message(self) -> dict[str, Any]:
        """The next JSON text message; a close frame raises ``Closed`` with its code."""
        while True:
            opcode, payload = self.frame()
            if opcode == wsp.TEXT:
                return json.loads(payload)
            if opcode == wsp.CLOSE:
                raise Closed(struct.unpack("!H", payload[:2])[0], payload[2:].decode())

    def close(self) -> None:
        self.sock.close()


class Closed(Exception):
    def __init__(self, code: int, reason: str) -> None:
        super().__init__(f"closed {code}: {reason}")
        self.code = code


class LiveView:
    """What a page would hold: every part the websocket pushed, merged; ``closed`` once it ends."""

    def __init__(self, ws: ClientSocket) -> None:
        self.ws = ws
        self.parts: dict[str, Any] = {}
        self.messages = 0
        self.closed: Closed | None = None
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        self.ws.sock.settimeout(None)
        try:
            while True:
                msg = self.ws.message()
                self.parts.update(msg)
                self.messages += 1
        except Closed as exc:
            self.closed = exc
        except (OSError, ValueError):
            pass

    def get(self, *path: str) -> Any:
        value: Any = self.parts
        for key in path:
            if not isinstance(value, dict) or key not in value:
                return None
            value = value[key]
        return value

    def close(self) -> None:
        self.ws.close()
