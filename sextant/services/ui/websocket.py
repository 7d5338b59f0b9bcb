"""The server side of RFC 6455 WebSockets, as much as the page needs, on the standard library.

The page only receives (JSON text frames pushed by the base); what it sends back is pings, close and an
occasional small text frame. That is the handshake (RFC 6455 §4.2), unfragmented frames out, and
masked frames in (§5.2-5.5), under 200 lines with no dependency, so the page stays on the
``http.server`` it already has instead of a second server and port.
"""

from __future__ import annotations

import base64
import contextlib
import hashlib
import struct
import threading
from typing import BinaryIO

GUID = "258EAFA5-E914-47DA-95CA-C5AB0DC85B11"
MAX_IN_BYTES = 64 * 1024
"""The page sends nothing large; a bigger frame is refused (close 1009)."""

CONTINUATION, TEXT, BINARY, CLOSE, PING, PONG = 0x0, 0x1, 0x2, 0x8, 0x9, 0xA
NORMAL, GOING_AWAY, PROTOCOL_ERROR, TOO_BIG = 1000, 1001, 1002, 1009
SESSION_EXPIRED = 4401
"""Application close code (4000-4999): the login session ended; the page shows the login form."""


class ProtocolError(Exception):
    def __init__(self, code: int, reason: str) -> None:
        super().__init__(reason)
        self.code = code


def accept_key(client_key: str) -> str:
    """``Sec-WebSocket-Accept`` for the client's ``Sec-WebSocket-Key`` (RFC 6455 §4.2.2)."""
    return base64.b64encode(hashlib.sha1((client_key + GUID).encode()).digest()).decode()


def handshake_error(headers: dict[str, str]) -> str | None:
    """What is wrong with an upgrade request's headers (lower-case names), or None."""
    if "websocket" not in headers.get("upgrade", "").lower():
        return "Upgrade: websocket missing"
    if "upgrade" not in headers.get("connection", "").lower():
        return "Connection: Upgrade missing"
    if headers.get("sec-websocket-version") != "13":
        return "Sec-WebSocket-Version must be 13"
    try:
        if len(base64.b64decode(headers.get("sec-websocket-key", ""), validate=True)) != 16:
            raise ValueError
    except ValueError:
        return "Sec-WebSocket-Key must be 16 bytes in base64"
    return None


def encode_frame(opcode: int, payload: bytes) -> bytes:
    """One final, unmasked frame (servers never mask)."""
    n = len(payload)
    if n < 126:
        head = struct.pack("!BB", 0x80 | opcode, n)
    elif n < 1 << 16:
        head = struct.pack("!BBH", 0x80 | opcode, 126, n)
    else:
        head = struct.pack("!BBQ", 0x80 | opcode, 127, n)
    return head + payload


def _unmask(payload: bytes, mask: bytes) -> bytes:
    n = len(payload)
    key = int.from_bytes((mask * (n // 4 + 1))[:n], "big")
    return (int.from_bytes(payload, "big") ^ key).to_bytes(n, "big")


class WebSocket:
    """One accepted connection. ``send_*`` may be called from any thread; :meth:`receive` from one."""

    def __init__(self, rfile: BinaryIO, wfile: BinaryIO) -> None:
        self.rfile, self.wfile = rfile, wfile
        self._write = threading.Lock()
        self.closed = threading.Event()

    def _send(self, opcode: int, payload: bytes) -> None:
        with self._write:
            self.wfile.write(encode_frame(opcode, payload))
            self.wfile.flush()

    def send_text(self, text: str) -> None:
        if not self.closed.is_set():
            self._send(TEXT, text.encode())

    def close(self, code: int = NORMAL, reason: str = "") -> None:
        """Send a close frame once; the connection ends when the client answers or the socket drops."""
        if self.closed.is_set():
            return
        self.closed.set()
        with contextlib.suppress(OSError):
            self._send(CLOSE, struct.pack("!H", code) + reason.encode()[:120])

    def _read(self, n: int) -> bytes:
        data = self.rfile.read(n)
        if len(data) != n:
            raise ConnectionError("connection closed mid-frame")
        return data

    def _frame(self) -> tuple[int, bytes]:
        b0, b1 = self._read(2)
        if b0 & 0x70:
            raise ProtocolError(PROTOCOL_ERROR, "reserved bits set (no extension was agreed)")
        if not b1 & 0x80:
            raise ProtocolError(PROTOCOL_ERROR, "client frames must be masked")
        n = b1 & 0x7F
        if n == 126:
            n = struct.unpack("!H", self._read(2))[0]
        elif n == 127:
            n = struct.unpack("!Q", self._read(8))[0]
        if n > MAX_IN_BYTES:
            raise ProtocolError(TOO_BIG, f"frame of {n} bytes (at most {MAX_IN_BYTES})")
        mask = self._read(4)
        opcode = b0 & 0x0F
        if opcode >= CLOSE and (not b0 & 0x80 or n > 125):
            raise ProtocolError(PROTOCOL_ERROR, "control frames must be final and at most 125 bytes")
        if opcode == CONTINUATION or not b0 & 0x80:
            raise ProtocolError(PROTOCOL_ERROR, "fragmented messages are not accepted")
        return opcode, _unmask(self._read(n), mask)

    def receive(self) -> str | None:
        """The next text message; pings are answered. None once the connection is closed."""
        while True:
            try:
                opcode, payload = self._frame()
            except ProtocolError as exc:
                self.close(exc.code, str(exc))
                return None
            except (ConnectionError, OSError, ValueError):
                self.closed.set()
                return None
            if opcode == PING:
                self._send(PONG, payload)
            elif opcode == CLOSE:
                self.close(NORMAL)
                return None
            elif opcode == TEXT:
                return payload.decode("utf-8", "replace")
            elif opcode != PONG:
                self.close(PROTOCOL_ERROR, f"unexpected opcode {opcode}")
                return None
