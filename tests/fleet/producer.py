"""A robot-side record producer for the fault tests: like ``tests/helpers/record_sender.py`` (Alert
records whose text is their outbox sequence number, at a rate, resuming from its outbox after a kill),
but it survives a full outbox: ``--max-pages`` caps the outbox file, and an append refused for lack of
space prints ``full <attempt>`` and the producer goes on. Prints ``appended K`` per stored record and
``all acknowledged`` once ``--count`` records are stored and the base has acknowledged every one.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from sextant.schemas import Alert, Severity
from sextant.services.bus import clock
from sextant.services.bus import streams as st
from sextant.services.bus.outbox import Outbox, OutboxFull, OutboxSender
from sextant.services.bus.session import Bus, BusConfig


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("--port", type=int, default=7447)
    parser.add_argument("--db", type=Path, required=True)
    parser.add_argument("--robot", default="r1")
    parser.add_argument("--source", default="detector")
    parser.add_argument("--count", type=int, required=True, help="records to store, across restarts")
    parser.add_argument("--rate", type=float, default=10.0, help="append attempts per second")
    parser.add_argument("--max-pages", type=int, default=0, help="outbox size limit in pages (0: none)")
    parser.add_argument("--clock-offset-ns", type=int, default=0, help="this service's clock error")
    args = parser.parse_args()

    config = BusConfig(port=args.port, clock_offset_ns=args.clock_offset_ns)
    with Bus.open(config, args.robot, args.source) as bus:
        bus.session.declare_queryable(
            st.clock_key(args.robot, args.source), lambda q: clock.answer_probe(q, bus.now_ns)
        )
        outbox = Outbox(args.db, args.robot, args.source, max_pages=args.max_pages)
        sender = OutboxSender(bus, outbox, retransmit_s=0.5).start()
        attempt = 0
        while outbox.last_seq() < args.count:
            attempt += 1
            alert = Alert(severity=Severity.SEVERITY_INFO, code="test", source=args.source)
            alert.header.stamp_ns = bus.now_ns()
            alert.text = str(outbox.last_seq() + 1)
            try:
                seq = outbox.append("alert", alert)
            except OutboxFull:
                print(f"full {attempt}", flush=True)
            else:  # (text and seq differ only if the outbox stored an alert of its own meanwhile)
                sender.notify()
                print(f"appended {seq}", flush=True)
            time.sleep(1.0 / args.rate)
        while outbox.count():
            time.sleep(0.05)
        print("all acknowledged", flush=True)
        time.sleep(3600)  # stay on the bus (killed by the test)
    return 0


if __name__ == "__main__":
    sys.exit(main())
