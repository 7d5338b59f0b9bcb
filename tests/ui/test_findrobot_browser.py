""" "Find robot" on the operator's page in a real headless Chromium (driven over chromedriver's W3C
WebDriver API) against the ui service in its own process on a real Zenoh bus: the search requests on
the bus, the estimator's answer as numbered arrows and a list, the ambiguous message, and a click on
an arrow or a list row sending a normal initial pose at that hypothesis; a viewer cannot search."""

from __future__ import annotations

import threading
import time
from pathlib import Path

import pytest

from sextant.schemas import InitialPose, PoseEstimate, PoseStatus
from sextant.schemas.estimation_pb2 import GlobalInitResult
from sextant.services.bus.session import Bus, BusConfig
from sextant.services.ui import accounts as acc
from sextant.world.mission import MissionPoint, write_mission
from tests.conftest import free_port, read_line_with, wait_for
from tests.mission.test_ui_browser import CHROMEDRIVER, CHROMIUM, WebDriver, _click_map, _pixel

pytestmark = pytest.mark.skipif(
    not (CHROMEDRIVER and CHROMIUM), reason="chromium + chromium-driver not installed"
)
PASSWORD = "aisle-7-at-dawn"
HYPOTHESES = [(4.0, 3.0, 0.0, 0.93), (14.0, 3.0, 0.0, 0.92), (9.0, 6.0, 3.1, 0.7)]


def _answer(chosen: int) -> GlobalInitResult:
    result = GlobalInitResult(chosen=chosen, ambiguous=chosen < 0, reason="aisles alike" * (chosen < 0))
    for x, y, yaw, score in HYPOTHESES:
        result.hypotheses.add(x_m=x, y_m=y, yaw_rad=yaw, score=score)
    result.header.stamp_ns = time.time_ns()
    return result


def _poses(bus: Bus, stop: threading.Event) -> None:
    while not stop.is_set():
        pose = PoseEstimate(x_m=1.0, y_m=1.0, status=PoseStatus.POSE_STATUS_LOST)
        pose.header.stamp_ns = time.time_ns()
        bus.publish("pose", pose, robot="r1")
        stop.wait(0.2)


def _log_in(browser: WebDriver, user: str) -> None:
    browser.script("document.getElementById('user').value = ''")
    browser.type("#user", user)
    browser.type("#password", PASSWORD)
    browser.click("#login-button")
    wait_for(lambda: browser.text("#who").startswith(user), 15, f"{user}'s page")


def test_find_robot_shows_the_hypotheses_and_a_click_on_one_sets_the_pose(
    procs, write_config, bus_port, tmp_path: Path, browser: WebDriver
):
    corners = [(0.0, 0.0), (20.0, 0.0), (20.0, 8.0), (0.0, 8.0)]  # the page fits its view to the job
    write_mission(tmp_path / "mission.xml", [
        MissionPoint(i + 1, "F", False, True, f"A:{i}", f"A:{i}", 1000 * x, 1000 * y)
        for i, (x, y) in enumerate(corners)
    ])  # fmt: skip
    accounts = tmp_path / "private" / "operators"
    acc.write_accounts(accounts, {
        "alice": acc.Account("alice", "operator", acc.hash_password(PASSWORD)),
        "bob": acc.Account("bob", "viewer", acc.hash_password(PASSWORD)),
    })  # fmt: skip
    http_port = free_port()
    config = write_config(
        f'[ui]\nport = {http_port}\nmap = "{tmp_path}/none.dxf"\njobs_dir = "{tmp_path}"\n'
        f'robots = ["r1"]\naccounts = "{accounts}"\n'
    )
    ui = procs.sextant("run", "ui", "--robot", "base", "--config", str(config))
    read_line_with(ui, "operator page at", 30)
    with Bus.open(BusConfig(port=bus_port), "r1", "robot") as bus:
        asked: list[InitialPose] = []
        bus.subscribe("sx/r1/initial_pose", lambda _k, m: asked.append(m), InitialPose)
        stop = threading.Event()
        threading.Thread(target=_poses, args=(bus, stop), daemon=True).start()
        try:
            browser.get(f"http://127.0.0.1:{http_port}/")
            _log_in(browser, "alice")
            wait_for(lambda: "r1: LOST" in browser.text("#robots"), 20, "r1 on the page")
            browser.click("#findrobot")
            wait_for(lambda: asked, 10, "the whole-map search on the bus")
            browser.click("#findarea")
            _click_map(browser, 9.0, 5.0)
            _click_map(browser, 2.0, 1.0)  # corners in any order: the box is sorted
            wait_for(lambda: len(asked) == 2, 10, "the search in an area on the bus")

            ambiguous = _answer(-1)

            def shown() -> bool:
                bus.publish("global_init", ambiguous, robot="r1")
                return "ambiguous: click the robot's pose" in browser.text("#globalinit")

            wait_for(shown, 15, "the ambiguous answer on the page", period_s=0.3)
            rows = browser.script("return document.querySelectorAll('#globalinit .hyp').length")
            assert rows == 3 and "2: (14.00, 3.00) m" in browser.text("#globalinit")
            ink = _pixel(browser, 14.0, 3.0)  # the second arrow, where the canvas is otherwise blank
            assert ink[3] > 100, ink
            assert _pixel(browser, 14.0, 5.0)[3] == 0  # and blank beside it
            _click_map(browser, 14.0, 3.0)  # the operator picks the second arrow
            wait_for(lambda: len(asked) == 3, 10, "the picked pose on the bus")
            wait_for(lambda: browser.text("#globalinit") == "", 10, "the arrows gone once the pose is set")

            found = _answer(0)

            def listed() -> bool:
                bus.publish("global_init", found, robot="r1")
                return "found: started from 1" in browser.text("#globalinit")

            wait_for(listed, 15, "the clear answer on the page", period_s=0.3)
            assert "ambiguous" not in browser.text("#globalinit")
            browser.script("document.querySelector('#globalinit .hyp[data-i=\"2\"]').click()")
            wait_for(lambda: len(asked) == 4, 10, "the third hypothesis accepted from the list")
            assert "page error" not in browser.text("#hint")
            browser.click("#logout")
            wait_for(lambda: browser.text("#login-error") == "logged out", 10, "the login form again")
            _log_in(browser, "bob")
            assert browser.script("return document.getElementById('findrobot').disabled") is True
            assert browser.script("return document.getElementById('findarea').disabled") is True
        finally:
            stop.set()
    whole, area, picked, from_list = asked
    assert whole.global_search and list(whole.region_m) == []
    assert area.global_search and list(area.region_m) == pytest.approx([2.0, 1.0, 9.0, 5.0], abs=0.05)
    assert not picked.global_search and (picked.x_m, picked.y_m, picked.yaw_rad) == HYPOTHESES[1][:3]
    assert (from_list.x_m, from_list.y_m, from_list.yaw_rad) == HYPOTHESES[2][:3]
