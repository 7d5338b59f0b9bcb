"""SICK LMS 2xx (LMS 200/291) laser scanner over RS-232/422: telegram codec and the ``laser`` driver.

The telegram protocol (SICK "LMS 2xx telegram listing")::

    STX 0x02 | ADR | LEN (2, little endian) | CMD | DATA ... | [STATUS] | CRC (2, little endian)

``ADR`` is 0x00 from the host and 0x80 | address from the scanner; ``LEN`` counts CMD, DATA and, in
the scanner's replies, the STATUS byte. The CRC is SICK's own CRC-16 over everything before it
(:func:`crc16`). The scanner acknowledges each host telegram with ACK 0x06 (NAK 0x15 if it could not
read it) before its reply, whose command is the request's with bit 7 set.

Commands used here: 0x20 mode change (0x24 continuous output of all values, 0x25 back to output on
request only, 0x40/0x41/0x42/0x48 baud rate 38400/19200/9600/500000; reply 0xA0, 0 = done), 0x3A
type request (reply 0xBA, the type as text), 0x3B variant (angular range 100/180 deg and resolution
1/0.5/0.25 deg in 1/100 deg; reply 0xBB, 1 = accepted). Scan data come as 0xB0 telegrams: a word with
the number of values (bits 0-9), the interlace offset of a partial scan (bits 11-12, times 0.25 deg),
the partial-scan flag (bit 13) and the unit (bits 14-15: 0 cm, 1 mm); then one word per beam whose low
13 bits (8/80 m modes; 14 or 15 bits in the 16 and 32 m modes) are the range and whose top bits carry
field flags, bit 15 being "dazzled" in the default 8/80 m mode. The eight values just below the field
maximum are error codes (no echo, dazzled, overflow ...): they, zero and dazzled beams are "no return".

Beam timing: the mirror turns at 75 Hz (13.33 ms per sweep) and fires once per degree. A 0.5 deg scan
is two sweeps, the second offset by 0.5 deg; a 0.25 deg scan (100 deg only) four. Within a sweep a
beam fires at its angle's fraction of a turn. So beam i of a complete scan comes from sweep i mod n and
fires ``phase * T + (angle_i - angle_0) / 360 deg * T`` after the first beam; the scan's stamp is the
first beam's time, estimated from when the telegram was read minus its transmission time at the
session baud, minus the time from the first to the last beam, minus a configurable latency.

The first half of the module is the pure codec (no I/O, no clock); :func:`run` is the process.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Literal

import numpy as np
import serial

from sextant.drivers.device import SCANNER_COUNTERS, DeviceEvents, NoAnswer, keep_device_running
from sextant.drivers.link import FrameScanner, LinkLost, Parse, SerialConfig, SerialLink
from sextant.schemas import Header, LaserScan

if TYPE_CHECKING:
    from sextant.services.bus.shell import ServiceContext

log = logging.getLogger(__name__)

STX = 0x02
ACK = 0x06
NAK = 0x15
HOST_ADDRESS = 0x00
REPLY_BIT = 0x80
MAX_LENGTH = 812
"""Largest LEN the scanner sends (401 values in 0.25 deg mode fit)."""

CMD_MODE = 0x20
CMD_TYPE = 0x3A
CMD_VARIANT = 0x3B
REPLY_MODE = 0xA0
REPLY_SCAN = 0xB0
REPLY_TYPE = 0xBA
REPLY_VARIANT = 0xBB

MODE_CONTINUOUS = 0x24
MODE_ON_REQUEST = 0x25
BAUD_MODES: dict[int, int] = {38400: 0x40, 19200: 0x41, 9600: 0x42, 500000: 0x48}
POWER_ON_BAUD = 9600

UNITS_M: dict[int, float] = {0: 0.01, 1: 0.001}
"""Unit code (bits 14-15 of the value count) to metres."""

MeasuringMode = Literal["8m_80m_dazzle", "8m_80m", "16m", "32m"]
MEASURING_MODES: dict[str, tuple[int, int | None]] = {
    "8m_80m_dazzle": (13, 15),
    "8m_80m": (13, None),
    "16m": (14, None),
    "32m": (15, None),
}
"""Measuring mode → (bits of the range value, bit of the dazzle flag)."""
ERROR_CODES = 8
"""How many values just below a range field's maximum are error codes rather than ranges."""


# --- framing ------------------------------------------------------------------------------------


def crc16(data: bytes) -> int:
    """SICK's CRC-16 (the ``CRC_POLYNOM`` 0x8005 loop of the telegram listing)."""
    crc = 0
    previous = 0
    for byte in data:
        crc = ((crc & 0x7FFF) << 1) ^ 0x8005 if crc & 0x8000 else crc << 1
        crc = (crc ^ (byte | (previous << 8))) & 0xFFFF
        previous = byte
    return crc


def encode_telegram(command: int, data: bytes = b"", address: int = HOST_ADDRESS) -> bytes:
    body = bytes([command]) + data
    head = bytes([STX, address]) + len(body).to_bytes(2, "little")
    return head + body + crc16(head + body).to_bytes(2, "little")


def encode_mode(mode: int) -> bytes:
    return encode_telegram(CMD_MODE, bytes([mode]))


def encode_baud(baud: int) -> bytes:
    return encode_mode(BAUD_MODES[baud])


def encode_variant(angle_range_deg: int, resolution_deg: float) -> bytes:
    data = angle_range_deg.to_bytes(2, "little") + round(resolution_deg * 100).to_bytes(2, "little")
    return encode_telegram(CMD_VARIANT, data)


def encode_type_request() -> bytes:
    return encode_telegram(CMD_TYPE)


def _skip_to_candidate(buf: bytes) -> int:
    """Bytes before the next one that may start a reply (STX, ACK or NAK)."""
    for i in range(1, len(buf)):
        if buf[i] in (STX, ACK, NAK):
            return i
    return len(buf)


def parse_reply(buf: bytes) -> tuple[Parse, int]:
    """Frame parser for what the scanner sends: replies with the address's bit 7 set, ACK, NAK.

    ACK comes right before a reply and NAK alone, so a 0x06 or 0x15 followed by anything but STX, ACK
    or NAK is a data byte of a damaged telegram, not an answer.
    """
    if buf[0] in (ACK, NAK):
        if len(buf) == 1 or buf[1] in (STX, ACK, NAK):
            return Parse.FRAME, 1
        return Parse.GARBAGE, 1
    if buf[0] != STX:
        return Parse.GARBAGE, _skip_to_candidate(buf)
    if len(buf) < 4:
        return Parse.NEED_MORE, 0
    length = buf[2] | buf[3] << 8
    if not buf[1] & REPLY_BIT or not 2 <= length <= MAX_LENGTH:
        return Parse.GARBAGE, 1
    total = 4 + length + 2
    if len(buf) < total:
        return Parse.NEED_MORE, 0
    if crc16(buf[: total - 2]) != int.from_bytes(buf[total - 2 : total], "little"):
        return Parse.CORRUPT, total
    return Parse.FRAME, total


@dataclass(frozen=True)
class Reply:
    """A scanner reply; ACK and NAK are replies with that ``command`` and no data."""

    command: int
    data: bytes = b""
    status: int = 0

    @property
    def is_ack(self) -> bool:
        return self.command == ACK

    @property
    def is_nak(self) -> bool:
        return self.command == NAK


def decode_reply(frame: bytes) -> Reply:
    """A frame accepted by :func:`parse_reply` as a :class:`Reply`."""
    if len(frame) == 1:
        return Reply(frame[0])
    return Reply(command=frame[4], data=frame[5:-3], status=frame[-3])


@dataclass(frozen=True)
class DeviceStatus:
    """The status byte that ends every reply."""

    error_class: int
    """0 no error, 1 information, 2 warning, 3 error, 4 fatal error."""
    restarting: bool
    implausible: bool
    polluted: bool

    @classmethod
    def decode(cls, status: int) -> DeviceStatus:
        return cls(status & 0x07, bool(status & 0x20), bool(status & 0x40), bool(status & 0x80))

    @property
    def ok(self) -> bool:
        return self.error_class < 2 and not self.implausible


# --- scan data ----------------------------------------------------------------------------------


class ScanError(ValueError):
    """A scan telegram that passed its CRC but whose content does not make sense."""


@dataclass(frozen=True)
class ScanTelegram:
    """The content of one 0xB0 telegram: raw beam words, their unit, and the interlace offset."""

    raw: np.ndarray
    unit_m: float
    partial: bool
    partial_index: int
    """Interlace offset of a partial scan in 0.25 deg steps."""
    status: int


def decode_scan(reply: Reply) -> ScanTelegram:
    data = reply.data
    if reply.command != REPLY_SCAN or len(data) < 2:
        raise ScanError(f"not scan data: command 0x{reply.command:02X}, {len(data)} bytes")
    word = data[0] | data[1] << 8
    count = word & 0x03FF
    unit_code = word >> 14
    if unit_code not in UNITS_M:
        raise ScanError(f"unknown unit code {unit_code}")
    if len(data) < 2 + 2 * count:
        raise ScanError(f"{count} values announced, {(len(data) - 2) // 2} sent")
    raw = np.frombuffer(data, dtype="<u2", count=count, offset=2).astype(np.uint16)
    return ScanTelegram(raw, UNITS_M[unit_code], bool(word & 0x2000), (word >> 11) & 0x3, reply.status)


def ranges_from_raw(
    raw: np.ndarray, unit_m: float, mode: MeasuringMode, range_max_m: float
) -> tuple[np.ndarray, np.ndarray]:
    """Ranges in metres (NaN: no return) and the dazzled-beam mask, from raw beam words."""
    bits, dazzle_bit = MEASURING_MODES[mode]
    field_max = (1 << bits) - 1
    value = raw & field_max
    dazzled = ((raw >> dazzle_bit) & 1).astype(bool) if dazzle_bit is not None else np.zeros(raw.size, bool)
    ranges_m = value.astype(np.float64) * unit_m
    no_return = (value == 0) | (value > field_max - ERROR_CODES) | dazzled | (ranges_m > range_max_m)
    ranges_m[no_return] = np.nan
    return ranges_m, dazzled


def encode_scan_word(count: int, unit_code: int, partial_index: int = 0, partial: bool = False) -> bytes:
    """The first word of scan data (for tests of the decoder)."""
    word = count | partial_index << 11 | int(partial) << 13 | unit_code << 14
    return word.to_bytes(2, "little")


# --- geometry and timing ------------------------------------------------------------------------

VARIANTS = {(180, 1.0), (180, 0.5), (100, 1.0), (100, 0.5), (100, 0.25)}
"""Angular range and resolution combinations the LMS 2xx offers."""


@dataclass(frozen=True)
class ScanGeometry:
    angle_range_deg: int = 180
    resolution_deg: float = 0.5
    sweep_period_s: float = 1.0 / 75.0

    def validate(self) -> None:
        if (self.angle_range_deg, self.resolution_deg) not in VARIANTS:
            raise ValueError(
                f"angle_range_deg {self.angle_range_deg} with resolution_deg {self.resolution_deg}: "
                f"the LMS 2xx offers {', '.join(f'{a} deg at {r}' for a, r in sorted(VARIANTS))}"
            )

    @property
    def sweeps(self) -> int:
        """Interlaced sweeps per scan: 1 at 1 deg, 2 at 0.5 deg, 4 at 0.25 deg."""
        return round(1.0 / self.resolution_deg)

    @property
    def beam_count(self) -> int:
        return round(self.angle_range_deg / self.resolution_deg) + 1

    @property
    def sweep_beam_count(self) -> int:
        return self.angle_range_deg + 1

    @property
    def partial_indices(self) -> list[int]:
        """The interlace offsets (in 0.25 deg) of the sweeps of a scan, in the order they are taken."""
        step = round(self.resolution_deg / 0.25)
        return [k * step for k in range(self.sweeps)]

    @property
    def angle_min_rad(self) -> float:
        return -math.radians(self.angle_range_deg) / 2.0

    @property
    def angle_increment_rad(self) -> float:
        return math.radians(self.resolution_deg)

    def interlace_phase(self) -> np.ndarray:
        return (np.arange(self.beam_count) % self.sweeps).astype(np.uint32)

    def beam_time_offsets_s(self) -> np.ndarray:
        """When each beam fires after the first beam of the first sweep."""
        angle_from_first_rad = np.arange(self.beam_count) * self.angle_increment_rad
        within_sweep = angle_from_first_rad / (2.0 * math.pi)
        return (self.interlace_phase() + within_sweep) * self.sweep_period_s

    @property
    def scan_span_s(self) -> float:
        """From the first beam of a scan to its last."""
        return float(self.beam_time_offsets_s().max())


class InterlaceAssembler:
    """Merges partial scans (one telegram per interlaced sweep) into complete scans."""

    def __init__(self, geometry: ScanGeometry) -> None:
        self.geometry = geometry
        self._sweeps: list[ScanTelegram] = []
        self.incomplete = 0
        """Partial scans dropped because a sweep of their scan was missing."""

    def add(self, telegram: ScanTelegram) -> ScanTelegram | None:
        """The merged scan once its last sweep arrived, else None."""
        expected = self.geometry.partial_indices
        if telegram.partial_index in expected:
            # Sweep k holds beams k, k + n, ...: the later sweeps of a 0.25 deg scan have one beam less.
            sweep = expected.index(telegram.partial_index)
            count = len(range(sweep, self.geometry.beam_count, len(expected)))
            if telegram.raw.size != count:
                raise ScanError(f"partial scan of {telegram.raw.size} values, expected {count}")
        if telegram.partial_index == expected[0]:
            self.incomplete += len(self._sweeps)
            self._sweeps = [telegram]
        elif self._sweeps and telegram.partial_index == expected[len(self._sweeps)]:
            self._sweeps.append(telegram)
        else:
            self.incomplete += len(self._sweeps) + 1
            self._sweeps = []
            return None
        if len(self._sweeps) < len(expected):
            return None
        return self._merge()

    def _merge(self) -> ScanTelegram:
        sweeps, self._sweeps = self._sweeps, []
        n = len(sweeps)
        raw = np.empty(self.geometry.beam_count, np.uint16)
        for k, sweep in enumerate(sweeps):
            raw[k::n] = sweep.raw
        status = 0
        for sweep in sweeps:
            status |= sweep.status
        if len({s.unit_m for s in sweeps}) != 1:
            raise ScanError("the sweeps of one scan have different units")
        return ScanTelegram(raw, sweeps[0].unit_m, False, 0, status)


def build_scan(
    geometry: ScanGeometry,
    ranges_m: np.ndarray,
    stamp_ns: int,
    status: int,
    frame_id: str = "laser",
    beam_width_rad: float = 0.01,
    range_min_m: float = 0.1,
    range_max_m: float = 80.0,
) -> LaserScan:
    return LaserScan(
        header=Header(stamp_ns=stamp_ns, frame_id=frame_id),
        angle_min_rad=geometry.angle_min_rad,
        angle_increment_rad=geometry.angle_increment_rad,
        ranges_m=ranges_m.tolist(),
        beam_width_rad=beam_width_rad,
        interlace_phase=geometry.interlace_phase().tolist(),
        beam_time_offset_us=np.round(geometry.beam_time_offsets_s() * 1e6).astype(np.int64).tolist(),
        range_min_m=range_min_m,
        range_max_m=range_max_m,
        device_status=status,
    )


# --- the driver ---------------------------------------------------------------------------------


@dataclass
class LaserConfig:
    """The ``[laser]`` table."""

    backend: Literal["serial"] = "serial"
    serial: SerialConfig = field(default_factory=SerialConfig)
    """``serial.baud`` is the rate the scanner is expected at first (9600 after power-on)."""
    session_baud: int = 38400
    """Switched to after the handshake: 9600, 19200, 38400 or 500000 (RS-422 only)."""
    angle_range_deg: int = 180
    resolution_deg: float = 0.5
    measuring_mode: MeasuringMode = "8m_80m_dazzle"
    sweep_frequency_hz: float = 75.0
    range_min_m: float = 0.1
    range_max_m: float = 80.0
    beam_width_rad: float = 0.01
    latency_s: float = 0.0
    """Extra delay between the last beam and the start of transmission, if measured."""
    reply_timeout_s: float = 1.0
    data_timeout_s: float = 3.0
    """No scan for this long while streaming: the scanner is given up and reinitialised."""
    frame_id: str = "laser"

    def validate(self) -> None:
        if self.session_baud not in BAUD_MODES:
            raise ValueError(f"session_baud: {self.session_baud} is not one of {sorted(BAUD_MODES)}")
        self.geometry.validate()
        for name in ("sweep_frequency_hz", "range_max_m", "reply_timeout_s", "data_timeout_s"):
            if getattr(self, name) <= 0:
                raise ValueError(f"{name}: must be positive")

    @property
    def geometry(self) -> ScanGeometry:
        return ScanGeometry(self.angle_range_deg, self.resolution_deg, 1.0 / self.sweep_frequency_hz)


LASER_COUNTERS = {
    **SCANNER_COUNTERS,
    "scans_published": 0.0,
    "scans_rejected": 0.0,
    "beams_dazzled": 0.0,
    "device_errors": 0.0,
}


class LmsDriver:
    """One scanner on one link: handshake, streaming, and the way back to 9600 baud on exit."""

    def __init__(
        self,
        config: LaserConfig,
        link: SerialLink,
        events: DeviceEvents,
        publish: Callable[[LaserScan], None],
        now_ns: Callable[[], int],
    ) -> None:
        self.config = config
        self.geometry = config.geometry
        self.link = link
        self.events = events
        self.publish = publish
        self.now_ns = now_ns
        self.counters = events.ctx.counters
        self.scanner = FrameScanner(parse_reply)
        self.assembler = InterlaceAssembler(self.geometry)
        self.expected_baud = config.serial.baud
        self.streaming = False
        self._first_sweep_sent_ns = 0
        self._closing = False

    # -- commands
    def _await(self, expect: int, timeout_s: float) -> Reply:
        deadline = time.monotonic() + timeout_s
        # Stop ends the wait, except for the answers to the shutdown commands themselves.
        while time.monotonic() < deadline and (self._closing or not self.link.stop.is_set()):
            for frame in self.scanner.feed(self.link.read()):
                reply = decode_reply(frame)
                if reply.is_nak:
                    raise NoAnswer("the scanner could not read the telegram (NAK)")
                if reply.command == expect:
                    return reply
        raise NoAnswer(f"no reply 0x{expect:02X} within {timeout_s:.1f} s")

    def command(self, telegram: bytes, expect: int, tries: int = 3) -> Reply:
        error: NoAnswer | None = None
        for _ in range(tries):
            self.link.write(telegram)
            try:
                return self._await(expect, self.config.reply_timeout_s)
            except NoAnswer as exc:
                error = exc
        assert error is not None
        raise error

    def _candidate_bauds(self) -> list[int]:
        order = [self.expected_baud, POWER_ON_BAUD, self.config.session_baud, *BAUD_MODES]
        return list(dict.fromkeys(order))

    def find_baud(self) -> tuple[int, str]:
        """Try the baud rates the scanner may be at; returns the one that answered and its type."""
        for baud in self._candidate_bauds():
            self.link.set_baud(baud)
            self.link.flush_input()
            self.scanner.reset()
            try:
                reply = self.command(encode_type_request(), REPLY_TYPE, tries=1)
            except NoAnswer:
                continue
            return baud, reply.data.decode("ascii", "replace").strip("\x00 ")
        bauds = ", ".join(str(b) for b in self._candidate_bauds())
        raise NoAnswer(f"no SICK LMS answer on {self.config.serial.port} at {bauds} baud")

    def switch_baud(self, baud: int) -> None:
        reply = self.command(encode_baud(baud), REPLY_MODE)
        if reply.data[:1] != b"\x00":
            raise NoAnswer(f"the scanner refused {baud} baud (answer {reply.data.hex()})")
        # The scanner answers at the old rate, then switches; so do we.
        self.link.set_baud(baud)
        self.expected_baud = baud
        self.link.flush_input()
        self.scanner.reset()
        self.command(encode_type_request(), REPLY_TYPE)

    def initialise(self) -> str:
        baud, device_type = self.find_baud()
        self.expected_baud = baud
        cfg, geometry = self.config, self.geometry
        if baud != cfg.session_baud:
            self.switch_baud(cfg.session_baud)
        variant = f"{geometry.angle_range_deg} deg at {geometry.resolution_deg} deg"
        reply = self.command(encode_variant(geometry.angle_range_deg, geometry.resolution_deg), REPLY_VARIANT)
        if reply.data[:1] != b"\x01":
            raise NoAnswer(f"the scanner refused {variant}")
        reply = self.command(encode_mode(MODE_CONTINUOUS), REPLY_MODE)
        if reply.data[:1] != b"\x00":
            raise NoAnswer(f"the scanner refused continuous output (answer {reply.data.hex()})")
        self.streaming = True
        name = device_type or "SICK LMS"
        return f"{name} on {cfg.serial.port} streaming at {cfg.session_baud} baud, {variant}"

    # -- streaming
    def forget_session(self) -> None:
        """After the link was lost: the scanner must be set up again, a partial telegram is garbage."""
        self.streaming = False
        self.scanner.reset()

    def stream(self) -> None:
        last_scan = time.monotonic()
        while not self.link.stop.is_set():
            data = self.link.read()
            read_ns = self.now_ns()
            frames = list(self.scanner.feed(data))
            # Frames read together left the scanner one after another: each started this many bytes
            # before the read's end (a reader that fell behind must not give two scans one stamp).
            behind = sum(len(f) for f in frames)
            for frame in frames:
                if self._handle(decode_reply(frame), behind, read_ns):
                    last_scan = time.monotonic()
                behind -= len(frame)
            self.events.scanner_counters(self.scanner.counters)
            if time.monotonic() - last_scan > self.config.data_timeout_s:
                raise self.link.reset(
                    f"no scan from {self.config.serial.port} for {self.config.data_timeout_s:.1f} s"
                )

    def _handle(self, reply: Reply, bytes_behind: int, read_ns: int) -> bool:
        """Publish a scan telegram (or keep a partial one); True if it was good scan data.

        ``bytes_behind``: the bytes from the telegram's first to the last one read at ``read_ns``."""
        if reply.command != REPLY_SCAN:
            return False
        # When the telegram's first byte left the scanner, i.e. just after its last beam was taken.
        sent_ns = read_ns - round(bytes_behind * 10.0 / self.expected_baud * 1e9)
        try:
            telegram = decode_scan(reply)
            if telegram.partial:
                if telegram.partial_index == self.geometry.partial_indices[0]:
                    self._first_sweep_sent_ns = sent_ns
                merged = self.assembler.add(telegram)
                if merged is None:
                    return True
                telegram = merged
                last_beam_s = (self.geometry.sweep_beam_count - 1) / 360.0 * self.geometry.sweep_period_s
                stamp_ns = self._first_sweep_sent_ns - round(last_beam_s * 1e9)
            elif telegram.raw.size == self.geometry.beam_count:
                stamp_ns = sent_ns - round(self.geometry.scan_span_s * 1e9)
            else:
                raise ScanError(f"{telegram.raw.size} values, expected {self.geometry.beam_count}")
        except ScanError as exc:
            self.counters["scans_rejected"] += 1
            log.warning("laser: rejected scan telegram: %s", exc)
            return False
        self._publish(telegram, stamp_ns - round(self.config.latency_s * 1e9))
        return True

    def _publish(self, telegram: ScanTelegram, stamp_ns: int) -> None:
        cfg = self.config
        ranges_m, dazzled = ranges_from_raw(
            telegram.raw, telegram.unit_m, cfg.measuring_mode, cfg.range_max_m
        )
        if not DeviceStatus.decode(telegram.status).ok:
            self.counters["device_errors"] += 1
        self.counters["beams_dazzled"] += float(dazzled.sum())
        scan = build_scan(
            self.geometry,
            ranges_m,
            stamp_ns,
            telegram.status,
            cfg.frame_id,
            cfg.beam_width_rad,
            cfg.range_min_m,
            cfg.range_max_m,
        )
        self.publish(scan)
        self.counters["scans_published"] += 1

    def shutdown(self) -> None:
        """Leave the scanner as it was found at power-on: output on request, 9600 baud."""
        if not self.streaming or self.link.port is None:
            return
        self.streaming = False
        self._closing = True
        try:
            self.command(encode_mode(MODE_ON_REQUEST), REPLY_MODE, tries=2)
            if self.expected_baud != POWER_ON_BAUD:
                self.command(encode_baud(POWER_ON_BAUD), REPLY_MODE, tries=2)
                self.link.set_baud(POWER_ON_BAUD)
            log.info("laser: scanner back to output on request at %d baud", POWER_ON_BAUD)
        except (NoAnswer, LinkLost, OSError, serial.SerialException) as exc:
            log.warning("laser: could not restore the scanner's mode and baud: %s", exc)


def run(ctx: ServiceContext) -> None:
    """The ``laser`` service: initialise the scanner, publish its scans, reconnect when it goes."""
    config = ctx.table(LaserConfig)
    events = DeviceEvents(ctx, "laser", LASER_COUNTERS)
    link = SerialLink(config.serial, ctx.stop, on_event=events.on_link_event)
    driver = LmsDriver(config, link, events, lambda scan: ctx.bus.publish("scan", scan), ctx.now_ns)
    try:
        keep_device_running(
            ctx, events, link, driver.initialise, driver.stream, on_lost=driver.forget_session
        )
    finally:
        driver.shutdown()
        link.close()
        events.close()


# --- probe --------------------------------------------------------------------------------------


def probe(port: str, baud: int | None) -> str | None:
    """``sextant drivers probe``: does a SICK LMS 2xx answer a type request on ``port``?"""
    for rate in [baud] if baud else [POWER_ON_BAUD, 38400, 500000, 19200]:
        with serial.serial_for_url(port, baudrate=rate, timeout=0.05) as dev:
            dev.reset_input_buffer()
            dev.write(encode_type_request())
            scanner = FrameScanner(parse_reply)
            deadline = time.monotonic() + 0.3
            while time.monotonic() < deadline:
                for frame in scanner.feed(dev.read(256)):
                    reply = decode_reply(frame)
                    if reply.command == REPLY_TYPE:
                        name = reply.data.decode("ascii", "replace").strip("\x00 ")
                        return f"SICK LMS 2xx ({name or 'type unknown'}) at {rate} baud"
    return None
