"""What an outbox sender tells the operator: its counters in the service's health record, and its
compact summaries shown as preview alerts by the base, on the operator's page (real ``sextant run``
processes, real Zenoh sessions on loopback, the page's real websocket)."""

from __future__ import annotations

import threading
import time
from pathlib import Path

from google.protobuf.message import Message

from sextant.deploy import compact
from sextant.schemas import Alert, Battery, Detection, DetectionKind, MarkResult, ServiceHealth
from sextant.services.basestation.service import preview_text
from sextant.services.bus import streams as st
from sextant.services.bus.session import Bus, BusConfig
from sextant.services.ui import accounts as acc
from tests.conftest import Processes, free_port, read_line_with, wait_for
from tests.ui.client import LiveView, PageClient


class Latest:
    """The latest message on a key, and every one, from a subscriber thread."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.all: list[Message] = []

    def __call__(self, _key: str, msg: Message) -> None:
        with self.lock:
            self.all.append(msg)

    def last(self) -> Message | None:
        with self.lock:
            return self.all[-1] if self.all else None


def _counters(health: Latest) -> dict[str, float]:
    last = health.last()
    return dict(last.counters) if isinstance(last, ServiceHealth) else {}


def test_the_health_record_carries_the_outbox_senders_counters(
    procs: Processes, write_config, bus_port: int, tmp_path: Path
) -> None:
    config = write_config(f'[mission]\njobs_dir = "{tmp_path}"\n\n[basestation]\nprobe_period_s = 0.5\n')
    mission = procs.sextant("run", "mission", "--robot", "r1", "--config", str(config))
    read_line_with(mission, "mission running", 30)
    health = Latest()
    with Bus.open(BusConfig(port=bus_port), "r1", "test") as bus:
        bus.subscribe("sx/r1/health", health, ServiceHealth, st.STATUS)
        wait_for(health.last, 20, "the mission's health record")
        battery = Battery(voltage_v=11.1, charge_fraction=0.1)
        battery.header.stamp_ns = bus.now_ns()
        bus.publish("battery", battery)  # a low battery: an alert record, and no base to take it
        wait_for(lambda: _counters(health).get("outbox_degraded") == 1.0, 20, "the sender degraded")
        counters = _counters(health)
        assert counters["outbox_pending"] >= 1 and counters["outbox_summaries_sent"] >= 1, counters
        assert counters["outbox_degraded_periods"] == 1 and counters["outbox_full"] == 0, counters

        base = procs.sextant("run", "basestation", "--robot", "base", "--config", str(config))
        read_line_with(base, "basestation running", 30)
        wait_for(lambda: _counters(health).get("outbox_pending") == 0, 30, "the records acknowledged")
        wait_for(lambda: _counters(health).get("outbox_degraded") == 0.0, 10, "the sender back to ok")
        assert _counters(health)["outbox_degraded_periods"] == 1


def _detection() -> Detection:
    det = Detection(id="aa:bb:cc:dd:ee:ff", kind=DetectionKind.DETECTION_KIND_PHONE, confidence=0.8)
    det.position.x_m, det.position.y_m = 12.34, -5.6
    det.header.stamp_ns = 1_700_000_000 * 10**9
    return det


def test_the_base_shows_each_summary_once_as_a_preview_alert(
    procs: Processes, write_config, bus_port: int
) -> None:
    config = write_config("[basestation]\nprobe_period_s = 0.5\n")
    base = procs.sextant("run", "basestation", "--robot", "base", "--config", str(config))
    read_line_with(base, "basestation running", 30)
    alerts = Latest()
    mark = MarkResult(point_id="17", marked=True, mark_x_m=3.5, mark_y_m=4.25)
    summaries = [compact.encode("detection", 7, _detection()), compact.encode("mark", 8, mark)]
    with Bus.open(BusConfig(port=bus_port), "r1", "test") as bus:
        bus.subscribe(st.base_record_key("r1", "alert"), alerts, Alert, st.RECORD)
        time.sleep(1.0)
        for data in [*summaries, summaries[0]]:  # the radio may carry one twice: shown once
            bus.put_raw(compact.compact_key("r1", "detector"), data, "compact", compact.COMPACT)
            time.sleep(0.2)
        wait_for(lambda: len(alerts.all) >= 2, 20, "the previews at the base")
        time.sleep(1.0)
    codes = [(a.code, a.source, a.header.robot) for a in alerts.all]
    assert codes == [("preview.detection", "detector", "r1"), ("preview.mark", "detector", "r1")]
    assert "aa:bb:cc:dd:ee:ff at (12.3, -5.6) m" in alerts.all[0].text
    assert "point 17 marked at (3.500, 4.250) m" in alerts.all[1].text
    assert all("record" in a.text and "full record follows" in a.text for a in alerts.all)


def test_a_preview_of_an_unknown_severity_still_reads() -> None:
    alert = Alert(code="battery.low", severity=3)
    summary = compact.decode(compact.encode("alert", 4, alert))
    assert "alert battery.low (error)" in preview_text(summary)
    summary.fields["severity"] = 200
    assert "alert battery.low (?)" in preview_text(summary)


def test_the_operators_page_lists_the_previews(procs: Processes, write_config, bus_port: int, tmp_path):
    accounts = tmp_path / "private" / "operators"
    acc.write_accounts(accounts, {"alice": acc.Account("alice", "viewer", acc.hash_password("pw-12345678"))})
    port = free_port()
    config = write_config(
        f'[basestation]\nprobe_period_s = 0.5\n\n[ui]\nport = {port}\nmap = "{tmp_path}/none.dxf"\n'
        f'jobs_dir = "{tmp_path}"\nrobots = ["r1"]\naccounts = "{accounts}"\n'
    )
    base = procs.sextant("run", "basestation", "--robot", "base", "--config", str(config))
    read_line_with(base, "basestation running", 30)
    ui = procs.sextant("run", "ui", "--robot", "base", "--config", str(config))
    read_line_with(ui, "operator page at", 30)
    page = PageClient(port)
    assert page.login("alice", "pw-12345678")[0] == 200
    live = LiveView(page.websocket())
    sent: list[int] = []
    try:
        with Bus.open(BusConfig(port=bus_port), "r1", "test") as bus:

            def shown() -> list[dict]:
                messages = live.get("fleet", "messages") or []
                found = [m for m in messages if m.get("code") == "preview.detection"]
                if not found:  # the ui may still be subscribing; the base keeps each seq once: a new one
                    sent.append(len(sent) + 1)
                    data = compact.encode("detection", sent[-1], _detection())
                    bus.put_raw(compact.compact_key("r1", "detector"), data, "compact", compact.COMPACT)
                return found

            message = wait_for(shown, 30, "the preview on the operator's page", 0.5)[0]
    finally:
        live.close()
    assert message["robot"] == "r1" and message["severity"] == "info"
    assert "over the fallback radio: detection aa:bb:cc:dd:ee:ff at (12.3, -5.6) m" in message["text"]
