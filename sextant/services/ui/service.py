"""The operator's web page on the base station: map, robots, marks, detections, heat maps, commands
(seed 000 §5.5, seed 002 §5).

``sextant run ui --robot base`` serves the page (``[ui] host:port``, default http://127.0.0.1:8080;
HTTPS with ``tls_cert``/``tls_key``, e.g. the base's certificate from ``sextant certs base``, and
required off loopback; with ``tls_client_ca`` also only to browsers holding a certificate of the
fleet CA, e.g. ``sextant certs robot <operator>``). Everything but the login form needs a session:
operators log in with an account of the accounts file (``[ui] accounts``, made by
``sextant operators add``; see :mod:`sextant.services.ui.accounts`); sessions outlive a restart of the
service (``<accounts>.sessions``, token hashes only), and with client certificates a browser's
certificate is tied to the account of its name (:mod:`sextant.services.ui.web`). The page is live over a
websocket (``/ws``) that pushes each part of the view when it changes. Only an ``operator`` may
command, and only through this service, which runs as the base: commands go to
``sx/<robot>/mission_cmd`` (``MissionCommand``), the initial pose to ``sx/<robot>/initial_pose`` (also
"Find robot": ``global_search``, optionally in ``region_m``, answered on ``sx/<robot>/global_init``), and
a robot's localisation marked broken to ``sx/base/operator/localisation/<robot>`` (the aggregator
then leaves its detections out).
"""

from __future__ import annotations

import json
import logging
import math
import os
import secrets
import ssl
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from http.server import ThreadingHTTPServer
from pathlib import Path
from typing import Any

from google.protobuf.message import Message

from sextant.paths import inside_git_tree
from sextant.schemas import (
    Alert,
    Battery,
    Detection,
    InitialPose,
    MarkResult,
    MissionCommand,
    MissionState,
    MissionStatus,
    PoseEstimate,
    Severity,
)
from sextant.schemas.estimation_pb2 import GlobalInitResult, ObjectHeatMap, SurveyRequest
from sextant.services.bus import streams as st
from sextant.services.bus.config import ConfigError
from sextant.services.bus.shell import ServiceContext
from sextant.services.mission.service import job_paths
from sextant.services.ui import accounts as acc
from sextant.services.ui.state import BadMessage, FleetView, overlay_marks
from sextant.services.ui.websocket import GOING_AWAY, SESSION_EXPIRED, WebSocket
from sextant.world.map import read_dxf
from sextant.world.mission import MissionError, MissionPoint, read_mission

log = logging.getLogger(__name__)
LOOPBACK = ("127.0.0.1", "::1", "localhost")
MISSION_ACTIONS = {"start": MissionState.MISSION_STATE_RUNNING, "resume": MissionState.MISSION_STATE_RUNNING,
                   "pause": MissionState.MISSION_STATE_PAUSED, "stop": MissionState.MISSION_STATE_IDLE,
                   "deselect": MissionState.MISSION_STATE_UNKNOWN}  # fmt: skip
OPERATOR_LOCALISATION = f"{st.PREFIX}/{st.BASE}/operator/localisation"
MAX_BOXES = 50
PART_PERIOD_S = {"heatmaps": 2.0}
"""Heat maps are the bulky part (tens of kB each): a page gets them at most this often."""
INITIAL_POSE_COVARIANCE = (0.25, 0, 0, 0, 0.25, 0, 0, 0, 0.05)
"""An operator's click: 0.5 m and 13° (1 sigma)."""


@dataclass
class UiConfig:
    """The ``[ui]`` table."""

    host: str = "127.0.0.1"
    port: int = 8080
    map: str = "out/venue/map.dxf"
    jobs_dir: str = "out/venue"
    jobs: list[str] = field(default_factory=lambda: ["mission"])
    robots: list[str] = field(default_factory=lambda: ["r1"])
    """The robots the page may command (any robot seen on the bus is shown)."""
    accounts: str = ""
    """Accounts file (``sextant operators add``); empty: a one-time demo operator in the data dir."""
    session_lifetime_s: float = 8 * 3600.0
    session_idle_s: float = 1800.0
    """A session unused this long ends; an open page keeps it in use."""
    tls_cert: str = ""
    tls_key: str = ""
    tls_client_ca: str = ""
    """If set (the fleet's ``ca.pem``), only browsers holding a certificate it signed connect at all."""
    push_period_s: float = 0.1
    """At most this often a page gets an update."""

    def validate(self) -> None:
        if not 0 <= self.port < 65536:
            raise ValueError("port: must be within 0..65535")
        if not self.robots:
            raise ValueError("robots: at least one robot")
        if bool(self.tls_cert) != bool(self.tls_key):
            raise ValueError("tls_cert, tls_key: give both or neither")
        if self.tls_client_ca and not self.tls_cert:
            raise ValueError("tls_client_ca: needs tls_cert and tls_key (client certificates need TLS)")
        if self.host not in LOOPBACK and not self.tls_cert:
            raise ValueError(
                f"host: {self.host!r} is not loopback, and logins must not cross a network in the clear: "
                "give tls_cert and tls_key (e.g. the base's pair from `sextant certs base`)"
            )
        if self.session_lifetime_s <= 0 or self.session_idle_s <= 0 or self.push_period_s <= 0:
            raise ValueError("session_lifetime_s, session_idle_s, push_period_s: must be positive")


def demo_accounts(data_dir: Path) -> Path:
    """Without an accounts file: one operator ``operator`` whose random password is in
    ``<data_dir>/ui-password`` (mode 0600), for the embedded demo. Never inside a repository's tracked
    tree (a git-ignored folder such as ``out/`` is allowed)."""
    data_dir = data_dir.resolve()
    repo = inside_git_tree(data_dir)
    if repo is not None and not _git_ignored(repo, data_dir):
        raise ConfigError(
            f"[ui] accounts is not set and the data dir {data_dir} is inside the repository {repo}: "
            "make an accounts file outside it with `sextant operators add` and set [ui] accounts"
        )
    path, secret = data_dir / "ui-accounts", data_dir / "ui-password"
    if not path.exists() or not secret.exists():
        data_dir.mkdir(parents=True, exist_ok=True)
        password = secrets.token_urlsafe(12)
        fd = os.open(secret, os.O_CREAT | os.O_WRONLY | os.O_TRUNC, 0o600)
        with os.fdopen(fd, "w") as f:
            f.write(password + "\n")
        acc.write_accounts(
            path, {"operator": acc.Account("operator", "operator", acc.hash_password(password))}
        )
    log.info("no [ui] accounts file: log in as 'operator' with the password in %s", secret)
    return path


def _git_ignored(repo: Path, path: Path) -> bool:
    """Whether the repository's top .gitignore names the first folder of ``path`` (e.g. ``/out/``)."""
    try:
        first = path.relative_to(repo).parts[0]
        lines = (repo / ".gitignore").read_text().splitlines()
    except (IndexError, OSError):
        return False
    return any(line.strip().strip("/") == first for line in lines)


class Ui:
    """The page's server side: bus subscriptions in, the view out, commands back to the bus."""

    def __init__(self, ctx: ServiceContext, config: UiConfig, accounts_path: Path) -> None:
        self.ctx, self.config = ctx, config
        self.view = FleetView()
        self.cond = threading.Condition()
        self.sessions = acc.Sessions(accounts_path, config.session_lifetime_s, config.session_idle_s)
        self.sessions.reload()
        self.throttle = acc.Throttle()
        self.map_json = json.dumps(_map_segments(config.map))
        self.deselected: dict[str, list[list[float]]] = {}
        self._jobs: dict[str, tuple[tuple[int, ...], list[dict[str, Any]]]] = {}
        self._bad_accounts_logged = False
        self.guesses = guess_limits(ctx.tables.get("aggregator") or {}, ctx.config_path)

    # -- bus in ----------------------------------------------------------------------------------

    def subscribe(self) -> None:
        bus, view = self.ctx.bus, self.view
        records: dict[str, tuple[type[Message], Callable[[str, Any], None]]] = {
            "mark": (MarkResult, view.on_mark), "mission": (MissionStatus, view.on_mission),
            "alert": (Alert, view.on_alert), "detection": (Detection, view.on_detection),
            "survey": (SurveyRequest, view.on_survey),
        }  # fmt: skip
        for stream, (typ, fn) in records.items():  # sx/base/records/<robot>/<stream>
            bus.subscribe(st.base_record_key("*", stream), self._on(fn, 3), typ, st.RECORD)
        robot_streams: tuple[tuple[str, type[Message], Callable[[str, Any], None]], ...] = (
            ("pose", PoseEstimate, self._on_pose), ("battery", Battery, view.on_battery),
            ("global_init", GlobalInitResult, view.on_global_init),
        )  # fmt: skip
        for stream, typ, fn in robot_streams:
            bus.subscribe(st.robot_key("*", stream), self._on(fn, 1), typ, st.stream(stream).qos)
        base = f"{st.PREFIX}/{st.BASE}"
        bus.subscribe(
            f"{base}/detections/**", self._on(lambda _, m: view.on_detection("joint", m)), Detection
        )
        bus.subscribe(f"{base}/heatmap/**", self._on(lambda _, m: view.on_heatmap(m)), ObjectHeatMap)
        bus.subscribe(f"{OPERATOR_LOCALISATION}/*", self._on(self._on_operator_mark, 4), Alert, st.COMMAND)

    def _on_pose(self, robot: str, pose: PoseEstimate) -> None:
        self.view.on_pose(robot, pose, time.monotonic())

    def _on_operator_mark(self, robot: str, alert: Alert) -> None:
        self.view.on_operator_mark(robot, alert.code == "localisation.broken")

    def _on(self, fn: Callable[[str, Any], None], part: int = 0) -> Callable[[str, Message], None]:
        """A bus handler calling ``fn(<key part>, msg)`` under the view's lock, then waking the pages."""

        def on(key: str, msg: Message) -> None:
            try:
                with self.cond:
                    fn(key.split("/")[part], msg)
                    self.cond.notify_all()
            except BadMessage as exc:
                log.warning("%s: %s", key, exc)

        return on

    # -- the view out ----------------------------------------------------------------------------

    def signatures(self) -> dict[str, Any]:
        """Something per part of the page that changes when the part does."""
        v = self.view.versions
        jobs = (tuple(self._job_mtimes(job) for job in self.config.jobs), v["marks"], str(self.deselected))
        return {"fleet": v["fleet"], "jobs": jobs, "rf": v["rf"], "heatmaps": v["heatmap"]}

    def part(self, name: str) -> Any:
        with self.cond:
            if name == "fleet":
                out = self.view.fleet(time.monotonic())
                out["robot_names"] = sorted(set(self.config.robots) | set(out["robots"]))
                out["commandable"] = self.config.robots
                return out
            if name == "rf":
                return self.view.rf(self.guesses)
            if name == "heatmaps":
                return self.view.heatmap_list()
            marks = {job: self.view.marks_for(job) for job in self.config.jobs}
        points = {job: overlay_marks(self._points(job), marks[job]) for job in self.config.jobs}
        return {"points": points, "deselected": self.deselected}

    def state(self) -> dict[str, Any]:
        return {name: self.part(name) for name in self.signatures()}

    def _job_mtimes(self, job: str) -> tuple[int, ...]:
        return tuple(p.stat().st_mtime_ns if p.exists() else 0 for p in job_paths(self.config.jobs_dir, job))

    def _points(self, job: str) -> list[dict[str, Any]]:
        mtimes = self._job_mtimes(job)
        cached = self._jobs.get(job)
        if cached is None or cached[0] != mtimes:
            mission, report = job_paths(self.config.jobs_dir, job)
            try:
                points = read_mission(report if report.exists() else mission)
            except (MissionError, OSError) as exc:
                log.warning("job %r: %s", job, exc)
                points = []
            rows = [_point_row(p) for p in points]
            cached = self._jobs[job] = (mtimes, rows)
        return cached[1]

    def wait_change(self, seen: dict[str, Any], timeout_s: float) -> None:
        with self.cond:
            self.cond.wait_for(lambda: self.signatures() != seen, timeout_s)

    # -- sessions --------------------------------------------------------------------------------

    def login(self, user: str, password: str) -> tuple[str, acc.Session] | None:
        self._reload_accounts()
        return self.sessions.login(user, password)

    def session(self, token: str | None) -> acc.Session | None:
        """The live session of ``token``, against the accounts file as it is now."""
        self._reload_accounts()
        return self.sessions.get(token)

    def _reload_accounts(self) -> None:
        try:
            self.sessions.reload()
            self._bad_accounts_logged = False
        except acc.AccountError as exc:  # no account until the file is good again
            if not self._bad_accounts_logged:
                log.error("accounts file not reloaded: %s", exc)
                self._bad_accounts_logged = True

    # -- commands in -----------------------------------------------------------------------------

    def command(self, body: Any, session: acc.Session) -> str:
        """Check an operator's request and put it on the bus; a ValueError says what is wrong."""
        if not isinstance(body, dict):
            raise ValueError("the request body must be a JSON object")
        robot, action = str(body.get("robot", "")), str(body.get("action", ""))
        if robot not in self.config.robots:
            raise ValueError(
                f"robot {robot!r} is not one the page may command ({', '.join(self.config.robots)})"
            )
        if action == "initial_pose":
            text = self._initial_pose(robot, body)
        elif action == "find_robot":
            text = self._find_robot(robot, body)
        elif action == "localisation":
            text = self._localisation(robot, body)
        elif action in MISSION_ACTIONS:
            text = self._mission(robot, action, body)
        else:
            raise ValueError(
                f"action {action!r}: one of initial_pose, find_robot, localisation, "
                f"{', '.join(MISSION_ACTIONS)}"
            )
        log.info("operator %s: %s", session.user, text)
        return text

    def _initial_pose(self, robot: str, body: dict[str, Any]) -> str:
        x, y, yaw = (_finite(body, k) for k in ("x_m", "y_m", "yaw_rad"))
        pose = InitialPose(x_m=x, y_m=y, yaw_rad=yaw)
        pose.covariance.extend(INITIAL_POSE_COVARIANCE)
        pose.header.stamp_ns, pose.header.frame_id = self.ctx.now_ns(), "map"
        with self.cond:
            self.view.clear_global_init(robot)
            self.cond.notify_all()
        self.ctx.bus.publish("initial_pose", pose, robot=robot)
        return f"initial pose ({x:.2f}, {y:.2f}) m, {math.degrees(yaw):.0f}° sent to {robot}"

    def _find_robot(self, robot: str, body: dict[str, Any]) -> str:
        """Global initialisation: the estimator searches the map, or ``region_m`` of it, for the robot."""
        region = _region(body.get("region_m"))
        pose = InitialPose(global_search=True)
        pose.region_m.extend(region)
        pose.header.stamp_ns, pose.header.frame_id = self.ctx.now_ns(), "map"
        with self.cond:
            self.view.clear_global_init(robot)
            self.cond.notify_all()
        self.ctx.bus.publish("initial_pose", pose, robot=robot)
        where = "the whole map" if not region else "({:.1f}, {:.1f})–({:.1f}, {:.1f}) m".format(*region)
        return f"find {robot} in {where} sent"

    def _localisation(self, robot: str, body: dict[str, Any]) -> str:
        broken = body.get("broken")
        if not isinstance(broken, bool):
            raise ValueError("broken: true or false")
        code = "localisation.broken" if broken else "localisation.ok"
        word = "broken" if broken else "ok"
        severity = Severity.SEVERITY_WARNING if broken else Severity.SEVERITY_INFO
        alert = Alert(severity=severity, code=code, text=f"operator marked {robot}'s localisation {word}")
        alert.source = "ui"
        alert.header.stamp_ns, alert.header.robot = self.ctx.now_ns(), robot
        self.ctx.bus.put(f"{OPERATOR_LOCALISATION}/{robot}", alert, st.COMMAND)
        return f"{robot}'s localisation marked {word}"

    def _mission(self, robot: str, action: str, body: dict[str, Any]) -> str:
        job = str(body.get("job", ""))
        if job and job not in self.config.jobs:
            raise ValueError(f"job {job!r} is not one of {', '.join(self.config.jobs)}")
        if action == "start" and not job:
            raise ValueError("start: choose a job")
        cmd = MissionCommand(job=job if action == "start" else "", state=MISSION_ACTIONS[action])
        if action == "deselect":
            boxes = _boxes(body.get("boxes"))
            cmd.deselect_boxes_m.extend(v for box in boxes for v in box)
            with self.cond:
                self.deselected.setdefault(job, []).extend(boxes)
        cmd.header.stamp_ns = self.ctx.now_ns()
        self.ctx.bus.publish("mission_cmd", cmd, robot=robot)
        return f"{action} sent to {robot}" + (f" (job {job})" if cmd.job else "")


def guess_limits(aggregator: dict[str, Any], where: str) -> dict[str, int]:
    """The report's guesses per kind, as the aggregator's table of the same file sets them (SubT: 4, 6)."""
    limits = {"phone": aggregator.get("phone_guesses", 4), "gas": aggregator.get("gas_guesses", 6)}
    for kind, value in limits.items():
        if isinstance(value, bool) or not isinstance(value, int) or value < 0:
            raise ConfigError(f"{where} [aggregator].{kind}_guesses: a count >= 0, got {value!r}")
    return limits


def _point_row(p: MissionPoint) -> dict[str, Any]:
    return {"id": p.id, "fairid": p.fairid, "x": p.x_m, "y": p.y_m, "coord": p.is_coord,
            "marked": p.marked, "visible": p.visible, "failure": p.failure}  # fmt: skip


def _finite(body: dict[str, Any], key: str) -> float:
    value = body.get(key)
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ValueError(f"{key}: a finite number is needed, got {value!r}")
    return float(value)


def _boxes(value: Any) -> list[list[float]]:
    if not isinstance(value, list) or not 0 < len(value) <= MAX_BOXES:
        raise ValueError(f"boxes: a list of 1..{MAX_BOXES} [x0, y0, x1, y1] rectangles")
    boxes = []
    for i, box in enumerate(value):
        if not isinstance(box, list) or len(box) != 4:
            raise ValueError(f"boxes[{i}]: [x0, y0, x1, y1] in metres")
        boxes.append([_finite({"v": v}, "v") for v in box])
    return boxes


def _region(value: Any) -> list[float]:
    """``region_m`` of a find request: absent or null for the whole map, else x0 < x1, y0 < y1 in metres."""
    if value is None:
        return []
    if not isinstance(value, list) or len(value) != 4:
        raise ValueError(f"region_m: [x0, y0, x1, y1] in metres or null, got {value!r}")
    x0, y0, x1, y1 = (_finite({f"region_m[{i}]": v}, f"region_m[{i}]") for i, v in enumerate(value))
    if not (x0 < x1 and y0 < y1):
        raise ValueError(f"region_m: needs x0 < x1 and y0 < y1, got {value!r}")
    return [x0, y0, x1, y1]


def _map_segments(path: str) -> list[list[float]]:
    try:
        segs = read_dxf(path).laser_segments(include_invisible=True)
    except Exception as exc:  # a page without a map still works
        log.warning("no map for the page: %s", exc)
        return []
    return [[round(float(v), 2) for v in (*a, *b)] for a, b in zip(segs.p1, segs.p2, strict=True)]


def _tls_context(config: UiConfig, where: str) -> ssl.SSLContext:
    tls = ssl.create_default_context(ssl.Purpose.CLIENT_AUTH)
    try:
        tls.load_cert_chain(config.tls_cert, config.tls_key)
        if config.tls_client_ca:
            tls.load_verify_locations(config.tls_client_ca)
            tls.verify_mode = ssl.CERT_REQUIRED
    except (OSError, ssl.SSLError) as exc:
        raise ConfigError(f"{where} tls_cert, tls_key, tls_client_ca: {exc}") from None
    return tls


def serve_websocket(ui: Ui, ws: WebSocket, token: str, session: acc.Session, stop: threading.Event) -> None:
    """Push every part of the view, then each part when it changes, until the page or its session ends."""
    reader = threading.Thread(target=lambda: _drain(ws), name="ws-read", daemon=True)
    reader.start()
    seen: dict[str, Any] = {}
    sent_s: dict[str, float] = {}
    ws.send_text(json.dumps({"me": {"user": session.user, "role": session.role}}))
    while not ws.closed.is_set():
        if stop.is_set():
            ws.close(GOING_AWAY, "service stopping")
            break
        if ui.session(token) is None:
            ws.close(SESSION_EXPIRED, "session expired")
            break
        now_s, signatures = time.monotonic(), ui.signatures()
        due = [name for name, sig in signatures.items() if seen.get(name) != sig
               and now_s - sent_s.get(name, -math.inf) >= PART_PERIOD_S.get(name, 0.0)]  # fmt: skip
        if due:
            ws.send_text(json.dumps({name: ui.part(name) for name in due}, default=float))
            seen.update({name: signatures[name] for name in due})
            sent_s.update(dict.fromkeys(due, now_s))
        stop.wait(ui.config.push_period_s)
        ui.wait_change(seen, 1.0)
    reader.join(timeout=2.0)


def _drain(ws: WebSocket) -> None:
    while ws.receive() is not None:
        pass  # the page sends nothing the base acts on: commands go through POST /api/command


def run(ctx: ServiceContext) -> None:
    from sextant.services.ui.web import handler_for  # the HTTP side, kept apart from the bus side

    if ctx.robot != st.BASE:
        raise ConfigError(
            f"the ui commands robots and so runs as the base: --robot {st.BASE}, not {ctx.robot!r}"
        )
    config = ctx.table(UiConfig)
    accounts_path = (
        Path(config.accounts).expanduser() if config.accounts else demo_accounts(ctx.service.data_dir)
    )
    try:
        ui = Ui(ctx, config, accounts_path)
    except acc.AccountError as exc:
        raise ConfigError(f"{ctx.config_path} [ui].accounts: {exc}") from None
    ui.subscribe()
    server = ThreadingHTTPServer((config.host, config.port), handler_for(ui, ctx.stop, bool(config.tls_cert)))
    server.daemon_threads = True
    scheme = "http"
    if config.tls_cert:
        tls = _tls_context(config, f"{ctx.config_path} [ui]")
        # The handshake happens in the request's thread, so a slow client cannot hold up the others.
        server.socket = tls.wrap_socket(server.socket, server_side=True, do_handshake_on_connect=False)
        scheme = "https"
    thread = threading.Thread(target=server.serve_forever, name="http", daemon=True)
    thread.start()
    log.info("operator page at %s://%s:%d/ (%d account(s))", scheme, config.host, server.server_address[1],
             len(ui.sessions.accounts))  # fmt: skip
    ctx.stop.wait()
    ui.sessions.save()  # the last uses: sessions go on after a restart
    with ui.cond:
        ui.cond.notify_all()
    server.shutdown()
    server.server_close()
