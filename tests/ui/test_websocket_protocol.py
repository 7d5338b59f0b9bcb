"""The page's RFC 6455 server side over a real socket pair: frames both ways, pings, and bad frames."""

from __future__ import annotations

import os
import socket
import struct
import threading

import pytest

from sextant.services.ui import websocket as wsp


def _masked(opcode: int, payload: bytes, fin: bool = True) -> bytes:
    mask = os.urandom(4)
    n = len(payload)
    size = bytes([0x80 | n]) if n < 126 else bytes([0x80 | 126]) + struct.pack("!H", n)
    body = bytes(b ^ mask[i % 4] for i, b in enumerate(payload))
    return bytes([(0x80 if fin else 0) | opcode]) + size + mask + body


def _read_frame(f) -> tuple[int, bytes]:
    b0, b1 = f.read(2)
    n = b1 & 0x7F
    if n == 126:
        n = struct.unpack("!H", f.read(2))[0]
    elif n == 127:
        n = struct.unpack("!Q", f.read(8))[0]
    return b0 & 0x0F, f.read(n)


@pytest.fixture
def pair():
    server, client = socket.socketpair()
    server.settimeout(5)
    client.settimeout(5)
    ws = wsp.WebSocket(server.makefile("rb"), server.makefile("wb"))
    yield ws, client, client.makefile("rb")
    server.close()
    client.close()


def test_the_accept_key_of_the_rfc_example():
    assert wsp.accept_key("dGhlIHNhbXBsZSBub25jZQ==") == "s3pPLMBiTxaQ9kYGzzhZRbK+xOo="


def test_handshake_errors_say_what_is_missing():
    good = {"upgrade": "websocket", "connection": "keep-alive, Upgrade", "sec-websocket-version": "13",
            "sec-websocket-key": "dGhlIHNhbXBsZSBub25jZQ=="}  # fmt: skip
    assert wsp.handshake_error(good) is None
    assert "Upgrade" in wsp.handshake_error({**good, "upgrade": "h2c"})
    assert "Version must be 13" in wsp.handshake_error({**good, "sec-websocket-version": "8"})
    assert "16 bytes" in wsp.handshake_error({**good, "sec-websocket-key": "c2hvcnQ="})


@pytest.mark.parametrize("size", [5, 300, 70_000])
def test_text_goes_out_in_every_length_encoding(pair, size: int):
    ws, _client, rfile = pair
    text = "é" * (size // 2)
    threading.Thread(target=ws.send_text, args=(text,)).start()
    opcode, payload = _read_frame(rfile)
    assert opcode == wsp.TEXT and payload.decode() == text


def test_masked_text_comes_in_and_pings_are_answered(pair):
    ws, client, rfile = pair
    client.sendall(_masked(wsp.PING, b"are you there") + _masked(wsp.TEXT, b"hello base" * 20))
    assert ws.receive() == "hello base" * 20
    assert _read_frame(rfile) == (wsp.PONG, b"are you there")
    client.sendall(_masked(wsp.CLOSE, struct.pack("!H", 1000)))
    assert ws.receive() is None and ws.closed.is_set()
    opcode, payload = _read_frame(rfile)
    assert opcode == wsp.CLOSE and struct.unpack("!H", payload[:2])[0] == wsp.NORMAL


@pytest.mark.parametrize(
    ("frame", "code", "reason"),
    [
        (bytes([0x81, 5]) + b"hello", wsp.PROTOCOL_ERROR, "must be masked"),
        (_masked(wsp.TEXT, b"part", fin=False), wsp.PROTOCOL_ERROR, "fragmented"),
        (bytes([0x81, 0xFF]) + struct.pack("!Q", 1 << 20) + b"mask", wsp.TOO_BIG, "frame of 1048576 bytes"),
        (_masked(wsp.BINARY, b"\x00")[:1].replace(b"\x82", b"\xc2") + _masked(wsp.BINARY, b"\x00")[1:],
         wsp.PROTOCOL_ERROR, "reserved bits"),
    ],
)  # fmt: skip
def test_a_bad_frame_closes_with_the_reason(pair, frame: bytes, code: int, reason: str):
    ws, client, rfile = pair
    client.sendall(frame)
    assert ws.receive() is None
    opcode, payload = _read_frame(rfile)
    assert opcode == wsp.CLOSE
    assert struct.unpack("!H", payload[:2])[0] == code and reason in payload[2:].decode()
