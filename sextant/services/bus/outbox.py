"""The robot-side durable outbox: records are stored in SQLite before they are sent, and deleted
only when the base acknowledges them.

Each outbox database has a random *epoch* and numbers its records 1, 2, 3 ... (SQLite AUTOINCREMENT
never reuses a number, even after deletes). The base accepts records of an (robot, source, epoch)
strictly in order and acknowledges cumulatively, so the sender is a simple go-back-N: it sends a
window of pending records, and after a silence (or when the base reappears) starts again from the
oldest unacknowledged one. A record is durable (``synchronous=FULL``) when :meth:`Outbox.append`
returns; a SIGKILL or a power cut after that loses nothing.

When the broad link is gone or too slow (records pending and no acknowledgement for
``degraded_after_s``), the sender also publishes a *compact summary* (:mod:`sextant.deploy.compact`) of
each pending detection, alert and mark result, once, at ``sx/<robot>/compact/<source>``, paced to
``compact_rate_hz``: a fallback radio (the SubT 60 B/s network) carries those. The full records stay in
the outbox and go out as usual when acknowledgements resume; the base stores summaries apart, as
previews, so nothing is counted twice. A disk that is full makes :meth:`Outbox.append` raise
:class:`OutboxFull` (what is already stored stays stored and is still sent); the sender reports it at
once on ``sx/<robot>/fault/<source>`` as an ``Alert`` (code ``outbox.full``, at most once a second) and as
a compact summary, and, as soon as acknowledged records have made room, durably: an ``outbox.full``
alert record saying how many records were refused.
"""

from __future__ import annotations

import logging
import sqlite3
import threading
import time
import uuid
from collections.abc import Callable
from pathlib import Path

from google.protobuf.message import Message

from sextant import schemas
from sextant.deploy import compact
from sextant.schemas import Ack, Alert, RecordEnvelope, Severity
from sextant.services.bus import streams as st
from sextant.services.bus.session import Bus, Received

log = logging.getLogger(__name__)

_SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS outbox (
    seq INTEGER PRIMARY KEY AUTOINCREMENT,
    stream TEXT NOT NULL,
    type_name TEXT NOT NULL,
    stamp_ns INTEGER NOT NULL,
    payload BLOB NOT NULL
);
"""


class OutboxFull(OSError):
    """The outbox's disk (or its size limit) is full: the record was not stored."""


def fault_key(robot: str, source: str) -> str:
    """Where a robot service reports a fault that its outbox cannot hold (an ``Alert``)."""
    return f"{st.PREFIX}/{robot}/fault/{source}"


def _is_full(exc: sqlite3.Error) -> bool:
    return getattr(exc, "sqlite_errorcode", None) == sqlite3.SQLITE_FULL or "full" in str(exc)


def open_db(path: Path, synchronous: str = "FULL") -> sqlite3.Connection:
    """An SQLite connection in WAL mode, autocommit (transactions are explicit)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    conn = sqlite3.connect(path, isolation_level=None, check_same_thread=False, timeout=30.0)
    conn.execute("PRAGMA journal_mode=WAL")
    conn.execute(f"PRAGMA synchronous={synchronous}")
    return conn


class Outbox:
    """Durable store of one source's records (thread-safe)."""

    def __init__(
        self, path: str | Path, robot: str, source: str, synchronous: str = "FULL", max_pages: int = 0
    ) -> None:
        """``max_pages`` > 0 caps the database at that many pages (a size-limited outbox)."""
        self.path = Path(path)
        self.robot = robot
        self.source = source
        self._lock = threading.Lock()
        self._db = open_db(self.path, synchronous)
        self.on_full: list[Callable[[str], None]] = []
        """Called (with the error text) whenever an append fails for lack of space."""
        self.refused = 0
        """Appends refused for lack of space and not yet recorded (see :class:`OutboxSender`)."""
        with self._lock:
            self._db.executescript(_SCHEMA)
            if max_pages > 0:
                self._db.execute(f"PRAGMA max_page_count = {int(max_pages)}")
            row = self._db.execute("SELECT value FROM meta WHERE key = 'epoch'").fetchone()
            if row is None:
                self._db.execute("INSERT INTO meta VALUES ('epoch', ?)", (uuid.uuid4().hex,))
                row = self._db.execute("SELECT value FROM meta WHERE key = 'epoch'").fetchone()
        self.epoch: str = row[0]

    def close(self) -> None:
        with self._lock:
            self._db.close()

    def append(self, stream_name: str, msg: Message) -> int:
        """Store a record durably and return its sequence number."""
        stream = st.stream(stream_name)
        if not stream.record:
            raise ValueError(f"{stream_name!r} is a stream, not a record: publish it instead")
        if not isinstance(msg, stream.type):
            raise TypeError(f"record {stream_name!r} is a {schemas.type_name(stream.type)}")
        try:
            with self._lock:
                cur = self._db.execute(
                    "INSERT INTO outbox (stream, type_name, stamp_ns, payload) VALUES (?, ?, ?, ?)",
                    (stream_name, schemas.type_name(msg), msg.header.stamp_ns, msg.SerializeToString()),
                )
                return int(cur.lastrowid or 0)
        except sqlite3.OperationalError as exc:
            if not _is_full(exc):
                raise
            self.refused += 1
            text = f"outbox {self.path} is full: {stream_name} record not stored ({exc})"
            for callback in list(self.on_full):
                callback(text)
            raise OutboxFull(text) from exc

    def pending(self, from_seq: int = 0, limit: int = 256) -> list[RecordEnvelope]:
        """Unacknowledged records with ``seq >= from_seq``, oldest first."""
        with self._lock:
            rows = self._db.execute(
                "SELECT seq, stream, type_name, stamp_ns, payload FROM outbox WHERE seq >= ? "
                "ORDER BY seq LIMIT ?",
                (from_seq, limit),
            ).fetchall()
        envelopes = [self._envelope(*row) for row in rows]
        oldest = self.oldest_seq() or 0
        for env in envelopes:
            env.first_pending_seq = oldest
        return envelopes

    def _envelope(
        self, seq: int, stream: str, type_name: str, stamp_ns: int, payload: bytes
    ) -> RecordEnvelope:
        env = RecordEnvelope(source=self.source, epoch=self.epoch, stream=stream, type_name=type_name)
        env.header.robot = self.robot
        env.header.seq = seq
        env.header.stamp_ns = stamp_ns
        env.payload = payload
        return env

    def acknowledge(self, epoch: str, upto_seq: int) -> int:
        """Delete every record up to ``upto_seq``; returns how many were deleted."""
        if epoch != self.epoch:
            return 0
        with self._lock:
            return self._db.execute("DELETE FROM outbox WHERE seq <= ?", (upto_seq,)).rowcount

    def oldest_seq(self) -> int | None:
        with self._lock:
            row = self._db.execute("SELECT MIN(seq) FROM outbox").fetchone()
        return row[0]

    def last_seq(self) -> int:
        """The highest sequence number ever given (0 for a new outbox)."""
        with self._lock:
            row = self._db.execute("SELECT seq FROM sqlite_sequence WHERE name = 'outbox'").fetchone()
        return int(row[0]) if row else 0

    def count(self) -> int:
        with self._lock:
            return int(self._db.execute("SELECT COUNT(*) FROM outbox").fetchone()[0])


class OutboxSender:
    """Sends an outbox's records over the bus and deletes them as the base acknowledges (go-back-N).

    ``degraded_after_s``: records pending this long without an acknowledgement mean the broad link is
    gone or too slow; then compact summaries go out too (at most ``compact_rate_hz``), until
    acknowledgements resume. (Silence counts from the later of the last acknowledgement and the moment
    records became pending, so an idle sender is not "degraded" by its first new record.) ``state`` is
    ``"ok"`` or ``"degraded"``; ``counters`` counts summaries, full-outbox refusals and degraded periods.
    """

    def __init__(
        self, bus: Bus, outbox: Outbox, window: int = 256, retransmit_s: float = 1.0,
        degraded_after_s: float = 3.0, compact_rate_hz: float = 2.0,
    ) -> None:  # fmt: skip
        self.bus = bus
        self.outbox = outbox
        self.window = window
        self.retransmit_s = retransmit_s
        self.degraded_after_s = degraded_after_s
        self.compact_period_s = 1.0 / compact_rate_hz if compact_rate_hz > 0 else 0.0
        self.state = "ok"
        self.counters: dict[str, float] = {"summaries_sent": 0, "outbox_full": 0, "degraded_periods": 0}
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._next_seq = 0  # next record to send; 0 = from the oldest
        self._acked = 0
        self._last_progress = time.monotonic()
        self._last_ack = time.monotonic()
        self._pending_since: float | None = None
        self._summarized = 0  # highest seq summarized in this degraded period
        self._next_summary = 0.0
        self._last_full_report = -1e9
        self._refusals_tried_at = -1  # ack point at the last try to record refusals
        self._key = st.record_key(outbox.robot, outbox.source)
        self._thread = threading.Thread(target=self._run, name=f"outbox:{outbox.source}", daemon=True)
        outbox.on_full.append(self._on_full)

    def start(self) -> OutboxSender:
        self.bus.subscribe(st.ack_key(self.outbox.robot, self.outbox.source), self._on_ack, Ack, st.ACK.qos)
        self.bus.subscribe_raw(f"{st.ALIVE}/{st.BASE}/**", self._on_base_alive, st.Qos(queue=16))
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._wake.set()
        self._thread.join(timeout=5.0)

    def health_counters(self) -> dict[str, float]:
        """What the service's health record says of this sender (``outbox_pending`` is the shell's)."""
        return {
            "outbox_summaries_sent": float(self.counters["summaries_sent"]),
            "outbox_full": float(self.counters["outbox_full"]),
            "outbox_degraded_periods": float(self.counters["degraded_periods"]),
            "outbox_degraded": float(self.state == "degraded"),
        }

    def notify(self) -> None:
        """Call after :meth:`Outbox.append` to send without waiting for the next poll."""
        self._wake.set()

    def _on_ack(self, _key: str, ack: Message) -> None:
        assert isinstance(ack, Ack)
        if ack.epoch != self.outbox.epoch:
            return
        self.outbox.acknowledge(ack.epoch, ack.upto_seq)
        with self._lock:
            self._last_ack = time.monotonic()
            if ack.upto_seq > self._acked:
                self._acked = ack.upto_seq
                self._last_progress = time.monotonic()
            self._next_seq = max(self._next_seq, ack.upto_seq + 1)
        self._wake.set()

    def _on_base_alive(self, _rx: Received) -> None:
        self._go_back()

    def _go_back(self) -> None:
        with self._lock:
            self._next_seq = 0
            self._last_progress = time.monotonic()
        self._wake.set()

    def _run(self) -> None:
        while not self._stop.is_set():
            self._wake.wait(timeout=0.1)
            self._wake.clear()
            pending = self.outbox.count()
            if time.monotonic() - self._last_progress > self.retransmit_s and pending:
                self._go_back()
                self._wake.clear()
            self._update_state(pending)
            if self.outbox.refused and self._acked != self._refusals_tried_at:
                self._record_refusals()
            self._send_window()
            if self.state == "degraded":
                self._send_summaries()

    def _update_state(self, pending: int) -> None:
        now = time.monotonic()
        if not pending:
            self._pending_since = None
        elif self._pending_since is None:
            self._pending_since = now
        with self._lock:
            silent_s = now - max(self._last_ack, self._pending_since or now)
        if self.state == "ok" and pending and silent_s > self.degraded_after_s:
            self.state = "degraded"
            self.counters["degraded_periods"] += 1
            self._summarized = self._acked
            log.warning("outbox %s: no acknowledgement for %.1f s, sending compact summaries",
                        self.outbox.source, silent_s)  # fmt: skip
        elif self.state == "degraded" and (silent_s < self.degraded_after_s or not pending):
            self.state = "ok"
            log.info("outbox %s: acknowledgements resumed, full records only", self.outbox.source)

    def _send_summaries(self) -> None:
        """Summaries of pending records not yet summarized in this period, paced."""
        if time.monotonic() < self._next_summary:
            return  # the loop wakes at least every 0.1 s
        for env in self.outbox.pending(self._summarized + 1, 16):
            self._summarized = env.header.seq
            if env.stream not in compact.KINDS:
                continue
            record = schemas.message_type(env.type_name)()
            record.ParseFromString(env.payload)
            self._put_summary(compact.encode(env.stream, env.header.seq, record))
            self._next_summary = time.monotonic() + self.compact_period_s
            if self.compact_period_s:
                return

    def _put_summary(self, data: bytes) -> None:
        self.bus.put_raw(compact.compact_key(self.outbox.robot, self.outbox.source), data, "compact",
                         compact.COMPACT)  # fmt: skip
        self.counters["summaries_sent"] += 1

    def _record_refusals(self) -> None:
        """Once acknowledgements made room: an alert record of the appends that were refused."""
        self._refusals_tried_at = self._acked
        refused = self.outbox.refused
        text = f"{refused} record(s) refused: outbox {self.outbox.path} was full"
        alert = Alert(severity=Severity.SEVERITY_ERROR, code="outbox.full", text=text,
                      source=self.outbox.source)  # fmt: skip
        alert.header.stamp_ns = self.bus.now_ns()
        try:
            self.outbox.append("alert", alert)
        except OutboxFull:
            self.outbox.refused -= 1  # this alert itself is not one of the producer's records
            return
        self.outbox.refused -= refused
        self._wake.set()

    def _on_full(self, text: str) -> None:
        """Report a full outbox at once: as an Alert on the fault key and as a compact summary."""
        self.counters["outbox_full"] += 1
        if time.monotonic() - self._last_full_report < 1.0:
            return
        self._last_full_report = time.monotonic()
        alert = Alert(severity=Severity.SEVERITY_ERROR, code="outbox.full", text=text,
                      source=self.outbox.source)  # fmt: skip
        alert.header.stamp_ns = self.bus.now_ns()
        alert.header.robot = self.outbox.robot
        try:
            self.bus.put(fault_key(self.outbox.robot, self.outbox.source), alert, st.ACK.qos)
            self._put_summary(compact.encode("alert", 0, alert))
        except Exception:  # reporting must never hide the original error
            log.exception("could not report the full outbox")
        log.error("%s", text)

    def _send_window(self) -> None:
        with self._lock:
            start = self._next_seq
            in_flight = max(0, start - 1 - self._acked) if start else 0
        room = self.window - in_flight
        if room <= 0:
            return
        batch = self.outbox.pending(start, room)
        for env in batch:
            if self._stop.is_set():
                return
            self.bus.put_raw(self._key, env.SerializeToString(), schemas.type_name(env), st.ENVELOPE.qos)
        if batch:
            with self._lock:
                self._next_seq = max(self._next_seq, batch[-1].header.seq + 1)
            if len(batch) == room:
                self._wake.set()
