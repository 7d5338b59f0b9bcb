"""The outbox sender turns to compact summaries by itself when acknowledgements stop, and back to full
records only when they resume (real Zenoh sessions on loopback; a real base station process)."""

from __future__ import annotations

import threading
import time
from pathlib import Path

from sextant.deploy import compact
from sextant.schemas import Alert
from sextant.services.bus.clock import answer_probe
from sextant.services.bus.outbox import Outbox, OutboxSender
from sextant.services.bus.session import Bus, BusConfig, Received
from sextant.services.bus.streams import clock_key
from tests.conftest import Processes, read_line_with, wait_for


def test_summaries_while_nobody_acknowledges_then_full_records(
    procs: Processes, write_config, bus_port: int, tmp_path: Path
) -> None:
    seen: list[int] = []
    lock = threading.Lock()

    def on_summary(rx: Received) -> None:
        with lock:
            seen.append(compact.decode(rx.payload).seq)

    with Bus.open(BusConfig(port=bus_port), "test", "observer") as observer:
        observer.subscribe_raw("sx/r1/compact/detector", on_summary, compact.COMPACT)
        with Bus.open(BusConfig(port=bus_port), "r1", "detector") as bus:
            # The base accepts records only from a service whose clock it can probe.
            bus.session.declare_queryable(clock_key("r1", "detector"), lambda q: answer_probe(q, bus.now_ns))
            box = Outbox(tmp_path / "r1.db", "r1", "detector")
            sender = OutboxSender(bus, box, retransmit_s=0.5, degraded_after_s=1.0, compact_rate_hz=20)
            sender.start()
            for n in range(1, 6):
                alert = Alert(code="test", text=str(n))
                alert.header.stamp_ns = n
                box.append("alert", alert)
                sender.notify()
            wait_for(lambda: sender.state == "degraded", 10, "the sender to notice no acknowledgement")
            wait_for(lambda: len(seen) >= 5, 10, "a summary of each pending record")
            assert sorted(seen) == [1, 2, 3, 4, 5], f"each record summarized once: {seen}"

            config = write_config("[basestation]\nprobe_period_s = 0.5\n")
            base = procs.sextant("run", "basestation", "--robot", "base", "--config", str(config))
            read_line_with(base, "basestation running", 20)
            wait_for(lambda: box.count() == 0, 30, "the full records acknowledged")
            wait_for(lambda: sender.state == "ok", 10, "the sender back to full records only")
            with lock:
                before = len(seen)
            time.sleep(1.5)  # idle longer than degraded_after_s: a new record is no sign of a bad link
            alert = Alert(code="test", text="6")
            box.append("alert", alert)
            sender.notify()
            wait_for(lambda: box.count() == 0, 10, "a record sent while the link is good")
            assert len(seen) == before, "a summary was sent while acknowledgements flowed"
            assert sender.counters["summaries_sent"] == 5 and sender.counters["degraded_periods"] == 1
            sender.stop()
            box.close()
