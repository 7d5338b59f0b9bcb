"""A user-space netem: forwards Ethernet frames between two interfaces, losing and delaying them.

This machine's kernel has no ``sch_netem`` (and no module loader), so a robot's link is impaired here:
``impair.py DEV_A DEV_B CONTROL_JSON`` bridges DEV_A and DEV_B (AF_PACKET), dropping each frame with
probability ``loss`` and holding the rest ``delay_ms`` (each direction), as read from CONTROL_JSON
(``{"loss": 0.3, "delay_ms": 300}``), which it re-reads when it changes. Prints ``bridging`` when up.
"""

from __future__ import annotations

import contextlib
import heapq
import json
import random
import select
import socket
import struct
import sys
import time
from pathlib import Path

ETH_P_ALL = 0x0003
PACKET_OUTGOING = 4


def _sum16(data: bytes) -> int:
    if len(data) % 2:
        data += b"\0"
    total = sum(struct.unpack(f"!{len(data) // 2}H", data))
    while total >> 16:
        total = (total & 0xFFFF) + (total >> 16)
    return total


def with_checksum(frame: bytes) -> bytes:
    """The frame with its TCP/UDP checksum computed: the sending stack left it to the (veth) "hardware",
    and a frame taken off one interface and put onto another would otherwise arrive corrupt."""
    if len(frame) < 34 or frame[12:14] != b"\x08\x00":
        return frame
    ihl = (frame[14] & 0x0F) * 4
    proto, total_len = frame[23], struct.unpack_from("!H", frame, 16)[0]
    offset = {6: 16, 17: 6}.get(proto)
    start = 14 + ihl
    if offset is None or 14 + total_len > len(frame) or start + offset + 2 > 14 + total_len:
        return frame
    segment = bytearray(frame[start : 14 + total_len])
    segment[offset : offset + 2] = b"\0\0"
    pseudo = frame[26:34] + struct.pack("!BBH", 0, proto, len(segment))
    checksum = (~_sum16(pseudo + bytes(segment))) & 0xFFFF
    if proto == 17 and checksum == 0:
        checksum = 0xFFFF
    struct.pack_into("!H", segment, offset, checksum)
    return frame[:start] + bytes(segment) + frame[14 + total_len :]


def _open(dev: str) -> socket.socket:
    sock = socket.socket(socket.AF_PACKET, socket.SOCK_RAW, socket.htons(ETH_P_ALL))
    sock.bind((dev, 0))
    sock.setblocking(False)
    return sock


def _settings(path: Path) -> tuple[float, float]:
    try:
        data = json.loads(path.read_text() or "{}")
    except (OSError, ValueError):
        return 0.0, 0.0
    return float(data.get("loss", 0.0)), float(data.get("delay_ms", 0.0)) / 1000


def main(dev_a: str, dev_b: str, control: Path) -> None:
    socks = {dev_a: _open(dev_a), dev_b: _open(dev_b)}
    other = {socks[dev_a]: socks[dev_b], socks[dev_b]: socks[dev_a]}
    loss, delay_s = _settings(control)
    mtime = control.stat().st_mtime_ns if control.exists() else 0
    held: list[tuple[float, int, socket.socket, bytes]] = []
    n = 0
    rng = random.Random(1)
    print("bridging", flush=True)
    next_check = time.monotonic()
    while True:
        now = time.monotonic()
        if now >= next_check:
            next_check = now + 0.2
            current = control.stat().st_mtime_ns if control.exists() else 0
            if current != mtime:
                mtime = current
                loss, delay_s = _settings(control)
        timeout = max(0.0, min(held[0][0] - now, 0.2)) if held else 0.2
        ready, _, _ = select.select(list(other), [], [], timeout)
        for sock in ready:
            while True:
                try:
                    frame, address = sock.recvfrom(65536)
                except BlockingIOError:
                    break
                except OSError:  # the interface is down (a link cut): nothing to forward until it is up
                    time.sleep(0.05)
                    break
                if address[2] == PACKET_OUTGOING:
                    continue  # our own send on this interface
                if loss and rng.random() < loss:
                    continue
                n += 1
                heapq.heappush(held, (time.monotonic() + delay_s, n, other[sock], with_checksum(frame)))
        now = time.monotonic()
        while held and held[0][0] <= now:
            _due, _n, out, frame = heapq.heappop(held)
            with contextlib.suppress(OSError):  # interface down (a link cut): lost, as on a radio
                out.send(frame)


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2], Path(sys.argv[3]))
