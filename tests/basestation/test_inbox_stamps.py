"""The base's inbox corrects each record's stamp by its service's clock offset; a record made before
its service had any time (stamp 0) keeps the stamp 0 (unknown) instead of a made-up one."""

from __future__ import annotations

from pathlib import Path

from sextant.schemas import Alert, Header, RecordEnvelope
from sextant.services.basestation.inbox import Inbox, Verdict

OFFSET_NS = 941  # the robot's clock runs this far ahead of the base's


def envelope(seq: int, stamp_ns: int) -> RecordEnvelope:
    alert = Alert(header=Header(stamp_ns=stamp_ns, robot="r1"), code="x", text="x")
    return RecordEnvelope(
        header=Header(stamp_ns=stamp_ns, robot="r1", seq=seq),
        source="mission", epoch="e1", stream="alert", type_name="sextant.v1.Alert",
        payload=alert.SerializeToString(),
    )  # fmt: skip


def test_stamps_are_corrected_and_an_unstamped_record_stays_unstamped(tmp_path: Path) -> None:
    inbox = Inbox(tmp_path / "inbox.db")
    try:
        stamps = [0, 1_797_170_740_532_579_057]
        for seq, stamp_ns in enumerate(stamps, start=1):
            assert inbox.accept(envelope(seq, stamp_ns), OFFSET_NS, received_ns=1)[0] is Verdict.STORED
        stored = inbox.records("r1", "mission")
    finally:
        inbox.close()
    assert [r.stamp_ns for r in stored] == stamps
    assert [r.corrected_stamp_ns for r in stored] == [0, stamps[1] - OFFSET_NS]
