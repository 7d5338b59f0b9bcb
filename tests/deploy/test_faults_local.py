"""The fault handling that needs no namespaces: a size-limited outbox, the base's checks on envelopes,
its link watch and restart alert, and the fallback bridge's configuration errors (real SQLite files,
real TOML files, a real base station process)."""

from __future__ import annotations

import time
from pathlib import Path

import pytest

from sextant.deploy import mote
from sextant.schemas import Alert, Detection, RecordEnvelope
from sextant.services.basestation.inbox import Inbox
from sextant.services.basestation.service import MAX_RECORD_BYTES, LinkWatch, envelope_problem
from sextant.services.bus.config import ConfigError
from sextant.services.bus.outbox import Outbox, OutboxFull
from tests.conftest import read_line_with, wait_for


def _alert(n: int) -> Alert:
    alert = Alert(code="test", text=f"{n} " + "x" * 200)
    alert.header.stamp_ns = n
    return alert


def test_a_full_outbox_refuses_naming_its_file_and_keeps_what_it_stored(tmp_path: Path) -> None:
    path = tmp_path / "r1-detector.outbox.db"
    box = Outbox(path, "r1", "detector", max_pages=8)
    reports: list[str] = []
    box.on_full.append(reports.append)
    stored = 0
    with pytest.raises(OutboxFull, match=str(path)):
        for n in range(1, 10_000):
            box.append("alert", _alert(n))
            stored += 1
    assert 10 < stored < 10_000 and box.count() == stored and box.refused == 1
    assert reports and "alert record not stored" in reports[0]
    box.close()
    reopened = Outbox(path, "r1", "detector", max_pages=8)
    kept = reopened.pending(0, 100_000)
    assert [env.header.seq for env in kept] == list(range(1, stored + 1))
    reopened.acknowledge(reopened.epoch, stored // 2)  # the base acknowledged: room again
    reopened.append("alert", _alert(stored + 1))
    reopened.close()


def _envelope(**fields: object) -> RecordEnvelope:
    det = Detection(id="aa:bb:cc:dd:ee:ff")
    env = RecordEnvelope(source="detector", epoch="e1", stream="detection", type_name="sextant.v1.Detection")
    env.payload = det.SerializeToString()
    env.header.robot, env.header.seq = "r1", 1
    for name, value in fields.items():
        if name in ("robot", "seq"):
            setattr(env.header, name, value)
        else:
            setattr(env, name, value)
    return env


KEY = "sx/r1/rec/detector"


def test_a_good_envelope_passes() -> None:
    assert envelope_problem(KEY, _envelope()) is None


@pytest.mark.parametrize(
    ("fields", "reason"),
    [
        ({"robot": "r2"}, "names r2/detector, the key r1/detector"),
        ({"source": "mission"}, "names r1/mission"),
        ({"stream": "scan"}, "'scan' is not a record stream"),
        ({"stream": "nonsense"}, "'nonsense' is not a record stream"),
        ({"type_name": "sextant.v1.Alert"}, "is a sextant.v1.Detection, not 'sextant.v1.Alert'"),
        ({"payload": bytes(MAX_RECORD_BYTES + 1)}, "over"),
        ({"epoch": ""}, "no epoch"),
        ({"seq": 0}, "no epoch or sequence number"),
        ({"payload": b"\xff\xfe\x00garbage"}, "payload is not a detection record"),
    ],
)
def test_envelopes_that_lie_are_refused_naming_the_problem(fields: dict, reason: str) -> None:
    problem = envelope_problem(KEY, _envelope(**fields))
    assert problem is not None and reason in problem


def test_the_bridge_config_names_what_is_missing(tmp_path: Path) -> None:
    path = tmp_path / "robot.toml"
    path.write_text('[bus]\nmode = "client"\nconnect = ["tcp/127.0.0.1:7447"]\n')
    with pytest.raises(ConfigError, match=r"robot.toml: no \[mote\] table"):
        mote.load(path)
    path.write_text(path.read_text() + '[mote]\nconnect = ["tls/10.0.0.1:7447"]\n')
    with pytest.raises(ConfigError, match=r"\[mote\]: interfaces: name the fallback radio"):
        mote.load(path)
    path.write_text(path.read_text() + 'interfaces = ["mote0"]\nlease_ms = 3000\n')
    with pytest.raises(ConfigError, match="lease_ms: 3000 ms"):
        mote.load(path)


def test_the_bridge_session_keeps_big_messages_off_the_radio(tmp_path: Path) -> None:
    path = tmp_path / "robot.toml"
    path.write_text(
        '[bus]\nmode = "client"\nconnect = ["tcp/127.0.0.1:7447"]\n'
        '[router.zenoh]\n"transport/link/tls/root_ca_certificate" = "/pki/ca.pem"\n'
        '"transport/link/tx/lease" = 3000\n'
        '[mote]\nconnect = ["tls/10.0.0.1:7447"]\ninterfaces = ["mote0"]\n'
    )
    local, remote = mote.load(path)
    assert local.connect == ["tcp/127.0.0.1:7447"] and remote.connect == ["tls/10.0.0.1:7447"]
    settings = remote.zenoh
    assert settings["transport/link/tls/root_ca_certificate"] == "/pki/ca.pem"
    assert settings["transport/link/tx/lease"] == 60_000, "the robot's 3 s lease would flood the radio"
    assert settings["low_pass_filter"][0]["interfaces"] == ["mote0"]
    remote.to_zenoh()  # Zenoh itself accepts the settings


def test_the_link_watch_alerts_once_per_degraded_period() -> None:
    watch = LinkWatch(alert_s=1.0, window=8)
    changes = [watch.add("r3", 0.05) for _ in range(8)]
    assert changes == [None] * 8 and watch.degraded == set()
    late = [watch.add("r3", 2.5) for _ in range(8)]  # TCP retransmissions over a lossy, slow link
    assert late.count("degraded") == 1 and "r3" in watch.degraded
    assert watch.median_s("r3") == 2.5
    assert watch.add("r1", 3.0) is None, "one robot's link says nothing of another's"
    back = [watch.add("r3", 0.1) for _ in range(8)]
    assert back.count("recovered") == 1 and watch.degraded == set()


def test_a_restarted_base_station_says_so(procs, write_config, tmp_path: Path) -> None:
    inbox = Inbox(tmp_path / "base-inbox.db")
    env = _envelope()
    env.payload = Detection(id="aa:bb:cc:dd:ee:ff").SerializeToString()
    assert inbox.accept(env, 0, time.time_ns() - 42 * 10**9)[0].value == "stored"
    inbox.close()
    config = write_config()
    base = procs.sextant("run", "basestation", "--robot", "base", "--config", str(config))
    read_line_with(base, "basestation running", 30)
    inbox = Inbox(tmp_path / "base-inbox.db")
    try:
        faults = wait_for(inbox.faults, 10, "the base station's restart alert")
    finally:
        inbox.close()
    assert faults == [("base", "basestation", "base.restarted")]
    fresh = tmp_path / "fresh"
    config = write_config(data_dir=fresh, name="fresh.toml")
    base = procs.sextant("run", "basestation", "--robot", "base", "--config", str(config))
    read_line_with(base, "basestation running", 30)
    time.sleep(1.0)
    inbox = Inbox(fresh / "base-inbox.db")
    try:
        assert inbox.faults() == [], "a first start is no restart"
    finally:
        inbox.close()
