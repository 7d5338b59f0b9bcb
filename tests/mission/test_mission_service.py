"""The mission service as a process: its alerts go once per condition through the outbox to the base
station and out as SMS through the GSM driver; a report on disk resumes the job.

Real processes (``sextant run mission|basestation|sms``) on a private Zenoh port, a GSM modem
emulator on a pseudo-terminal.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path

from sextant.schemas import Alert, Battery, MissionCommand, MissionState, MissionStatus
from sextant.services.bus import streams as st
from sextant.services.bus.session import Bus, BusConfig
from sextant.world.mission import MissionPoint, read_mission, write_mission
from tests.conftest import wait_for
from tests.drivers.emulators.gsm_modem import GsmModem
from tests.drivers.harness import Output

NUMBER = "+4915550009"


class BaseRecords:
    """What the base station republishes of robot r1's records, by stream."""

    def __init__(self, bus: Bus) -> None:
        self._lock = threading.Lock()
        self.alerts: dict[tuple[str, int], Alert] = {}
        self.statuses: list[MissionStatus] = []
        bus.subscribe(st.base_record_key("r1", "alert"), self._on_alert, Alert, st.RECORD)
        bus.subscribe(st.base_record_key("r1", "mission"), self._on_status, MissionStatus, st.RECORD)

    def _on_alert(self, _key: str, alert: Alert) -> None:
        with self._lock:
            self.alerts[alert.code, alert.header.stamp_ns] = alert  # one per raised alert

    def _on_status(self, _key: str, status: MissionStatus) -> None:
        with self._lock:
            self.statuses.append(status)

    def codes(self, code: str) -> list[Alert]:
        with self._lock:
            return [a for (c, _), a in self.alerts.items() if c == code]


def _battery(bus: Bus, fraction: float) -> None:
    msg = Battery(voltage_v=11.0 + fraction, charge_fraction=fraction)
    msg.header.stamp_ns, msg.header.robot = bus.now_ns(), "r1"
    bus.publish("battery", msg, robot="r1")


def _job(directory: Path) -> None:
    points = [
        MissionPoint(1, "F", False, True, "", "", 10000.0, 10000.0, "VOID"),
        MissionPoint(2, "F", False, True, "A:1", "A:1", 11000.0, 10000.0),
        MissionPoint(3, "F", False, True, "A:2", "A:1", 15000.0, 10000.0),
    ]
    write_mission(directory / "hall.xml", points)
    done = [MissionPoint(**{**p.__dict__, "marked": p.is_coord}) for p in points]
    write_mission(directory / "hall.report.xml", done)  # an earlier run marked everything


def test_alerts_reach_the_base_and_the_phone_once_per_condition(procs, write_config, bus_port, tmp_path):
    _job(tmp_path)
    modem = GsmModem(tmp_path / "ttyGSM", pin=None)
    config = write_config(
        f'[mission]\njobs_dir = "{tmp_path}"\n\n'
        f'[sms]\nnumbers = ["{NUMBER}"]\nmin_severity = "info"\nrepeat_after_s = 0.1\n'
        f'[sms.serial]\nport = "{modem.path}"\n'
    )
    try:
        base = Output(procs.sextant("run", "basestation", "--robot", "base", "--config", str(config)))
        mission = Output(procs.sextant("run", "mission", "--robot", "r1", "--config", str(config)))
        sms = Output(procs.sextant("-v", "run", "sms", "--robot", "base", "--config", str(config)))
        sms.wait_line("ready for text messages")
        with Bus.open(BusConfig(port=bus_port), "test", "operator") as bus:
            records = BaseRecords(bus)
            wait_for(lambda: "mission" in mission.text(), 20, "the mission service up")
            for _ in range(8):  # a low battery reported again and again: one alert
                _battery(bus, 0.12)
                time.sleep(0.15)
            wait_for(lambda: records.codes("battery.low"), 20, f"battery.low at the base\n{base.text()}")
            time.sleep(1.0)
            assert len(records.codes("battery.low")) == 1
            _battery(bus, 0.9)  # batteries changed: the condition clears ...
            time.sleep(0.3)
            _battery(bus, 0.1)  # ... and a new occurrence is a new alert
            wait_for(lambda: len(records.codes("battery.low")) == 2, 20, "the second battery.low")

            # The job's report says everything is marked: starting it resumes there and is done.
            cmd = MissionCommand(state=MissionState.MISSION_STATE_RUNNING, job="hall")
            cmd.header.stamp_ns = bus.now_ns()
            bus.publish("mission_cmd", cmd, robot="r1")
            wait_for(lambda: records.codes("mission.done"), 20, f"mission.done\n{mission.text()}")
            done = records.codes("mission.done")[0]
            assert "2 marked, 0 failed" in done.text
            assert any(s.state == MissionState.MISSION_STATE_DONE for s in records.statuses)

            texts = lambda: [t for _, t in modem.messages]  # noqa: E731
            wait_for(lambda: len(texts()) >= 3, 20, f"three text messages\n{sms.text()[-2000:]}")
            time.sleep(0.5)
        assert sorted(texts()) == sorted(
            [f"r1 WARNING: {a.text} (battery.low)" for a in records.codes("battery.low")]
            + [f"r1 INFO: {done.text} (mission.done)"]
        )
        assert all(number == NUMBER for number, _ in modem.messages)
        report = read_mission(tmp_path / "hall.report.xml")
        assert [p.marked for p in report if p.is_coord] == [True, True]
    finally:
        modem.close()


def test_with_plan_order_a_loaded_job_is_marked_in_the_planned_block_order(
    procs, write_config, bus_port, tmp_path
):
    # Blocks A (x 10-14 m), C (x 40-44 m), B (x 20-24 m) in that order: planned, B comes before C.
    points = [
        MissionPoint(i + 1, "F", False, True, f"{block}:{n}", f"{block}:{n}", x * 1000.0, 10000.0)
        for i, (block, n, x) in enumerate(
            [("A", 1, 10), ("A", 2, 14), ("C", 1, 40), ("C", 2, 44), ("B", 1, 20), ("B", 2, 24)]
        )
    ]
    write_mission(tmp_path / "fair.xml", points)
    config = write_config(f'[mission]\njobs_dir = "{tmp_path}"\nplan_order = true\n')
    mission = Output(procs.sextant("-v", "run", "mission", "--robot", "r1", "--config", str(config)))
    report = tmp_path / "fair.report.xml"
    with Bus.open(BusConfig(port=bus_port), "test", "operator") as bus:
        wait_for(lambda: "mission" in mission.text(), 20, "the mission service up")

        def deselect() -> bool:  # loads the job and rewrites its report (nothing lies in the box)
            cmd = MissionCommand(state=MissionState.MISSION_STATE_UNKNOWN, job="fair")
            cmd.deselect_boxes_m.extend([0.0, 0.0, 1.0, 1.0])
            cmd.header.stamp_ns = bus.now_ns()
            bus.publish("mission_cmd", cmd, robot="r1")
            time.sleep(0.5)
            return report.exists()

        wait_for(deselect, 20, f"the report written\n{mission.text()}")
    assert [p.text1 for p in read_mission(report)] == ["A:1", "A:2", "B:1", "B:2", "C:1", "C:2"]
    assert "planned order, 62 m -> 34 m" in mission.text()
