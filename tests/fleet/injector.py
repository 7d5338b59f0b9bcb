"""Bad traffic for the fault tests, from a session inside a robot's namespace (through its router and
the base's access control), or a look at the base's health from inside the base's namespace.

``injector.py inject ENDPOINT ROBOT``: malformed, oversized and wrongly typed messages on every stream
of ROBOT and on its record, summary and fault keys; envelopes that lie (another robot, a stream that is
no record, a wrong type); commands the base alone may give. Prints ``injected N``.
``injector.py health ENDPOINT``: prints the base station's health counters as JSON, once, then exits.
"""

from __future__ import annotations

import json
import sys
import time

import zenoh

from sextant import schemas
from sextant.deploy import compact
from sextant.schemas import Ack, Alert, Detection, RecordEnvelope, ServiceHealth
from sextant.services.bus import streams as st
from sextant.services.bus.outbox import fault_key
from sextant.services.bus.session import encoding_for

GARBAGE = b"\xff\xfe\x00garbage\x07"
OVERSIZED = bytes(2 << 20)


def _session(endpoint: str) -> zenoh.Session:
    conf = zenoh.Config()
    for key, value in {"mode": "client", "connect/endpoints": [endpoint]}.items():
        conf.insert_json5(key, json.dumps(value))
    return zenoh.open(conf)


def _envelope(robot: str, stream: str, type_name: str, payload: bytes, seq: int = 1) -> bytes:
    env = RecordEnvelope(
        source="detector", epoch="forged", stream=stream, type_name=type_name, payload=payload
    )
    env.header.robot, env.header.seq = robot, seq
    return env.SerializeToString()


def bad_messages(robot: str) -> list[tuple[str, str, bytes]]:
    """``(key, type name, payload)`` of everything the injector sends."""
    out: list[tuple[str, str, bytes]] = []
    for name, stream in st.STREAMS.items():
        key, own = st.robot_key(robot, name), schemas.type_name(stream.type)
        out += [
            (key, own, GARBAGE),
            (key, own, OVERSIZED),
            (key, "sextant.v1.Ack", Ack(upto_seq=5).SerializeToString()),
        ]
    rec = st.record_key(robot, "detector")
    det = Detection(id="forged").SerializeToString()
    out += [
        (rec, "sextant.v1.RecordEnvelope", GARBAGE),
        (rec, "sextant.v1.RecordEnvelope", OVERSIZED),
        (rec, "sextant.v1.Detection", det),  # not an envelope at all
        (rec, "sextant.v1.RecordEnvelope", _envelope("r2", "detection", "sextant.v1.Detection", det)),
        (rec, "sextant.v1.RecordEnvelope", _envelope(robot, "scan", "sextant.v1.LaserScan", b"")),
        (rec, "sextant.v1.RecordEnvelope", _envelope(robot, "detection", "sextant.v1.Alert", det)),
        (rec, "sextant.v1.RecordEnvelope", _envelope(robot, "detection", "sextant.v1.Detection", GARBAGE)),
        (rec, "sextant.v1.RecordEnvelope", _envelope(robot, "detection", "sextant.v1.Detection", OVERSIZED)),
    ]
    summary = compact.encode("detection", 1, Detection(id="forged"))
    spoof = Alert(code="outbox.full", text="forged")
    spoof.header.robot = "r2"
    out += [
        (compact.compact_key(robot, "detector"), "compact", GARBAGE),
        (compact.compact_key(robot, "detector"), "compact", summary[:7]),
        (compact.compact_key(robot, "detector"), "compact", OVERSIZED),
        (fault_key(robot, "detector"), "sextant.v1.Alert", GARBAGE),
        (fault_key(robot, "detector"), "sextant.v1.Alert", spoof.SerializeToString()),
    ]
    return out


def inject(endpoint: str, robot: str) -> None:
    with _session(endpoint) as session:
        sent = 0
        for key, type_name, payload in bad_messages(robot):
            session.put(key, payload, encoding=encoding_for(type_name))
            sent += 1
            time.sleep(0.01)
        time.sleep(1.0)
        print(f"injected {sent}", flush=True)
        time.sleep(3600)


def health(endpoint: str) -> None:
    with _session(endpoint) as session:
        sub = session.declare_subscriber(f"{st.PREFIX}/{st.BASE}/health")
        for sample in sub:
            msg = ServiceHealth()
            msg.ParseFromString(sample.payload.to_bytes())
            if msg.service == "basestation":
                print(json.dumps(dict(msg.counters)), flush=True)
                return


if __name__ == "__main__":
    if sys.argv[1] == "inject":
        inject(sys.argv[2], sys.argv[3])
    else:
        health(sys.argv[2])
