"""The operator's page in a real headless Chromium, driven over chromedriver's W3C WebDriver API, against
the ui service in its own process on a real Zenoh bus: log in, see two robots live, set r1's pose by
clicking the map, start the job, watch its points turn, see a detection and its heat map; a request
without a login commands nothing, and a viewer's page has no commands."""

from __future__ import annotations

import json
import math
import shutil
import threading
import time
import urllib.error
import urllib.request
from pathlib import Path

import pytest

from sextant.schemas import (
    Detection,
    DetectionKind,
    InitialPose,
    MarkResult,
    MissionCommand,
    MissionState,
    MissionStatus,
    PoseEstimate,
    PoseStatus,
)
from sextant.schemas.estimation_pb2 import ObjectHeatMap
from sextant.services.bus import streams as st
from sextant.services.bus.session import Bus, BusConfig
from sextant.services.ui import accounts as acc
from sextant.world.mission import MissionPoint, write_mission
from tests.conftest import free_port, read_line_with, wait_for

CHROMEDRIVER = shutil.which("chromedriver")
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
pytestmark = pytest.mark.skipif(
    not (CHROMEDRIVER and CHROMIUM), reason="chromium + chromium-driver not installed"
)
USER, VIEWER, PASSWORD = "alice", "bob", "hall-c-2003-night"
ELEMENT = "element-6066-11e4-a52e-4f735466cecf"


class WebDriver:
    """The few W3C WebDriver calls the test needs, over urllib."""

    def __init__(self, port: int, user_data: Path) -> None:
        self.base = f"http://127.0.0.1:{port}"
        args = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                "--disable-background-networking", "--disable-component-update", "--disable-sync",
                f"--user-data-dir={user_data}", "--window-size=1200,800"]  # fmt: skip
        caps = {"capabilities": {"alwaysMatch": {"goog:chromeOptions": {"binary": CHROMIUM, "args": args}}}}
        self.session = self._call("POST", "/session", caps)["sessionId"]

    def _call(self, method: str, path: str, body: dict | None = None):
        data = json.dumps(body).encode() if body is not None else None
        req = urllib.request.Request(
            self.base + path, data=data, method=method, headers={"Content-Type": "application/json"}
        )
        try:
            with urllib.request.urlopen(req, timeout=60) as r:
                return json.loads(r.read())["value"]
        except urllib.error.HTTPError as exc:  # say what WebDriver said
            raise AssertionError(f"WebDriver {method} {path}: {exc.read().decode()[:500]}") from None

    def s(self, method: str, path: str, body: dict | None = None):
        return self._call(method, f"/session/{self.session}{path}", body)

    def get(self, url: str) -> None:
        self.s("POST", "/url", {"url": url})

    def find(self, css: str) -> str:
        el = self.s("POST", "/element", {"using": "css selector", "value": css})
        return next(iter(el.values()))

    def type(self, css: str, text: str) -> None:
        self.s("POST", f"/element/{self.find(css)}/value", {"text": text})

    def click(self, css: str) -> None:
        self.s("POST", f"/element/{self.find(css)}/click", {})

    def click_at(self, css: str, dx: int, dy: int) -> None:
        """A real mouse click ``dx, dy`` pixels from the centre of the element."""
        move = {"type": "pointerMove", "origin": {ELEMENT: self.find(css)}, "x": dx, "y": dy}
        clicks = [move, {"type": "pointerDown", "button": 0}, {"type": "pointerUp", "button": 0}]
        mouse = {"type": "pointer", "id": "mouse", "parameters": {"pointerType": "mouse"}, "actions": clicks}
        self.s("POST", "/actions", {"actions": [mouse]})

    def text(self, css: str) -> str:
        return self.s("GET", f"/element/{self.find(css)}/text")

    def script(self, js: str, *args):
        return self.s("POST", "/execute/sync", {"script": js, "args": list(args)})

    def quit(self) -> None:
        self.s("DELETE", "")


def _up(url: str) -> bool:
    try:
        urllib.request.urlopen(url, timeout=1).read()
        return True
    except (urllib.error.URLError, OSError):
        return False


def _job(directory: Path) -> None:
    points = [MissionPoint(1, "F", False, True, "", "", 2000.0, 2000.0, "VOID")]
    points += [
        MissionPoint(i, "F", False, True, f"A:{i}", f"A:{i}", 1000.0 * i + 2000, 2000.0) for i in range(2, 6)
    ]
    points[2] = MissionPoint(3, "F", False, True, "A:3", "A:3", 5000.0, 2000.0, failure="occupied")
    write_mission(directory / "mission.xml", points)


def _publish_poses(bus: Bus, stop: threading.Event) -> None:
    while not stop.is_set():
        for robot, x, y in (("r1", 3.5, 2.5), ("r2", 8.0, 3.5)):
            pose = PoseEstimate(x_m=x, y_m=y, yaw_rad=0.3, status=PoseStatus.POSE_STATUS_LOCALISED)
            pose.covariance.extend([1e-3, 0, 0, 0, 1e-3, 0, 0, 0, 1e-4])
            pose.header.stamp_ns = time.time_ns()
            bus.publish("pose", pose, robot=robot)
        stop.wait(0.2)


def _refused(url: str, data: bytes | None = None, headers: dict[str, str] | None = None) -> int:
    req = urllib.request.Request(url, data=data, method="POST" if data else "GET", headers=headers or {})
    with pytest.raises(urllib.error.HTTPError) as refused:
        urllib.request.urlopen(req, timeout=5)
    return refused.value.code


def _pixel(browser: WebDriver, x_m: float, y_m: float) -> list[int]:
    return browser.script(
        "const q = window.sextant.toPx(arguments[0], arguments[1]);"
        "return Array.from(document.getElementById('map').getContext('2d')"
        ".getImageData(Math.round(q[0]), Math.round(q[1]), 1, 1).data);",
        x_m,
        y_m,
    )


def _click_map(browser: WebDriver, x_m: float, y_m: float) -> None:
    px, py, w, h = browser.script(
        "const q = window.sextant.toPx(arguments[0], arguments[1]), c = document.getElementById('map');"
        "return [q[0], q[1], c.clientWidth, c.clientHeight];",
        x_m,
        y_m,
    )
    browser.click_at("#map", round(px - w / 2), round(py - h / 2))


def _rf(bus: Bus) -> None:
    det = Detection(kind=DetectionKind.DETECTION_KIND_PHONE, id="PhoneArtifact01", confidence=0.7)
    det.position.x_m, det.position.y_m = 6.5, 1.0
    det.covariance.extend([0.09, 0, 0, 0, 0.04, 0, 0, 0, 1.0])
    det.contributing_robots.extend(["r1", "r2"])
    heat = ObjectHeatMap(artifact_id="PhoneArtifact01", origin_x=6.0, origin_y=0.5, resolution_m=0.5)
    heat.width, heat.height, heat.cells = 2, 2, bytes([255, 255, 255, 255])
    bus.put("sx/base/detections/phone/PhoneArtifact01", det, st.RECORD)
    bus.put("sx/base/heatmap", heat, st.stream("heatmap").qos)


def _turn_points(bus: Bus) -> None:
    status = MissionStatus(mission_id="mission", state=MissionState.MISSION_STATE_RUNNING, points_total=4)
    status.current_point_id = "5"
    bus.put(st.base_record_key("r1", "mission"), status, st.RECORD)
    bus.put(st.base_record_key("r1", "mark"), MarkResult(point_id="2", marked=True), st.RECORD)
    failed = MarkResult(point_id="4", marked=False, failure_reason="pose too uncertain")
    bus.put(st.base_record_key("r1", "mark"), failed, st.RECORD)


def test_log_in_see_two_robots_set_the_pose_start_and_watch_points_turn(
    procs, write_config, bus_port, tmp_path: Path, browser: WebDriver
):
    _job(tmp_path)
    accounts = tmp_path / "private" / "operators"
    acc.write_accounts(accounts, {
        USER: acc.Account(USER, "operator", acc.hash_password(PASSWORD)),
        VIEWER: acc.Account(VIEWER, "viewer", acc.hash_password(PASSWORD)),
    })  # fmt: skip
    http_port = free_port()
    config = write_config(
        f'[ui]\nport = {http_port}\nmap = "{tmp_path}/none.dxf"\njobs_dir = "{tmp_path}"\n'
        f'robots = ["r1", "r2"]\naccounts = "{accounts}"\n'
    )
    ui = procs.sextant("run", "ui", "--robot", "base", "--config", str(config))
    read_line_with(ui, "operator page at", 30)
    url = f"http://127.0.0.1:{http_port}/"
    assert _refused(url + "api/state") == 401  # nothing but the login without a session
    start = b'{"robot": "r1", "action": "start", "job": "mission"}'
    assert _refused(url + "api/command", start, {"Content-Type": "application/json"}) == 401

    with Bus.open(BusConfig(port=bus_port), "r1", "robot") as bus:
        commands: list[MissionCommand] = []
        poses: list[InitialPose] = []
        bus.subscribe("sx/r1/mission_cmd", lambda _k, m: commands.append(m), MissionCommand)
        bus.subscribe("sx/r1/initial_pose", lambda _k, m: poses.append(m), InitialPose)
        stop = threading.Event()
        threading.Thread(target=_publish_poses, args=(bus, stop), daemon=True).start()
        try:
            browser.get(url)
            browser.type("#user", USER)
            browser.type("#password", "wrong")
            browser.click("#login-button")
            wait_for(lambda: "wrong user name or password" in browser.text("#login-error"), 10, "the refusal")
            browser.type("#password", PASSWORD)
            browser.click("#login-button")
            wait_for(lambda: "LOCALISED at (8.00, 3.50) m" in browser.text("#robots"), 20, "r2 on the page")
            assert "r1: LOCALISED at (3.50, 2.50) m" in browser.text("#robots")
            assert browser.text("#live") == "live" and browser.text("#who") == "alice (operator)"
            assert "0 of 4 marked, 1 failed" in browser.text("#progress-text")
            assert "3: occupied" in browser.text("#failed")
            blue = _pixel(browser, 4.0, 2.0)  # point 2, still to mark
            assert blue[2] > 150 and blue[0] < 100 and blue[3] == 255, blue

            browser.click("#setpose")
            _click_map(browser, 4.5, 3.0)
            _click_map(browser, 5.5, 4.0)  # facing 45°
            wait_for(lambda: poses, 10, "the initial pose on the bus")
            browser.click("#start")
            wait_for(lambda: commands, 10, "the start command on the bus")
            browser.click("#deselect")
            _click_map(browser, 6.5, 1.5)
            _click_map(browser, 7.5, 2.5)  # around point 5
            wait_for(lambda: len(commands) == 2, 10, "the deselect command on the bus")

            def turned() -> bool:
                _turn_points(bus)
                return "1 of 4 marked, 2 failed" in browser.text("#progress-text")

            wait_for(turned, 15, "the points turning", period_s=0.3)
            assert "4: pose too uncertain" in browser.text("#failed")
            faded = _pixel(browser, 4.0, 2.0)
            assert faded[1] > max(faded[0], faded[2]) and faded[3] < 100, faded  # marked: faded green

            def shown() -> bool:
                _rf(bus)
                return "PhoneArtifact01" in browser.text("#detections")

            wait_for(shown, 15, "the detection on the page", period_s=0.3)
            assert "±0.73 m (95 %)" in browser.text("#detections")  # sqrt(5.991 * 0.09)
            assert "joint of r1, r2" in browser.text("#detections")
            listed = "PhoneArtifact01 (floor 0)"
            wait_for(lambda: listed in browser.text("#heatmap"), 10, "the heat map listed")
            browser.script("const s = document.getElementById('heatmap'); s.value = s.options[1].value;"
                           "s.dispatchEvent(new Event('change'));")  # fmt: skip
            hot = _pixel(browser, 6.25, 1.25)
            assert hot[0] > 200 and hot[2] < 100, hot  # under the heat map: red
            assert "page error" not in browser.text("#hint")
            browser.click("#logout")
            wait_for(lambda: browser.text("#login-error") == "logged out", 10, "the login form again")
            browser.script("document.getElementById('user').value = ''")
            browser.type("#user", VIEWER)
            browser.type("#password", PASSWORD)
            browser.click("#login-button")
            wait_for(lambda: browser.text("#who") == "bob (viewer)", 10, "the viewer's page")
            assert browser.script("return document.getElementById('start').disabled") is True
        finally:
            stop.set()
    assert commands[0].state == MissionState.MISSION_STATE_RUNNING and commands[0].job == "mission"
    pose = poses[0]
    assert abs(pose.x_m - 4.5) < 0.05 and abs(pose.y_m - 3.0) < 0.05
    assert math.degrees(pose.yaw_rad) == pytest.approx(45.0, abs=2.0)
    x0, y0, x1, y1 = commands[1].deselect_boxes_m
    assert commands[1].state == MissionState.MISSION_STATE_UNKNOWN  # only the points change
    assert (x0, y0, x1, y1) == pytest.approx((6.5, 1.5, 7.5, 2.5), abs=0.05)
