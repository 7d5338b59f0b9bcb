"""The demo's mission side: its job afresh on every run, the progress bar, where the results are."""

from __future__ import annotations

import logging
import time
from pathlib import Path

import pytest

from sextant.schemas import MarkResult, MissionState, MissionStatus
from sextant.services.bus.commands import DemoVenue, DemoWatcher, demo_results, prepare_venue, progress_bar
from sextant.services.bus.session import Bus, BusConfig
from sextant.world.mission import read_mission, with_result, write_mission


def test_each_demo_marks_its_job_afresh_with_the_configured_points(tmp_path: Path):
    venue = DemoVenue(kind="hall", seed=3, directory=tmp_path / "venue", job="demo", coord_points=4)
    prepare_venue(venue)
    job = read_mission(tmp_path / "venue" / "demo.xml")
    assert sum(p.is_coord for p in job) == 4
    report = tmp_path / "venue" / "demo.report.xml"
    write_mission(report, [with_result(p, True) if p.is_coord else p for p in job])  # a finished demo

    prepare_venue(DemoVenue(kind="hall", seed=3, directory=tmp_path / "venue", job="demo", coord_points=6))
    assert not report.exists()  # the mission would resume it and mark nothing
    previous = read_mission(tmp_path / "venue" / "demo.report.previous.xml")
    assert all(p.marked for p in previous if p.is_coord)
    assert sum(p.is_coord for p in read_mission(tmp_path / "venue" / "demo.xml")) == 6


def test_progress_bar_shows_marked_and_failed_points():
    assert progress_bar(5, 2, 20, width=20) == "[#####xx.............]  5/20 marked, 2 failed"
    assert progress_bar(20, 0, 20, width=10) == "[##########] 20/20 marked, 0 failed"
    assert progress_bar(0, 0, 0, width=4) == "[....]  0 marked, 0 failed"


def test_the_results_name_the_report_and_the_fresh_recording(tmp_path: Path):
    (tmp_path / "venue").mkdir()
    (tmp_path / "recordings").mkdir()
    old = tmp_path / "recordings" / "base-old.mcap"
    old.write_bytes(b"")
    since = time.time() + 1.0
    tables = {
        "service": {"data_dir": str(tmp_path)},
        "mission": {"jobs_dir": str(tmp_path / "venue"), "job": "demo"},
        "recorder": {"keyexprs": ["sx/**"]},
    }
    assert demo_results(tables, since) == [
        f"report: none written ({tmp_path / 'venue' / 'demo.report.xml'})",
        f"recording: none written in {tmp_path / 'recordings'}",
    ]
    (tmp_path / "venue" / "demo.report.xml").write_text("<mission/>")
    fresh = tmp_path / "recordings" / "base-new.mcap"
    fresh.write_bytes(b"")
    assert demo_results(tables, old.stat().st_mtime - 1.0)[0].startswith("report: ")
    lines = demo_results(tables, fresh.stat().st_mtime)
    assert lines == [f"report: {tmp_path / 'venue' / 'demo.report.xml'}", f"recording: {fresh}"]


def _status(message: str, done: int, state: int = MissionState.MISSION_STATE_RUNNING) -> MissionStatus:
    msg = MissionStatus(mission_id="demo", state=state, points_total=20, points_done=done, message=message)
    msg.header.robot = "r1"
    return msg


def test_the_first_progress_line_is_this_runs_not_the_last_runs_tail(
    bus_port: int, caplog: pytest.LogCaptureFixture
):
    """The robot's outbox delivers what the base had not acknowledged when the last demo stopped
    (its "stopped", 19 of 20 marked, an idle state): that is not this run's progress."""
    caplog.set_level(logging.INFO, logger="sextant.demo")
    with Bus.open(BusConfig(port=bus_port), "base", "demo") as bus:
        watcher = DemoWatcher(bus, None)
        stale_mark = MarkResult(point_id="20", marked=True)
        stale_mark.header.robot = "r1"
        watcher._on_record("sx/base/records/mark", stale_mark)
        watcher._on_record("sx/base/records/mission", _status("stopped", 19, MissionState.MISSION_STATE_DONE))
        assert watcher.progress == {} and not watcher.done.is_set()
        watcher._on_record("sx/base/records/mission", _status("loaded", 0))
        watcher._on_record("sx/base/records/mission", _status("started", 0))
        fresh = MarkResult(point_id="1", marked=True)
        fresh.header.robot = "r1"
        watcher._on_record("sx/base/records/mark", fresh)
    assert watcher.progress["r1"] == (1, 0, 20)
    lines = [r.getMessage() for r in caplog.records if "marked" in r.getMessage()]
    assert lines[0].startswith("[....................]  0/20 marked, 0 failed mission demo: loaded")
    assert not any("19/20" in line for line in lines)
