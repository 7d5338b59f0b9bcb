"""The detector's transport-free core: Wi-Fi scans, CO2 readings and poses in, Detection records out.

Scans are filtered by SSID/BSSID pattern (``PhoneArtifact..`` by default), one track per device; each
measurement is placed at the robot's pose at the scan's stamp and feeds the track's robust laterator
(and its object map, used when the geometry is degenerate). Known access points calibrate ``a`` and
``n``. Measurements taken while the pose is LOST or UNCERTAIN are not used. A track's detection is
re-sent when it moved or sharpened enough, at most once per ``emit_period_s``.
"""

from __future__ import annotations

import logging
import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from google.protobuf.message import Message

from sextant.schemas import Co2Reading, Detection, DetectionKind, PoseEstimate, PoseStatus, WifiScan
from sextant.schemas.estimation_pb2 import SurveyRequest as SurveyRequestMessage
from sextant.services.bus import streams as st
from sextant.services.bus.core import Output
from sextant.services.detector.gas import RULES as GAS_RULES
from sextant.services.detector.gas import (
    GasConfig,
    GasDetection,
    GasDetector,
    PoseTrail,
    RoomMap,
    SurveyRequest,
)
from sextant.services.detector.lateration import Estimate, LaterationConfig, RobustLaterator
from sextant.services.detector.objectmap import ObjectMap, ObjectMapConfig
from sextant.services.detector.pathloss import PathLossModel, calibrate
from sextant.services.detector.walls import WallMap
from sextant.world.geometry import Segments
from sextant.world.map import read_dxf

log = logging.getLogger(__name__)
NS_PER_S = 1_000_000_000
SCORING_RADIUS_M = 5.0  # SubT: a report within 5 m scores


@dataclass
class KnownTransmitter:
    """An access point at a surveyed place, used to calibrate the path-loss model."""

    bssid: str
    x_m: float
    y_m: float
    z_m: float


@dataclass
class DetectorConfig:
    """The ``[detector]`` table."""

    ssid_pattern: str = r"^PhoneArtifact..$"
    bssid_pattern: str = ""
    """If set, a scan entry matching either pattern is a target."""
    floor_dbm: float = -80.0
    rssi_at_1m_dbm: float = -32.0
    path_loss_exponent: float = 2.5
    sigma_db: float = 6.0
    known_transmitters: list[dict] = field(default_factory=list)
    calibrate_every: int = 200
    """Refit a and n after this many new calibration pairs (at least 50 needed)."""
    use_uncertain_poses: bool = False
    emit_period_s: float = 10.0
    refine_period_s: float = 120.0
    """Every this often, off the per-measurement path, each track with new data gets the full
    restart search (``RobustLaterator.refine``) and its detection is re-sent if it moved."""
    emit_move_m: float = 1.0
    max_report_sigma_m: float = 15.0
    """An estimate vaguer than this (horizontal 1-sigma) is not reported: it would only mislead the base."""
    object_map: bool = True
    gas_threshold_ppm: float = 1400.0
    """On the plain sliding average of ``gas_window`` readings. Tuned on seeds 5-14 with the urban
    exploration (the robot stops 20 s at each end of a small room, so a room's air is read, not just
    glimpsed): 1200 ppm found 17 of 30 sources with 1 false (a weak decoy in a small room), 1400 ppm 17
    with none, 1800 ppm (the thesis's) fewer. With the earlier scripted peeks into rooms 1000 ppm had
    been best: inverting the 20 s lag from a five-sample slope amplifies the noise of a short look."""
    gas_deconvolve: bool = False
    """Invert the SCD30's lag before the threshold (``GasConfig.deconvolve``)."""
    gas_rule: str = "auto"
    """``auto`` (default): ``emission`` where the robot has the map's rooms (``maps``), else
    ``threshold``. ``threshold``: ``gas_threshold_ppm``. ``rise``: ``gas_rise_margin_ppm`` above the
    robot's local background over ``gas_background_s``. ``emission``: the rise times the map room's
    floor area (``gas_emission_threshold_ppm_m2``), which tells a real source in a big room from a weak
    decoy in a small one (a reading alone cannot: the decoy's small room reads higher); in a big room it
    asks for a survey (``SurveyRequest`` on the ``survey`` stream) so the room's detection is placed at
    its strongest settled reading. ``sextant eval gas`` (surveys answered by the robots' planner):
    emission 27/30 scored, 0 false on tuning seeds 5-14, 8/9, 0 false on seeds 1000-1002; threshold
    17/30 and 5/9, 0 false; emission with the requests unanswered (``--no-survey``) 26/30 with 4 false
    and 7/9 with 2 false: a robot whose driver ignores the requests should run ``threshold``."""
    gas_rise_margin_ppm: float = 200.0
    gas_background_s: float = 300.0
    gas_emission_threshold_ppm_m2: float = 4700.0
    """``emission`` rule: the rise above the local background times the floor area of the map room the
    reading was taken in (within ``gas_room_radius_m``), ppm·m². A source's emission rate, not the air's
    level, tells a cylinder from a person: the same rate holds a small room's air higher than a big
    room's, but excess × area the same (``GasConfig.rule``). Needs ``maps``."""
    gas_room_radius_m: float = 6.0
    gas_lag_s: float = 20.0
    gas_window: int = 5
    gas_separation_m: float = 5.0
    maps: dict[str, str] = field(default_factory=dict)
    """Floor index -> the robot's DXF map of that floor (``maps = { "0" = "map.dxf" }``): its walls
    feed the multi-wall path-loss model. Empty: distance alone."""

    def validate(self) -> None:
        for name in ("ssid_pattern", "bssid_pattern"):
            try:
                re.compile(getattr(self, name))
            except re.error as exc:
                raise ValueError(f"{name}: not a regular expression: {exc}") from None
        if not -100.0 < self.floor_dbm < 0.0:
            raise ValueError("floor_dbm: must be in (-100, 0) dBm")
        if self.emit_period_s < 0.0 or self.emit_move_m < 0.0 or self.calibrate_every < 1:
            raise ValueError("emit_period_s, emit_move_m must be >= 0 and calibrate_every >= 1")
        if self.refine_period_s <= 0.0:
            raise ValueError("refine_period_s must be positive")
        if self.max_report_sigma_m <= 0.0:
            raise ValueError("max_report_sigma_m must be positive")
        PathLossModel(self.rssi_at_1m_dbm, self.path_loss_exponent, self.sigma_db)
        if self.gas_rule not in (*GAS_RULES, "auto"):
            raise ValueError(f"gas_rule: {self.gas_rule!r} is not one of auto, {', '.join(GAS_RULES)}")
        self.gas(self.gas_rule == "emission")
        for t in self.known_transmitters:
            KnownTransmitter(**t)
        for floor in self.maps:
            try:
                int(floor)
            except ValueError:
                raise ValueError(f"maps: key {floor!r} is not a floor index (an integer)") from None

    def wall_map(self) -> WallMap | None:
        """The walls of ``maps`` (read with the default layer names), or ``None`` without maps."""
        if not self.maps:
            return None
        return WallMap({int(f): load_walls(path, f) for f, path in self.maps.items()})

    def model(self) -> PathLossModel:
        return PathLossModel(self.rssi_at_1m_dbm, self.path_loss_exponent, self.sigma_db)

    def gas(self, have_rooms: bool = False) -> GasConfig:
        """The gas detector's settings; ``auto`` is ``emission`` when the map's rooms are at hand."""
        rule = self.gas_rule
        if rule == "auto":
            rule = "emission" if have_rooms else "threshold"
        return GasConfig(
            self.gas_threshold_ppm,
            self.gas_window,
            self.gas_lag_s,
            self.gas_separation_m,
            deconvolve=self.gas_deconvolve,
            rule=rule,
            rise_margin_ppm=self.gas_rise_margin_ppm,
            background_s=self.gas_background_s,
            emission_threshold_ppm_m2=self.gas_emission_threshold_ppm_m2,
            room_radius_m=self.gas_room_radius_m,
        )

    def room_map(self) -> RoomMap | None:
        """The rooms of ``maps`` (walls and doors), for the ``emission`` gas rule; ``None`` without maps."""
        if not self.maps:
            return None
        return RoomMap({int(f): load_walls(path, f) for f, path in self.maps.items()})


@dataclass
class Track:
    bssid: str
    ssid: str
    laterator: RobustLaterator
    objects: ObjectMap | None
    last_sent_ns: int = -(2**62)
    last_sent_m: np.ndarray | None = None
    refined_at: int = 0
    """Measurements the last full restart saw."""


def load_walls(path: str, floor: str) -> Segments:
    """One floor's DXF as segments for radio attenuation (doors and glass kept, marked invisible)."""
    if not Path(path).is_file():
        raise ValueError(f"maps: floor {floor}: no such file {path}")
    return read_dxf(path).laser_segments(include_invisible=True)


def confidence_within(covariance_m2: np.ndarray, radius_m: float = SCORING_RADIUS_M) -> float:
    """P(horizontal error < radius) for an isotropic Gaussian of the same mean variance."""
    var = max(float(np.trace(covariance_m2[:2, :2])) / 2.0, 1e-6)
    return float(1.0 - math.exp(-(radius_m**2) / (2.0 * var)))


def detection_of(robot: str, stamp_ns: int, track: Track, est: Estimate) -> Detection:
    det = Detection(kind=DetectionKind.DETECTION_KIND_PHONE, id=track.bssid, floor=est.floor)
    det.header.stamp_ns, det.header.robot = stamp_ns, robot
    det.position.x_m, det.position.y_m, det.position.z_m = (float(v) for v in est.position_m)
    det.covariance.extend(float(v) for v in est.covariance_m2.ravel())
    det.evidence_count = est.measurements
    det.contributing_robots.append(robot)
    det.confidence = confidence_within(est.covariance_m2)
    for alt in est.alternatives:
        p = det.alternatives.add()
        p.x_m, p.y_m, p.z_m = (float(v) for v in alt)
    fit = f"n={est.exponent:.2f}; offset={est.offset_db:.1f} dB"
    det.note = "; ".join(s for s in (f"ssid={track.ssid}", fit, est.note) if s)
    return det


def gas_detection_of(robot: str, stamp_ns: int, g: GasDetection) -> Detection:
    det = Detection(kind=DetectionKind.DETECTION_KIND_GAS, id=f"gas-{robot}-{g.index}", floor=g.floor)
    det.header.stamp_ns, det.header.robot = stamp_ns, robot
    det.position.x_m, det.position.y_m, det.position.z_m = (float(v) for v in g.position_m)
    sigma2 = 2.5**2  # the place is a strongest reading near a door, not the source itself
    det.covariance.extend([sigma2, 0, 0, 0, sigma2, 0, 0, 0, 1.0])
    det.evidence_count = g.readings
    det.contributing_robots.append(robot)
    det.confidence = 0.5
    det.note = f"peak {g.peak_ppm:.0f} ppm"
    return det


def survey_message(robot: str, req: SurveyRequest) -> SurveyRequestMessage:
    """The gas detector's request to sweep a room (or the rooms near a corridor reading), as sent."""
    msg = SurveyRequestMessage(
        kind=DetectionKind.DETECTION_KIND_GAS, floor=req.floor, x_m=req.x_m, y_m=req.y_m
    )
    msg.header.stamp_ns, msg.header.robot, msg.header.frame_id = req.stamp_ns, robot, "map"
    msg.radius_m, msg.evidence = req.radius_m, req.emission_ppm_m2
    where = f"the rooms within {req.radius_m:.0f} m of" if req.radius_m > 0 else "the room at"
    msg.reason = (
        f"CO2 rising ({req.emission_ppm_m2:.0f} ppm*m^2): sweep {where} ({req.x_m:.1f}, {req.y_m:.1f}) m "
        f"on floor {req.floor} before the detection is placed"
    )
    return msg


class DetectorCore:
    """See the module docstring."""

    def __init__(
        self,
        robot: str,
        config: DetectorConfig | None = None,
        walls: WallMap | None = None,
        rooms: RoomMap | None = None,
    ) -> None:
        self.robot = robot
        self.walls = walls
        """The robot's map walls (multi-wall path loss); ``None`` for distance alone."""
        self.config = config or DetectorConfig()
        self.config.validate()
        self.model = self.config.model()
        self.tracks: dict[str, Track] = {}
        self.trail = PoseTrail(120.0)
        if rooms is None and self.config.gas_rule in ("emission", "auto"):
            rooms = self.config.room_map()  # the map's rooms, for the emission rule's areas
        self.gas = GasDetector(self.config.gas(rooms is not None), rooms)
        self.known = {t["bssid"].lower(): KnownTransmitter(**t) for t in self.config.known_transmitters}
        self._cal_d: list[float] = []
        self._cal_rssi: list[float] = []
        self._cal_new = 0
        self._pose_ok = True
        self._surveys_sent = 0
        self._ssid = re.compile(self.config.ssid_pattern)
        self._bssid = re.compile(self.config.bssid_pattern) if self.config.bssid_pattern else None
        self.counters: dict[str, int] = {}

    def inputs(self) -> dict[str, type[Message]]:
        return {
            st.robot_key(self.robot, "pose"): PoseEstimate,
            st.robot_key(self.robot, "wifi"): WifiScan,
            st.robot_key(self.robot, "co2"): Co2Reading,
        }

    def handle(self, key: str, msg: Message) -> list[Output]:
        if isinstance(msg, PoseEstimate):
            self._on_pose(msg)
            return []
        if isinstance(msg, WifiScan):
            return self._on_scan(msg)
        if isinstance(msg, Co2Reading):
            return self._on_co2(msg)
        return []

    def _count(self, name: str) -> None:
        self.counters[name] = self.counters.get(name, 0) + 1

    def _on_pose(self, pose: PoseEstimate) -> None:
        ok = pose.status == PoseStatus.POSE_STATUS_LOCALISED or (
            self.config.use_uncertain_poses and pose.status == PoseStatus.POSE_STATUS_UNCERTAIN
        )
        self._pose_ok = ok
        if ok:
            position = np.array([pose.x_m, pose.y_m, pose.z_m])
            self.trail.add(pose.header.stamp_ns, *position, pose.floor)
            self.gas.add_pose(pose.header.stamp_ns, position, pose.floor)

    def _where(self, stamp_ns: int) -> tuple[np.ndarray, int] | None:
        if not self._pose_ok:
            self._count("skipped_pose_not_localised")
            return None
        return self.trail.at(stamp_ns, tolerance_ns=NS_PER_S)

    def _is_target(self, ssid: str, bssid: str) -> bool:
        return bool(self._ssid.match(ssid)) or bool(self._bssid and self._bssid.match(bssid))

    def _on_scan(self, scan: WifiScan) -> list[Output]:
        where = self._where(scan.header.stamp_ns)
        if where is None:
            return []
        position, floor = where
        outputs = []
        for obs in scan.observations:
            bssid = obs.bssid.lower()
            if bssid in self.known:
                self._calibration_pair(self.known[bssid], position, obs.rssi_dbm)
            if not self._is_target(obs.ssid, obs.bssid) or obs.rssi_dbm <= self.config.floor_dbm:
                continue
            track = self.tracks.get(bssid) or self._new_track(bssid, obs.ssid)
            track.laterator.add(position, floor, obs.rssi_dbm)
            if track.objects is not None:
                track.objects.add(position, floor, obs.rssi_dbm)
            out = self._maybe_emit(scan.header.stamp_ns, track)
            outputs += [out] if out is not None else []
        return outputs

    def _new_track(self, bssid: str, ssid: str) -> Track:
        objects = ObjectMap(self.model, ObjectMapConfig()) if self.config.object_map else None
        track = Track(bssid, ssid, RobustLaterator(self.model, LaterationConfig(), self.walls), objects)
        self.tracks[bssid] = track
        log.info("new track %s (%s)", bssid, ssid)
        return track

    def _calibration_pair(self, tx: KnownTransmitter, position: np.ndarray, rssi_dbm: float) -> None:
        self._cal_d.append(float(np.linalg.norm(position - np.array([tx.x_m, tx.y_m, tx.z_m]))))
        self._cal_rssi.append(float(rssi_dbm))
        self._cal_new += 1
        if self._cal_new < self.config.calibrate_every or len(self._cal_d) < 50:
            return
        self._cal_new = 0
        try:
            fit = calibrate(np.array(self._cal_d), np.array(self._cal_rssi), self.config.floor_dbm)
        except ValueError as exc:
            log.debug("calibration not yet possible: %s", exc)
            return
        self.model = fit.model
        for track in self.tracks.values():
            track.laterator.model = fit.model
            if track.objects is not None:
                track.objects.model = fit.model
        self._count("calibrations")

    def reportable(self, track: Track) -> Estimate | None:
        """The track's estimate if it is sharp enough to report, else ``None``."""
        est = track.laterator.estimate()
        if est is None or est.horizontal_sigma_m > self.config.max_report_sigma_m:
            return None
        return est

    def _maybe_emit(self, stamp_ns: int, track: Track) -> Output | None:
        est = self.reportable(track)
        if est is None:
            return self._withdraw(stamp_ns, track)
        if stamp_ns - track.last_sent_ns < self.config.emit_period_s * NS_PER_S:
            return None
        if (
            track.last_sent_m is not None
            and np.linalg.norm(est.position_m - track.last_sent_m) < self.config.emit_move_m
        ):
            return None
        track.last_sent_ns, track.last_sent_m = stamp_ns, est.position_m.copy()
        return Output("detection", detection_of(self.robot, stamp_ns, track, est))

    def _withdraw(self, stamp_ns: int, track: Track) -> Output | None:
        """A reported estimate that is no longer sharp enough (new data moved it into doubt) is
        withdrawn at the base, once: otherwise its last precise point would stay in the fleet's joint
        estimate for good. A detection with no evidence is the withdrawal."""
        if track.last_sent_m is None:
            return None
        track.last_sent_m = None
        track.last_sent_ns = -(2**62)  # a sharp estimate again is sent at once
        det = Detection(kind=DetectionKind.DETECTION_KIND_PHONE, id=track.bssid, evidence_count=0)
        det.header.stamp_ns, det.header.robot = stamp_ns, self.robot
        det.note = f"ssid={track.ssid}; withdrawn: the estimate is no longer sharp enough to report"
        return Output("detection", det)

    def _on_co2(self, reading: Co2Reading) -> list[Output]:
        if not self._pose_ok:
            return []
        moved = self.gas.add_reading(reading.header.stamp_ns, reading.co2_ppm, reading.valid)
        asked = self.gas.surveys[self._surveys_sent :]
        self._surveys_sent = len(self.gas.surveys)
        out = [Output("survey", survey_message(self.robot, req)) for req in asked]
        if moved is not None:
            out.append(Output("detection", gas_detection_of(self.robot, reading.header.stamp_ns, moved)))
        return out

    def refine(self, stamp_ns: int) -> list[Output]:
        """The full restart search of every track with data new since its last one, and its
        detection at once if it moved (or a withdrawal): the service runs this on a timer, the eval
        on sim time and before the final report, never inside a measurement's update."""
        outputs = []
        for track in self.tracks.values():
            if track.laterator.measurements == track.refined_at:
                continue
            track.refined_at = track.laterator.measurements
            track.laterator.refine()
            track.last_sent_ns = -(2**62)
            out = self._maybe_emit(stamp_ns, track)
            outputs += [out] if out is not None else []
        return outputs

    def estimates(self) -> dict[str, Estimate]:
        """Current estimate of every track (for evaluation and the final report)."""
        out = {}
        for bssid, track in self.tracks.items():
            est = track.laterator.estimate()
            if est is not None:
                out[bssid] = est
        return out
