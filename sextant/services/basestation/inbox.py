"""The base station's durable inbox: records from every robot, stored once, in order.

Records of one (robot, source, epoch) are accepted strictly in sequence: the next expected one is
stored, an earlier one is a duplicate (acknowledged again, not stored), a later one means a gap (not
stored; the robot's go-back-N sender will fill it). The stored record keeps the robot's stamp and the
stamp corrected to the base clock.

Compact summaries (previews of records sent over a fallback link, :mod:`sextant.deploy.compact`) are
kept apart in ``summaries``, once each, and never count as records; faults a robot reports outside its
outbox (a full disk) are kept in ``faults``.
"""

from __future__ import annotations

import enum
import sqlite3
import threading
from dataclasses import dataclass
from pathlib import Path

from sextant.deploy.compact import Summary
from sextant.schemas import Alert, RecordEnvelope
from sextant.services.bus.outbox import open_db

_SCHEMA = """
CREATE TABLE IF NOT EXISTS records (
    robot TEXT NOT NULL, source TEXT NOT NULL, epoch TEXT NOT NULL, seq INTEGER NOT NULL,
    stream TEXT NOT NULL, type_name TEXT NOT NULL,
    stamp_ns INTEGER NOT NULL, corrected_stamp_ns INTEGER NOT NULL, clock_offset_ns INTEGER NOT NULL,
    received_ns INTEGER NOT NULL, payload BLOB NOT NULL,
    PRIMARY KEY (robot, source, epoch, seq)
);
CREATE TABLE IF NOT EXISTS summaries (
    robot TEXT NOT NULL, source TEXT NOT NULL, seq INTEGER NOT NULL, stream TEXT NOT NULL,
    stamp_s INTEGER NOT NULL, received_ns INTEGER NOT NULL, payload BLOB NOT NULL,
    PRIMARY KEY (robot, source, seq, stream, stamp_s)
);
CREATE TABLE IF NOT EXISTS faults (
    robot TEXT NOT NULL, source TEXT NOT NULL, code TEXT NOT NULL, text TEXT NOT NULL,
    stamp_ns INTEGER NOT NULL, received_ns INTEGER NOT NULL
);
CREATE TABLE IF NOT EXISTS progress (
    robot TEXT NOT NULL, source TEXT NOT NULL, epoch TEXT NOT NULL, upto_seq INTEGER NOT NULL,
    PRIMARY KEY (robot, source, epoch)
);
"""


class Verdict(enum.Enum):
    STORED = "stored"
    DUPLICATE = "duplicate"
    GAP = "gap"


@dataclass(frozen=True)
class StoredRecord:
    robot: str
    source: str
    epoch: str
    seq: int
    stream: str
    type_name: str
    stamp_ns: int
    corrected_stamp_ns: int
    clock_offset_ns: int
    payload: bytes


def corrected_stamp_ns(stamp_ns: int, clock_offset_ns: int) -> int:
    """A robot's stamp on the base's clock; 0 (the record was made before its service had a time) stays
    0, unknown, rather than becoming an instant in 1970."""
    return stamp_ns - clock_offset_ns if stamp_ns else 0


class Inbox:
    def __init__(self, path: str | Path, synchronous: str = "FULL") -> None:
        self.path = Path(path)
        self._lock = threading.Lock()
        self._db = open_db(self.path, synchronous)
        self._db.executescript(_SCHEMA)

    def close(self) -> None:
        with self._lock:
            self._db.close()

    def accept(self, env: RecordEnvelope, clock_offset_ns: int, received_ns: int) -> tuple[Verdict, int]:
        """Store ``env`` if it is the next in its sequence. Returns the verdict and the ack point."""
        return self.accept_batch([(env, clock_offset_ns)], received_ns)[0]

    def accept_batch(
        self, batch: list[tuple[RecordEnvelope, int]], received_ns: int
    ) -> list[tuple[Verdict, int]]:
        """:meth:`accept` for many ``(envelope, clock offset)`` in one durable transaction."""
        results = []
        with self._lock:
            self._db.execute("BEGIN IMMEDIATE")
            try:
                for env, offset_ns in batch:
                    results.append(self._accept_one(env, offset_ns, received_ns))
                self._db.execute("COMMIT")
            except BaseException:
                self._db.execute("ROLLBACK")
                raise
        return results

    def _accept_one(self, env: RecordEnvelope, clock_offset_ns: int, received_ns: int) -> tuple[Verdict, int]:
        robot, source, epoch, seq = env.header.robot, env.source, env.epoch, env.header.seq
        row = self._db.execute(
            "SELECT upto_seq FROM progress WHERE robot=? AND source=? AND epoch=?", (robot, source, epoch)
        ).fetchone()
        upto = row[0] if row else 0
        # Records before first_pending_seq were acknowledged (by this inbox, or by one whose
        # database was lost) and are gone from the robot: starting there is the only way on.
        if seq <= upto:
            return Verdict.DUPLICATE, upto
        if seq != upto + 1 and seq != env.first_pending_seq:
            return Verdict.GAP, upto
        self._store(env, clock_offset_ns, received_ns)
        return Verdict.STORED, seq

    def _store(self, env: RecordEnvelope, clock_offset_ns: int, received_ns: int) -> None:
        h = env.header
        self._db.execute(
            "INSERT INTO records VALUES (?,?,?,?,?,?,?,?,?,?,?)",
            (
                h.robot, env.source, env.epoch, h.seq, env.stream, env.type_name,
                h.stamp_ns, corrected_stamp_ns(h.stamp_ns, clock_offset_ns), clock_offset_ns, received_ns,
                env.payload,
            ),
        )  # fmt: skip
        self._db.execute(
            "INSERT INTO progress VALUES (?,?,?,?) "
            "ON CONFLICT (robot, source, epoch) DO UPDATE SET upto_seq = excluded.upto_seq",
            (h.robot, env.source, env.epoch, h.seq),
        )

    def records(self, robot: str | None = None, source: str | None = None) -> list[StoredRecord]:
        """Stored records in arrival order (per source: sequence order)."""
        query = (
            "SELECT robot, source, epoch, seq, stream, type_name, stamp_ns, corrected_stamp_ns, "
            "clock_offset_ns, payload FROM records "
            "WHERE (? IS NULL OR robot = ?) AND (? IS NULL OR source = ?) ORDER BY rowid"
        )
        with self._lock:
            rows = self._db.execute(query, (robot, robot, source, source)).fetchall()
        return [StoredRecord(*row) for row in rows]

    def count(self) -> int:
        with self._lock:
            return int(self._db.execute("SELECT COUNT(*) FROM records").fetchone()[0])

    def last_received_ns(self) -> int | None:
        """When the latest record or fault was stored (base clock), or None for an empty inbox."""
        with self._lock:
            row = self._db.execute(
                "SELECT MAX(t) FROM (SELECT MAX(received_ns) AS t FROM records "
                "UNION ALL SELECT MAX(received_ns) FROM faults)"
            ).fetchone()
        return None if row[0] is None else int(row[0])

    def add_summary(
        self, robot: str, source: str, summary: Summary, payload: bytes, received_ns: int
    ) -> bool:
        """Keep a summary once; False if it was already there."""
        with self._lock:
            cur = self._db.execute(
                "INSERT OR IGNORE INTO summaries VALUES (?,?,?,?,?,?,?)",
                (robot, source, summary.seq, summary.stream, summary.stamp_s, received_ns, payload),
            )
        return cur.rowcount == 1

    def summaries(self, robot: str | None = None) -> list[tuple[str, str, int, str]]:
        """``(robot, source, seq, stream)`` of the stored summaries, in arrival order."""
        with self._lock:
            rows = self._db.execute(
                "SELECT robot, source, seq, stream FROM summaries "
                "WHERE ? IS NULL OR robot = ? ORDER BY rowid",
                (robot, robot),
            ).fetchall()
        return [tuple(row) for row in rows]

    def add_fault(self, alert: Alert, received_ns: int) -> None:
        h = alert.header
        row = (h.robot, alert.source, alert.code, alert.text, h.stamp_ns, received_ns)
        with self._lock:
            self._db.execute("INSERT INTO faults VALUES (?,?,?,?,?,?)", row)

    def faults(self) -> list[tuple[str, str, str]]:
        """``(robot, source, code)`` of the reported faults, in arrival order."""
        with self._lock:
            rows = self._db.execute("SELECT robot, source, code FROM faults ORDER BY rowid").fetchall()
        return [tuple(row) for row in rows]


def connect_readonly(path: str | Path) -> sqlite3.Connection:
    """For tools and tests that inspect an inbox another process is writing."""
    return sqlite3.connect(f"file:{path}?mode=ro", uri=True)
