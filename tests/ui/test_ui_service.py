"""The ui service in its own process, on a real Zenoh bus: who may see, who may command, what the live
websocket carries (several robots, marks, alerts, detections, heat maps), and sessions that end."""

from __future__ import annotations

import http.client
import json
import math
import shutil
import ssl
import stat
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
from google.protobuf.message import Message

from sextant.schemas import (
    Alert,
    Detection,
    DetectionKind,
    InitialPose,
    MissionCommand,
    MissionState,
    MissionStatus,
    PoseEstimate,
    PoseStatus,
    Severity,
)
from sextant.schemas.estimation_pb2 import GlobalInitResult, ObjectHeatMap
from sextant.services.bus import streams as st
from sextant.services.bus.session import Bus, BusConfig
from sextant.services.detector.core import survey_message
from sextant.services.detector.gas import SurveyRequest as GasSurvey
from sextant.services.ui import accounts as acc
from tests.conftest import free_port, read_line_with, wait_for
from tests.ui.client import LiveView, PageClient, UpgradeRefused

OPERATOR, VIEWER = ("alice", "night-shift-42"), ("bob", "watching-only-7")


def write_accounts(path: Path, *users: tuple[str, str, str]) -> None:
    acc.write_accounts(path, {u: acc.Account(u, role, acc.hash_password(pw)) for u, pw, role in users})


@pytest.fixture
def accounts(tmp_path: Path) -> Path:
    path = tmp_path / "private" / "operators"
    write_accounts(path, (*OPERATOR, "operator"), (*VIEWER, "viewer"))
    return path


@pytest.fixture
def start_ui(procs, write_config, tmp_path: Path) -> Callable[..., PageClient]:
    def start(extra: str = "", robot: str = "base", verbose: bool = False) -> PageClient:
        port = free_port()
        config = write_config(
            f'[ui]\nport = {port}\nmap = "{tmp_path}/none.dxf"\njobs_dir = "{tmp_path}"\n'
            f'robots = ["r1", "r2"]\n{extra}'
        )
        flags = ["-v"] if verbose else []
        proc = procs.sextant(*flags, "run", "ui", "--robot", robot, "--config", str(config))
        start.proc = proc  # type: ignore[attr-defined]
        read_line_with(proc, "operator page at", 30)
        return PageClient(port)

    return start


@pytest.fixture
def bus(bus_port: int) -> Iterator[Bus]:
    with Bus.open(BusConfig(port=bus_port), "r1", "test") as b:
        yield b


def _collect(bus: Bus, keyexpr: str, typ: type[Message]) -> list[tuple[str, Message]]:
    got: list[tuple[str, Message]] = []
    bus.subscribe(keyexpr, lambda k, m: got.append((k, m)), typ)
    return got


def _poses(bus: Bus, stop: threading.Event) -> None:
    """r1 and r2 publish their estimates, as their estimators do, at 5 Hz."""
    while not stop.is_set():
        for robot, x in (("r1", 3.5), ("r2", 12.25)):
            pose = PoseEstimate(x_m=x, y_m=2.0, yaw_rad=0.3, status=PoseStatus.POSE_STATUS_LOCALISED)
            pose.covariance.extend([0.04, 0.0, 0, 0.0, 0.01, 0, 0, 0, 1e-3])
            pose.header.stamp_ns = time.time_ns()
            bus.publish("pose", pose, robot=robot)
        stop.wait(0.2)


@pytest.fixture
def robots(bus: Bus) -> Iterator[None]:
    stop = threading.Event()
    threading.Thread(target=_poses, args=(bus, stop), daemon=True).start()
    yield
    stop.set()


def _until(check: Callable[[], object], again: Callable[[], None], what: str, timeout_s: float = 15.0):
    """Repeat a one-shot publication until the page shows it (the ui may still be subscribing)."""

    def tick() -> object:
        value = check()
        if not value:
            again()
        return value

    return wait_for(tick, timeout_s, what, period_s=0.3)


def test_without_a_session_nothing_is_shown_and_nothing_commands(start_ui, accounts: Path, bus: Bus):
    commands = _collect(bus, "sx/*/mission_cmd", MissionCommand)
    poses = _collect(bus, "sx/*/initial_pose", InitialPose)
    page = start_ui(f'accounts = "{accounts}"')
    for path in ("/api/state", "/api/map", "/api/me"):
        assert page.request("GET", path)[0] == 401
    with pytest.raises(UpgradeRefused) as refused:
        page.websocket()
    assert refused.value.status == 401
    status, reply = page.command({"robot": "r1", "action": "start", "job": "mission"})
    assert (status, reply["error"]) == (401, "login required")
    page.cookie = "sx_session=made-up-token"
    assert page.command({"robot": "r1", "action": "initial_pose", "x_m": 1, "y_m": 2, "yaw_rad": 0})[0] == 401
    assert page.login("alice", "guess")[0] == 403
    assert page.login("mallory", OPERATOR[1])[0] == 403
    for _ in range(3):
        page.login("alice", "guess")
    status, reply = page.login(*OPERATOR)  # the sixth try within a minute, even with the right password
    assert status == 429 and "too many failed logins" in reply["error"]
    time.sleep(1.0)
    assert commands == [] and poses == []


def test_a_viewer_sees_the_fleet_live_but_cannot_command(start_ui, accounts: Path, bus: Bus, robots):
    commands = _collect(bus, "sx/*/mission_cmd", MissionCommand)
    page = start_ui(f'accounts = "{accounts}"')
    assert page.login(*VIEWER) == (200, {"user": "bob", "role": "viewer"})
    live = LiveView(page.websocket())
    try:
        wait_for(lambda: live.get("me", "role") == "viewer", 10, "who the page is for")
        wait_for(lambda: set(live.get("fleet", "robots") or {}) >= {"r1", "r2"}, 15, "both robots live")
        status, reply = page.command({"robot": "r1", "action": "start", "job": "mission"})
        assert status == 403 and "bob is a viewer" in reply["error"]
    finally:
        live.close()
    time.sleep(0.5)
    assert commands == []


def test_an_operator_sees_several_robots_and_commands_them(start_ui, accounts: Path, bus: Bus, robots):
    commands = _collect(bus, "sx/r2/mission_cmd", MissionCommand)
    initial = _collect(bus, "sx/r1/initial_pose", InitialPose)
    marks = _collect(bus, "sx/base/operator/localisation/*", Alert)
    page = start_ui(f'accounts = "{accounts}"\njobs = ["mission", "hall-b"]', verbose=True)
    assert page.login(*OPERATOR)[0] == 200
    live = LiveView(page.websocket())
    try:
        r2 = wait_for(lambda: live.get("fleet", "robots", "r2", "pose"), 15, "r2's pose")
        assert r2["x_m"] == 12.25 and r2["status"] == "POSE_STATUS_LOCALISED"
        ellipse = r2["ellipse"]  # var x 0.04, var y 0.01: 95 % semi-axes sqrt(5.991 * var)
        assert ellipse["a_m"] == pytest.approx(math.sqrt(5.991 * 0.04)) and ellipse["angle_rad"] == 0.0
        assert live.get("fleet", "robots", "r1", "pose", "x_m") == 3.5

        status = MissionStatus(mission_id="hall-b", state=MissionState.MISSION_STATE_RUNNING, points_total=4)
        alert = Alert(severity=Severity.SEVERITY_WARNING, code="battery.low", text="battery at 18 %")
        _until(
            lambda: live.get("fleet", "robots", "r2", "mission", "state") == "RUNNING"
            and live.get("fleet", "messages"),
            lambda: (bus.put(st.base_record_key("r2", "mission"), status, st.RECORD),
                     bus.put(st.base_record_key("r2", "alert"), alert, st.RECORD)),
            "r2's mission and alert",
        )  # fmt: skip
        assert live.get("fleet", "messages")[0]["text"] == "battery at 18 %"
        assert live.get("fleet", "messages")[0]["severity"] == "warning"
        survey = survey_message("r2", GasSurvey(stamp_ns=5, floor=1, x_m=4.0, y_m=6.0, emission_ppm_m2=2400))
        _until(
            lambda: live.get("fleet", "messages")[0]["code"] == "survey",
            lambda: bus.put(st.base_record_key("r2", "survey"), survey, st.RECORD),
            "r2's survey request",
        )
        shown = live.get("fleet", "messages")[0]
        assert (shown["robot"], shown["severity"], shown["text"]) == ("r2", "info", survey.reason)
        assert "sweep the room at (4.0, 6.0) m on floor 1" in shown["text"]

        ok = page.command({"robot": "r2", "action": "start", "job": "hall-b"})
        assert ok == (200, {"ok": True, "message": "start sent to r2 (job hall-b)"})
        pose = {"robot": "r1", "action": "initial_pose", "x_m": 4.0, "y_m": 5.5, "yaw_rad": 1.25}
        assert page.command(pose)[0] == 200
        box = {"robot": "r2", "action": "deselect", "job": "hall-b", "boxes": [[1, 1, 3, 3]]}
        assert page.command(box)[0] == 200
        assert page.command({"robot": "r2", "action": "localisation", "broken": True})[0] == 200
        wait_for(lambda: len(commands) >= 2 and initial and marks, 10, "the commands on the bus")
        wait_for(lambda: live.get("fleet", "robots", "r2", "localisation_broken"), 10, "r2 marked broken")
    finally:
        live.close()
    start, deselect = commands[0][1], commands[1][1]
    assert (start.state, start.job) == (MissionState.MISSION_STATE_RUNNING, "hall-b")
    assert list(deselect.deselect_boxes_m) == [1, 1, 3, 3]
    got = initial[0][1]
    assert (got.x_m, got.y_m, got.yaw_rad, got.header.frame_id) == (4.0, 5.5, 1.25, "map")
    assert marks[0][0] == "sx/base/operator/localisation/r2" and marks[0][1].code == "localisation.broken"
    start_ui.proc.terminate()  # type: ignore[attr-defined]
    log = start_ui.proc.communicate(timeout=20)[0]  # type: ignore[attr-defined]
    assert "operator alice: start sent to r2 (job hall-b)" in log  # who did what, at debug level too:
    assert OPERATOR[1] not in log and page.cookie.split("=", 1)[1] not in log  # never a secret


BAD_COMMANDS = [
    ({"robot": "r9", "action": "start", "job": "mission"}, {}, 400, "robot 'r9' is not one the page may"),
    ({"robot": "r1", "action": "start", "job": "other"}, {}, 400, "job 'other' is not one of mission"),
    ({"robot": "r1", "action": "start"}, {}, 400, "start: choose a job"),
    ({"robot": "r1", "action": "fly"}, {}, 400, "action 'fly': one of"),
    ({"robot": "r1", "action": "initial_pose", "x_m": "1", "y_m": 0, "yaw_rad": 0}, {}, 400, "x_m: a finite"),
    ({"robot": "r1", "action": "deselect", "boxes": [[1, 2, 3]]}, {}, 400, "boxes[0]: [x0, y0, x1, y1]"),
    ({"robot": "r1", "action": "localisation", "broken": "yes"}, {}, 400, "broken: true or false"),
    ({"robot": "r1", "action": "find_robot", "region_m": [0, 0, 5]}, {}, 400, "region_m: [x0, y0, x1, y1]"),
    ({"robot": "r1", "action": "find_robot", "region_m": [0, "a", 5, 5]}, {}, 400, "region_m[1]: a finite"),
    ({"robot": "r1", "action": "find_robot", "region_m": [5, 0, 1, 5]}, {}, 400, "needs x0 < x1 and y0 < y1"),
    ({"robot": "r1", "action": "stop"}, {"Origin": "http://evil.example"}, 403, "another origin"),
    ({"robot": "r1", "action": "stop"}, {"Content-Type": "text/plain"}, 415, "application/json"),
]


def test_a_bad_command_is_refused_saying_why(start_ui, accounts: Path, bus: Bus):
    commands = _collect(bus, "sx/*/mission_cmd", MissionCommand)
    poses = _collect(bus, "sx/*/initial_pose", InitialPose)
    page = start_ui(f'accounts = "{accounts}"')
    page.login(*OPERATOR)
    for body, headers, code, error in BAD_COMMANDS:
        status, reply = page.command(body, headers)
        assert status == code and error in reply["error"], (body, reply)
    status, reply = page.request("POST", "/api/command", b"{not json", {"Content-Type": "application/json"})
    assert status == 400 and "not JSON" in reply["error"]
    time.sleep(0.3)
    assert commands == [] and poses == []


def test_detections_and_heat_maps_reach_the_page(start_ui, accounts: Path, bus: Bus):
    page = start_ui(f'accounts = "{accounts}"\n[aggregator]\nphone_guesses = 1')
    page.login(*VIEWER)
    live = LiveView(page.websocket())
    weaker = Detection(kind=DetectionKind.DETECTION_KIND_PHONE, id="PhoneArtifact02", confidence=0.3)
    joint = Detection(kind=DetectionKind.DETECTION_KIND_PHONE, id="PhoneArtifact01", confidence=0.8)
    joint.position.x_m, joint.position.y_m = 20.0, 7.5
    joint.covariance.extend([1.0, 0, 0, 0, 4.0, 0, 0, 0, 1.0])
    joint.contributing_robots.extend(["r1", "r2"])
    alt = joint.alternatives.add()
    alt.x_m, alt.y_m = 20.0, 12.5
    gas = Detection(kind=DetectionKind.DETECTION_KIND_GAS, id="gas-1", confidence=0.6)
    heat = ObjectHeatMap(artifact_id="PhoneArtifact01", origin_x=10, resolution_m=0.5, width=4, height=2)
    heat.cells = bytes([0, 10, 20, 30, 40, 50, 60, 255])
    bad = ObjectHeatMap(artifact_id="broken", resolution_m=0.5, width=4, height=4, cells=b"\x01\x02")

    def publish() -> None:
        bus.put("sx/base/detections/phone/PhoneArtifact01", joint, st.RECORD)
        bus.put("sx/base/detections/phone/PhoneArtifact02", weaker, st.RECORD)
        bus.put(st.base_record_key("r2", "detection"), gas, st.RECORD)
        bus.put("sx/base/heatmap", bad, st.stream("heatmap").qos)
        bus.put("sx/base/heatmap", heat, st.stream("heatmap").qos)

    try:
        _until(lambda: len(live.get("rf", "report") or []) == 3 and live.get("heatmaps"), publish, "rf parts")
    finally:
        live.close()
    gas_row, phone, second = live.get("rf", "report")  # by kind, most confident first
    assert (second["id"], second["rank"], second["guess"]) == ("PhoneArtifact02", 2, False)  # 1 phone guess
    assert (phone["rank"], phone["guess"], gas_row["guess_limit"], gas_row["guess"]) == (1, True, 6, True)
    assert (phone["source"], phone["kind"], phone["robots"]) == ("joint", "phone", ["r1", "r2"])
    assert phone["precision_m"] == pytest.approx(2.0 * math.sqrt(5.991))  # 95 % along y, sigma 2 m
    assert phone["alternatives"] == [[20.0, 12.5]]
    assert (gas_row["source"], gas_row["kind"], gas_row["precision_m"]) == ("r2", "gas", None)
    (shown,) = live.get("heatmaps")
    assert (shown["artifact_id"], shown["width"], shown["height"]) == ("PhoneArtifact01", 4, 2)
    page.cookie = ""
    start_ui.proc.terminate()  # type: ignore[attr-defined]
    out = start_ui.proc.communicate(timeout=20)[0]  # type: ignore[attr-defined]
    assert "heat map 'broken' floor 0: 2 bytes of cells for 4 x 4" in out


def test_removing_the_account_or_its_time_running_out_ends_the_page(start_ui, accounts: Path):
    page = start_ui(f'accounts = "{accounts}"\nsession_lifetime_s = 4.0')
    assert page.login(*OPERATOR)[0] == 200
    live = LiveView(page.websocket())
    wait_for(lambda: live.closed, 15, "the page closed at the session's end")
    assert live.closed.code == 4401 and page.request("GET", "/api/me")[0] == 401  # type: ignore[union-attr]
    assert page.login(*VIEWER)[0] == 200
    live = LiveView(page.websocket())
    wait_for(lambda: live.get("me"), 10, "the viewer's page")
    write_accounts(accounts, (*OPERATOR, "operator"))  # bob removed
    wait_for(lambda: live.closed, 5, "bob's page closed")
    assert live.closed.code == 4401 and page.login(*VIEWER)[0] == 403  # type: ignore[union-attr]


def test_the_ui_runs_only_as_the_base_and_only_with_accounts(procs, write_config, tmp_path: Path):
    config = write_config(f'[ui]\nport = {free_port()}\naccounts = "{tmp_path}/nowhere/ops"\n')
    off_base = procs.sextant("run", "ui", "--robot", "r1", "--config", str(config))
    assert "runs as the base: --robot base, not 'r1'" in off_base.communicate(timeout=30)[0]
    no_file = procs.sextant("run", "ui", "--robot", "base", "--config", str(config))
    out = no_file.communicate(timeout=30)[0]
    assert no_file.returncode == 2 and f"{tmp_path}/nowhere/ops: accounts file not found" in out


def test_without_an_accounts_file_the_demo_operator_gets_a_private_password(start_ui, tmp_path: Path):
    page = start_ui()
    secret = tmp_path / "ui-password"
    assert stat.S_IMODE(secret.stat().st_mode) == 0o600
    password = secret.read_text().strip()
    assert password not in (tmp_path / "ui-accounts").read_text()
    assert page.login("operator", password) == (200, {"user": "operator", "role": "operator"})


@pytest.mark.skipif(shutil.which("openssl") is None, reason="openssl not installed")
def test_over_tls_with_the_fleet_certificate_the_cookie_is_secure(start_ui, accounts: Path, tmp_path: Path):
    pki = tmp_path / "pki"
    for args in (("init",), ("base",)):
        done = subprocess.run([sys.executable, "-m", "sextant", "certs", "--dir", str(pki), *args],
                              capture_output=True, text=True)  # fmt: skip
        assert done.returncode == 0, done.stderr
    page = start_ui(f'accounts = "{accounts}"\ntls_cert = "{pki}/base.pem"\ntls_key = "{pki}/base.key"')
    tls = ssl.create_default_context(cafile=str(pki / "ca.pem"))
    conn = http.client.HTTPSConnection("localhost", page.port, context=tls, timeout=10)
    body = f"user={OPERATOR[0]}&password={OPERATOR[1]}"
    conn.request("POST", "/login", body=body, headers={"Content-Type": "application/x-www-form-urlencoded"})
    resp = conn.getresponse()
    assert resp.status == 200 and json.loads(resp.read())["role"] == "operator"
    cookie = resp.getheader("Set-Cookie")
    assert "Secure" in cookie and "HttpOnly" in cookie and "SameSite=Strict" in cookie
    conn.close()
    stranger = http.client.HTTPSConnection("localhost", page.port, context=ssl.create_default_context())
    with pytest.raises(ssl.SSLError):  # a client that does not trust the fleet CA gets nowhere
        stranger.request("GET", "/api/me")


@pytest.mark.skipif(shutil.which("openssl") is None, reason="openssl not installed")
def test_with_the_fleet_ca_as_client_ca_only_a_certificate_of_the_fleet_gets_in(
    start_ui, accounts: Path, tmp_path: Path
):
    pki = tmp_path / "pki"
    for args in (("init",), ("base",), ("robot", "alice")):  # alice's browser certificate
        done = subprocess.run([sys.executable, "-m", "sextant", "certs", "--dir", str(pki), *args],
                              capture_output=True, text=True)  # fmt: skip
        assert done.returncode == 0, done.stderr
    tls_keys = f'tls_cert = "{pki}/base.pem"\ntls_key = "{pki}/base.key"\ntls_client_ca = "{pki}/ca.pem"'
    page = start_ui(f'accounts = "{accounts}"\n{tls_keys}')
    anonymous = ssl.create_default_context(cafile=str(pki / "ca.pem"))
    with pytest.raises((ssl.SSLError, ConnectionError)):  # TLS 1.3: refused at the first read
        conn = http.client.HTTPSConnection("localhost", page.port, context=anonymous, timeout=10)
        conn.request("GET", "/api/me")
        conn.getresponse()
    holder = ssl.create_default_context(cafile=str(pki / "ca.pem"))
    holder.load_cert_chain(str(pki / "alice.pem"), str(pki / "alice.key"))
    conn = http.client.HTTPSConnection("localhost", page.port, context=holder, timeout=10)
    conn.request("GET", "/api/me")
    assert conn.getresponse().status == 401  # in, and still to log in
    conn.close()


def test_a_session_goes_on_after_the_ui_restarts(start_ui, accounts: Path):
    page = start_ui(f'accounts = "{accounts}"')
    assert page.login(*OPERATOR)[0] == 200
    start_ui.proc.terminate()  # type: ignore[attr-defined]
    start_ui.proc.communicate(timeout=20)  # type: ignore[attr-defined]
    store = accounts.with_name("operators.sessions")
    token = page.cookie.split("=", 1)[1]
    assert stat.S_IMODE(store.stat().st_mode) == 0o600 and token and token not in store.read_text()
    again = start_ui(f'accounts = "{accounts}"')
    assert again.request("GET", "/api/me")[0] == 401
    again.cookie = page.cookie  # the browser still holds its cookie
    assert again.request("GET", "/api/me") == (200, {"user": "alice", "role": "operator"})
    assert again.command({"robot": "r1", "action": "pause"})[0] == 200


def _https(port: int, context: ssl.SSLContext, method: str, path: str, body: str = "", cookie: str = ""):
    conn = http.client.HTTPSConnection("localhost", port, context=context, timeout=10)
    headers = {"Content-Type": "application/x-www-form-urlencoded", **({"Cookie": cookie} if cookie else {})}
    conn.request(method, path, body=body or None, headers=headers)
    resp = conn.getresponse()
    out = resp.status, json.loads(resp.read()), (resp.getheader("Set-Cookie") or "").split(";", 1)[0]
    conn.close()
    return out


@pytest.mark.skipif(shutil.which("openssl") is None, reason="openssl not installed")
def test_with_client_certificates_a_browser_is_its_certificates_account_only(
    start_ui, accounts: Path, tmp_path: Path
):
    pki = tmp_path / "pki"
    for args in (("init",), ("base",), ("robot", "alice"), ("robot", "bob")):
        done = subprocess.run([sys.executable, "-m", "sextant", "certs", "--dir", str(pki), *args],
                              capture_output=True, text=True)  # fmt: skip
        assert done.returncode == 0, done.stderr
    tls_keys = f'tls_cert = "{pki}/base.pem"\ntls_key = "{pki}/base.key"\ntls_client_ca = "{pki}/ca.pem"'
    page = start_ui(f'accounts = "{accounts}"\n{tls_keys}')
    browsers = {}
    for name in ("alice", "bob"):
        browsers[name] = ssl.create_default_context(cafile=str(pki / "ca.pem"))
        browsers[name].load_cert_chain(str(pki / f"{name}.pem"), str(pki / f"{name}.key"))
    as_bob = f"user={VIEWER[0]}&password={VIEWER[1]}"
    status, body, _ = _https(page.port, browsers["alice"], "POST", "/login", as_bob)
    assert (
        status == 403 and "certificate belongs to 'alice': log in as" in body["error"]
    )  # right password, wrong browser
    status, body, cookie = _https(
        page.port, browsers["alice"], "POST", "/login", f"user={OPERATOR[0]}&password={OPERATOR[1]}"
    )
    assert status == 200 and cookie.startswith("sx_session=")
    assert _https(page.port, browsers["alice"], "GET", "/api/me", cookie=cookie)[0] == 200
    status, body, _ = _https(page.port, browsers["bob"], "GET", "/api/me", cookie=cookie)  # a copied cookie
    assert status == 401 and "belongs to 'bob', not to the session's 'alice'" in body["error"]
    assert _https(page.port, browsers["bob"], "POST", "/login", as_bob)[0] == 200


def test_off_loopback_without_tls_the_ui_does_not_start(procs, write_config, accounts: Path):
    config = write_config(f'[ui]\nhost = "0.0.0.0"\nport = {free_port()}\naccounts = "{accounts}"\n')
    proc = procs.sextant("run", "ui", "--robot", "base", "--config", str(config))
    out = proc.communicate(timeout=30)[0]
    assert proc.returncode == 2 and "[ui]: host: '0.0.0.0' is not loopback" in out and "tls_cert" in out


def test_find_robot_asks_the_estimator_and_its_answer_reaches_the_page(start_ui, accounts: Path, bus: Bus):
    asked = _collect(bus, "sx/r2/initial_pose", InitialPose)
    page = start_ui(f'accounts = "{accounts}"')
    page.login(*VIEWER)
    assert page.command({"robot": "r2", "action": "find_robot"})[0] == 403  # a viewer does not
    page.login(*OPERATOR)
    live = LiveView(page.websocket())
    try:
        assert page.command({"robot": "r2", "action": "find_robot"}) == (
            200, {"ok": True, "message": "find r2 in the whole map sent"})  # fmt: skip
        region = {"robot": "r2", "action": "find_robot", "region_m": [1, 2, 10.5, 8]}
        assert page.command(region)[0] == 200
        wait_for(lambda: len(asked) == 2, 10, "both searches on the bus")
        answer = GlobalInitResult(chosen=-1, ambiguous=True, reason="two aisles alike")
        answer.hypotheses.add(x_m=3.0, y_m=4.0, yaw_rad=0.5, score=0.91)
        answer.hypotheses.add(x_m=13.0, y_m=4.0, yaw_rad=0.5, score=0.9)
        answer.header.stamp_ns = time.time_ns()
        shown = _until(
            lambda: live.get("fleet", "robots", "r2", "global_init"),
            lambda: bus.publish("global_init", answer, robot="r2"),
            "r2's global init answer",
        )
        assert (shown["chosen"], shown["ambiguous"], shown["reason"]) == (-1, True, "two aisles alike")
        assert [h["x_m"] for h in shown["hypotheses"]] == [3.0, 13.0]
        pick = {"robot": "r2", "action": "initial_pose", "x_m": 13.0, "y_m": 4.0, "yaw_rad": 0.5}
        assert page.command(pick)[0] == 200
        wait_for(lambda: live.get("fleet", "robots", "r2", "global_init") is None, 10, "the arrows gone")
        wait_for(lambda: len(asked) == 3, 10, "the chosen pose on the bus")
    finally:
        live.close()
    whole, part, chosen = (m for _, m in asked)
    assert whole.global_search and list(whole.region_m) == [] and whole.header.frame_id == "map"
    assert part.global_search and list(part.region_m) == [1, 2, 10.5, 8]
    assert not chosen.global_search and (chosen.x_m, chosen.y_m, chosen.yaw_rad) == (13.0, 4.0, 0.5)
