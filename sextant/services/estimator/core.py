"""The hall estimator: a fixed-lag factor graph of odometry and laser features, as a service core.

The graph, one pose per scan, is built in named steps as in gtsam's examples:

1. ``_start``: a prior on the first pose from the initial-pose request (the operator's click);
2. ``_odometry``: a between-factor from the wheel odometry since the previous scan, as uncertain as
   a differential drive's wheels make it (``factors.odometry_cov``: slip growing with the square
   root of each wheel's travel, calibration errors), heading above all;
3. ``_measurements``: a factor per wall, pillar, bearing and stick measurement of the scan (robust
   Huber kernels), each first put to a chi-square test against the predicted pose. Besides the pose,
   each factor is on the laser's range bias ``C(0)`` (walls, pillars, sticks) and on the CAD shift
   ``S(i)`` of the map entity it sees (``cad_shift_variables``): errors that are the same on every
   scan are estimated once instead of being averaged as if they were noise. Errors that repeat from scan
   to scan but belong to no variable (a far pillar's silhouette quantisation, the beam model's
   residual) are counted once per ``decorrelation_m`` of travel per entity (``ViewWeights``);
4. ``_optimise``: an incremental fixed-lag smoother update (iSAM2 underneath, bounded memory),
   then the newest pose and its marginal covariance.

Between scans the pose is published at odometry rate: the latest optimised pose composed with the
odometry since, its covariance the smoother's marginal plus the map's share (``MapErrorFloor``: the
CAD errors of the entities in view, which repeated views do not average away).
Status: localised, uncertain (position sigma over ``uncertain_sigma_m``), or lost
(sigma over ``lost_sigma_m``; no scan for ``lost_after_s``; or, for ``lost_after_s``, scans whose
features the map rejects and none it accepts: the estimate no longer fits). Scans with nothing usable in
them (a glass façade ahead, everything out of range) leave the status to the covariance, which grows
with the odometry: the robot is uncertain there, not lost, and sees the map again when it turns.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from collections.abc import Callable
from dataclasses import dataclass, field

import gtsam
import numpy as np
from google.protobuf.message import Message
from gtsam.symbol_shorthand import C, S, X

from sextant.schemas import (
    Bumpers,
    Header,
    InitialPose,
    LaserScan,
    PoseEstimate,
    PoseStatus,
    WheelOdometry,
)
from sextant.services.bus import streams as st
from sextant.services.bus.core import Output
from sextant.services.estimator import factors as fx
from sextant.services.estimator.features import (
    BearingMeasurement,
    FeatureConfig,
    FeatureExtractor,
    Measurement,
    PointMeasurement,
)
from sextant.services.estimator.globalinit import GlobalRequest, GlobalSearch, failed_result, wants_global
from sextant.services.estimator.laser import Mount, OdomTrack, relative_poses, scan_beams
from sextant.services.estimator.mapmodel import MapModel
from sextant.world.geometry import wrap_angle

log = logging.getLogger(__name__)

CHI2_GATE = {1: 10.83, 2: 13.82}  # 99.9 %
GLOBAL_INIT_VARIANCE_M2 = 100.0  # an initial pose looser than 10 m asks for global initialisation


@dataclass
class EstimatorConfig:
    """The ``[estimator]`` table."""

    map_path: str = ""
    lag_s: float = 2.0
    odom_track_m: float = 0.33
    odom_slip_m_per_sqrt_m: float = 0.002
    """Random slip of each wheel, growing with the square root of its travel (a Pioneer on concrete).

    It makes the heading the odometry's weakest part: 2 mm per sqrt(m) on each wheel of a 0.33 m
    track is 8.6 mrad per sqrt(m) of heading. A smaller figure (0.005 rad per m was used before)
    makes the smoother trust a drifting heading against the walls and bearings that would correct it.
    """
    odom_scale_sigma: float = 0.0005
    """Each wheel's remaining scale error after calibration (UMBmark), relative."""
    odom_track_sigma: float = 0.005
    """The effective track's error, relative (tyre contact width): a heading error per radian turned."""
    odom_sigma_floor_m: float = 0.0002
    uncertain_sigma_m: float = 0.03
    lost_sigma_m: float = 0.5
    lost_after_s: float = 10.0
    beam_width_model: bool = True
    motion_compensation: bool = True
    mount_x_m: float = 0.15
    mount_y_m: float = 0.0
    mount_yaw_rad: float = 0.0
    max_wall_range_m: float = 60.0
    max_pillar_range_m: float = 60.0
    icp_gate_m: float = 0.035
    """After the first ICP round, points farther than this from a pillar's surface are not the pillar."""
    robust: bool = True
    """Residual tests and robust kernels; off only to show what they prevent."""
    range_bias: bool = True
    """Estimate the laser's systematic range error (offset and angle term) as a graph variable."""
    cad_shift_variables: bool = False
    """Each map entity seen (wall feature, pillar) gets a CAD-shift variable with a 1-2 cm prior.

    It costs latency: every pillar in view (bearings to 60 m included) keeps a live shift, which makes
    the smoother's cliques dense: benchmark p99 ~120-160 ms against ~7 ms without. Without shifts
    on the far bearings only, the latency is ~22 ms but the error is back up (dev seeds 7, 8).
    Off by default so that the estimator keeps up with the scans; the eval's ``cad_shifts`` variant
    measures what it gains."""
    landmark_memory_s: float = 10.0
    """A CAD-shift variable is kept (not marginalised) this long after its entity was last seen."""
    decorrelation_m: float = 0.5
    """Errors that do not change from scan to scan (silhouette quantisation, the beam model's residual,
    the CAD error) are counted once per this much travel of the laser per map entity: a scan's
    measurement of an entity seen from almost the same place is down-weighted (0 disables).

    With the honest odometry noise and far-pillar ranges, on dev seeds 7, 8, 9 (quick eval): mean
    11.8 -> 9.3 mm, std 7.8 -> 5.7, p95 29.1 -> 19.3, max 33.2 -> 22.5. (Tried before with the old,
    too confident heading noise, it diverged along the first row of seed 1001.)"""
    decorrelation_rad: float = 0.01
    """... or per this much turn (the beam grid moves over a far pillar by a spacing per 0.5 deg).

    Tried and removed (session 6): a pillar's views counted per change of its line of sight
    (travel / range) of 17.5, 35 or 70 mrad when rarer than per ``decorrelation_m``; quick eval, dev
    seeds 7, 8, 10, 11, 13, pooled mean 10.66 -> 10.69 / 10.65 / 10.69 mm, p95 23.29 -> 23.28 /
    23.42 / 23.76, every seed within 0.5 mm: no gain."""
    min_view_weight: float = 0.02
    far_pillar_ranges: bool = True
    """A pillar with too few points for ICP (far) gives its range as well as its bearing.

    Along a row by a side wall, nothing but far pillars fixes the robot along its way; their bearings
    do so to a beam's footprint (0.1-0.4 m at 20-60 m, with errors that persist for metres), their
    ranges to a centimetre or two. Dev seeds 7, 8 (quick eval): mean 13.2 -> 9.0 and 16.6 -> 10.1 mm,
    p95 23.4 -> 17.2 and 35.7 -> 31.0 mm. Off: bearings only, as the seed (§4.2.2) did."""

    footprint_icp: bool = True
    """A pillar's ICP position beyond ``features.FOOTPRINT_ICP_MIN_RANGE_M`` is refined on each beam's
    expected first return from its footprint (``FeatureExtractor._footprint_refined``): the flat-surface
    beam-width model put pillars 10-20 m away ~5 mm near (dev seed 13, at the true pose with the true
    CAD shifts and laser bias: -5.5 +- 10.5 mm -> 0.0 +- 6.1 mm)."""
    far_ranges_bias: bool = True
    """Far-pillar ranges inform the range-bias variable (True) or only use its estimate (False).

    A far pillar's range carries its CAD error (1-2 cm) on every scan from much the same angle, and
    along a row the few pillars in view pull the bias's angle terms (dev seed 8, first row: the sin
    term at -10 mm against the device's +12 mm, y off by 10 mm). False fixes seed 8 (quick eval mean
    7.4 -> 6.3 mm) but loses seed 9 (12.3 -> 14.8); dev seeds 7, 8, 9: 9.2 -> 10.1 mm. Kept on."""
    map_error_floor: bool = True
    """Publish the pose's covariance with the map's share in it (``MapErrorFloor``): the CAD error of
    the entities in view is the same on every scan, so their repeated views do not shrink it."""
    map_memory_s: float = 10.0
    map_share: str = "scan"
    """How an entity's CAD error is weighed over its views (``ViewWeights``): "scan", with each view's
    noise (counted once per ``decorrelation_m``), or "once" for all its views.

    Measured (quick eval, dev seeds 7, 8, 10, 11, 13; "once" with ``map_share_forget_m`` 10): mean
    7.69 / 7.24 / 17.31 / 12.40 / 8.65 mm -> 10.10 / 9.29 / 17.12 / 9.87 / 7.90 (five-seed mean
    10.66 -> 10.86): across the way better on all five, along it worse on 7 and 8 (the far pillars'
    ranges, which fix the robot along its way, count less). Without forgetting 19.54 and 11.78 on 10,
    11. Once for the walls only, per scan for the pillars: 12.35 / 14.16 / 20.11 / 18.96 / 10.61
    (the walls are the good across-track information). Not the default."""
    map_share_forget_m: float = 0.0
    """With ``map_share`` "once": the views' information about an entity fades by e per this much
    travel of the laser (the odometry that ties old views to the pose now forgets); 0: never."""
    """Entities seen within this long fix the pose together (``MapErrorFloor``), each once."""
    bumper_slip: bool = True
    """While a bumper touches something the wheels may turn without the robot moving (pushing against
    a pillar, turning with a corner caught): the odometry of those steps says nothing for sure. Each
    step in contact gets its own size as uncertainty, grown as a slip that repeats on every step
    (step k of a contact: (2k - 1) delta^2, so k steps sum to (k delta)^2), not one that averages out.
    Dev seed 12 (quick eval): caught on a pillar for 100 s, odometry turned 100 deg that the robot
    never turned, nothing in view: published sigma 8 mm at a 5.5 m error without this."""

    @property
    def odometry(self) -> fx.DiffDriveOdometryNoise:
        return fx.DiffDriveOdometryNoise(
            self.odom_track_m,
            self.odom_slip_m_per_sqrt_m,
            self.odom_scale_sigma,
            self.odom_track_sigma,
            self.odom_sigma_floor_m,
        )

    def odometry_cov(self, delta: np.ndarray) -> np.ndarray:
        """The covariance of the odometry step ``delta`` (x, y, yaw in the previous pose's frame)."""
        return fx.odometry_cov(delta, self.odometry)

    def validate(self) -> None:
        for name in ("lag_s", "odom_track_m", "odom_slip_m_per_sqrt_m", "odom_sigma_floor_m"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name}: must be positive, got {getattr(self, name)}")
        for name in ("odom_scale_sigma", "odom_track_sigma"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"{name}: must be >= 0, got {getattr(self, name)}")
        if not 0 < self.uncertain_sigma_m < self.lost_sigma_m:
            raise ValueError("uncertain_sigma_m must be positive and below lost_sigma_m")
        if not self.lost_after_s > 0:
            raise ValueError("lost_after_s: must be positive")
        if self.decorrelation_m < 0 or self.decorrelation_rad <= 0:
            raise ValueError("decorrelation_m must be >= 0 and decorrelation_rad positive")
        if not self.map_memory_s > 0:
            raise ValueError(f"map_memory_s: must be positive, got {self.map_memory_s}")
        if self.map_share_forget_m < 0:
            raise ValueError(f"map_share_forget_m: must be >= 0, got {self.map_share_forget_m}")
        if self.map_share not in ("scan", "once"):
            raise ValueError(f"map_share: must be 'scan' or 'once', got {self.map_share!r}")
        if not 0 < self.min_view_weight <= 1:
            raise ValueError(f"min_view_weight: must be in (0, 1], got {self.min_view_weight}")

    def __post_init__(self) -> None:
        self.validate()

    @property
    def mount(self) -> Mount:
        return Mount(self.mount_x_m, self.mount_y_m, self.mount_yaw_rad)

    @property
    def features(self) -> FeatureConfig:
        return FeatureConfig(
            beam_width_model=self.beam_width_model,
            max_wall_range_m=self.max_wall_range_m,
            max_pillar_range_m=self.max_pillar_range_m,
            robust=self.robust,
            icp_gate_m=self.icp_gate_m,
            cad_shift_variables=self.cad_shift_variables,
            range_bias_variable=self.range_bias,
            far_pillar_ranges=self.far_pillar_ranges,
            footprint_icp=self.footprint_icp,
        )


@dataclass
class ScanReport:
    """What one scan did, for evaluation and benchmarks."""

    stamp_ns: int
    measurements: int = 0
    rejected: int = 0
    kinds: dict[str, int] = field(default_factory=dict)


@dataclass(frozen=True)
class ScanRecord:
    """One processed scan as a venue survey keeps it (``EstimatorCore.on_scan``): the odometry pose
    at the scan, the pose it was predicted at (where its features were extracted), the optimised pose,
    and the measurements that passed the residual test, before view weighting."""

    stamp_ns: int
    odom: np.ndarray
    predicted: np.ndarray
    pose: np.ndarray
    measurements: tuple[Measurement, ...]


class PoseGraph:
    """The fixed-lag smoother and the bookkeeping of keys and stamps.

    Poses older than the lag are marginalised. The laser's range bias is a random walk
    (``fx.RANGE_BIAS_WALK_M_PER_SQRT_S``): every ``fx.RANGE_BIAS_REKEY_S`` a new variable ``C(k+1)``
    takes over from ``C(k)`` through a between-factor of that process noise, and the old one is
    marginalised with the poses of its time. Its information is bounded so: one variable kept for the
    whole run collected every scan's, which repeats the same CAD errors of the same walls and pillars,
    and grew confident (sigma < 1 mm) of a value the map's errors had pulled (14 mm off, session 4).
    The walk bounds the information; it does not yet make the sigma honest (``fx`` notes). Each
    map entity's CAD shift ``S(i)`` is re-stamped while the entity was seen within
    ``landmark_memory_s``; after that the smoother marginalises it, and the entity seen again gets a
    fresh variable. ``findUnusedFactorSlots`` lets iSAM2 reuse the slots of marginalised factors.
    """

    BIAS = C(0)

    def __init__(self, lag_s: float, landmark_memory_s: float = 10.0, range_bias: bool = True) -> None:
        params = gtsam.ISAM2Params()
        params.setRelinearizeThreshold(0.01)
        params.relinearizeSkip = 1
        params.findUnusedFactorSlots = True
        self.smoother = gtsam.IncrementalFixedLagSmoother(lag_s, params)
        self.lag_s = lag_s
        self.memory_s = max(landmark_memory_s, 0.0)
        self.key = -1
        self.t0_ns: int | None = None
        self.bias = np.zeros(3)
        self.bias_key: int | None = self.BIAS if range_bias else None
        self._bias_inserted = False
        self._bias_since_s = 0.0  # when the current bias key took over
        self._bias_keys = 1
        self._shifts: dict[int, list] = {}  # entity -> [key, last seen s, last stamped s]
        self._next_shift = 0
        self._new = gtsam.Values()
        self._new_factors = gtsam.NonlinearFactorGraph()

    def time_s(self, stamp_ns: int) -> float:
        if self.t0_ns is None:
            self.t0_ns = stamp_ns
        return (stamp_ns - self.t0_ns) * 1e-9

    def shift_key(self, entity: int, t: float) -> int | None:
        """The CAD-shift variable of a map entity seen now (a new one, with its prior, if needed)."""
        if entity < 0:
            return None
        entry = self._shifts.get(entity)
        if entry is None or t - entry[2] > 0.8 * self.lag_s:
            key = S(self._next_shift)
            self._next_shift += 1
            self._new.insert(key, np.zeros(2))
            self._new_factors.add(gtsam.PriorFactorVector(key, np.zeros(2), fx.CAD_SHIFT_NOISE))
            entry = self._shifts[entity] = [key, t, t]
        entry[1] = t
        return entry[0]

    def _rekey_bias(self, t: float, values: gtsam.Values, factors: gtsam.NonlinearFactorGraph) -> None:
        """A new range-bias variable from now on, tied to the last by the random walk since it took over
        (this update's measurements are already on the last one, which stays until marginalised)."""
        assert self.bias_key is not None
        new = C(self._bias_keys)
        self._bias_keys += 1
        sigma_m = fx.RANGE_BIAS_WALK_M_PER_SQRT_S * math.sqrt(t - self._bias_since_s)
        values.insert(new, self.bias)
        walk = gtsam.noiseModel.Isotropic.Sigma(3, sigma_m)
        factors.add(gtsam.BetweenFactorVector(self.bias_key, new, np.zeros(3), walk))
        self.bias_key, self._bias_since_s = new, t

    def shift(self, entity: int, t: float) -> np.ndarray:
        """The current estimate of an entity's CAD shift (zero when it has no live variable)."""
        entry = self._shifts.get(entity)
        if entry is None or t - entry[2] > 0.8 * self.lag_s or self._new.exists(entry[0]):
            return fx.NO_SHIFT
        return np.asarray(self.smoother.calculateEstimateVector(entry[0]))

    def add(
        self, stamp_ns: int, guess: gtsam.Pose2, factors: gtsam.NonlinearFactorGraph
    ) -> tuple[gtsam.Pose2, np.ndarray]:
        t = self.time_s(stamp_ns)
        values, self._new = self._new, gtsam.Values()
        factors.push_back(self._new_factors)
        self._new_factors = gtsam.NonlinearFactorGraph()
        values.insert(X(self.key), guess)
        stamps = gtsam.FixedLagSmootherKeyTimestampMap()
        stamps.insert((X(self.key), t))
        if self.bias_key is not None:
            if not self._bias_inserted:
                values.insert(self.BIAS, self.bias)
                factors.add(gtsam.PriorFactorVector(self.BIAS, np.zeros(3), fx.RANGE_BIAS_NOISE))
                self._bias_inserted, self._bias_since_s = True, t
            elif t - self._bias_since_s >= fx.RANGE_BIAS_REKEY_S:
                self._rekey_bias(t, values, factors)
            stamps.insert((self.bias_key, t))
        for entity, entry in list(self._shifts.items()):
            if t - entry[1] <= self.memory_s and t - entry[2] <= 0.8 * self.lag_s:
                entry[2] = t
                stamps.insert((entry[0], t))
            elif t - entry[2] > self.lag_s:
                del self._shifts[entity]  # marginalised by the smoother
        self.smoother.update(factors, values, stamps)
        pose = self.smoother.calculateEstimatePose2(X(self.key))
        if self.bias_key is not None:
            self.bias = np.asarray(self.smoother.calculateEstimateVector(self.bias_key))
        return pose, np.asarray(self.smoother.marginalCovariance(X(self.key)))


class EstimatorCore:
    """The service core: odometry, scans and initial-pose requests in; poses out."""

    def __init__(self, robot: str, model: MapModel, config: EstimatorConfig | None = None) -> None:
        self.robot = robot
        self.config = config or EstimatorConfig()
        self.model = model
        self.extractor = FeatureExtractor(model, self.config.features)
        self.odom = OdomTrack()
        self._pending: list[LaserScan] = []
        self._graph: PoseGraph | None = None
        self._init: InitialPose | None = None
        self._last: tuple[int, np.ndarray, np.ndarray, np.ndarray] | None = None  # stamp, odom, pose, cov
        self._last_feature_ns: int | None = None
        self._last_scan_ns: int | None = None
        self._rejected_unmatched = 0
        """Features rejected since the last accepted one (a run of them: the estimate no longer fits)."""
        self._views = ViewWeights(
            self.config.decorrelation_m,
            self.config.decorrelation_rad,
            self.config.min_view_weight,
            self.config.map_share,
            self.config.map_memory_s,
            self.config.map_share_forget_m,
        )
        self._map_cov = np.zeros((3, 3))  # the map's share of the pose covariance (body frame)
        self._floor = MapErrorFloor(self.config.map_memory_s)
        self._seq = 0
        self._contact_ns: int | None = None  # the latest bumper contact
        self._contact_steps = 0  # scan steps of the current contact
        self._stamp_ns = 0
        self.reports: list[ScanReport] = []
        self.scans_processed = 0
        self.keep_reports = False
        self.movable_walls: np.ndarray | None = None  # per map wall line: a sliding wall (global init)
        self._global: GlobalRequest | None = None
        self._global_search: GlobalSearch | None = None
        self._global_out: list[Output] = []
        self.on_scan: Callable[[ScanRecord], None] | None = None
        """Called with every processed scan (a venue survey's log); None: nothing kept."""
        self._accepted: list[Measurement] = []

    @property
    def map_cov(self) -> np.ndarray:
        """The map's share of the published pose covariance, body frame (``MapErrorFloor``)."""
        return self._map_cov.copy()

    def inputs(self) -> dict[str, type[Message]]:
        return {
            st.robot_key(self.robot, "odom"): WheelOdometry,
            st.robot_key(self.robot, "scan"): LaserScan,
            st.robot_key(self.robot, "initial_pose"): InitialPose,
            st.robot_key(self.robot, "bumpers"): Bumpers,
        }

    def handle(self, key: str, msg: Message) -> list[Output]:
        if isinstance(msg, InitialPose):
            self.initialise(msg)
            return []
        if isinstance(msg, LaserScan):
            self._pending.append(msg)
            self._process_pending()
            out, self._global_out = self._global_out, []
            return out
        if isinstance(msg, WheelOdometry):
            self.odom.add(msg)
            self._process_pending()
            pose = self.current_pose(int(msg.header.stamp_ns))
            return [Output("pose", pose)] if pose is not None else []
        if isinstance(msg, Bumpers) and (any(msg.front) or any(msg.rear)):
            self._contact_ns = int(msg.header.stamp_ns)
        return []

    # --- initialisation
    def initialise(self, msg: InitialPose) -> None:
        """Restart the graph from an initial-pose request (covariance 3x3 row-major, or defaults)."""
        cov = (
            np.array(msg.covariance, float).reshape(3, 3)
            if len(msg.covariance) == 9
            else np.diag([0.25, 0.25, 0.03])
        )
        if wants_global(msg, cov, GLOBAL_INIT_VARIANCE_M2):
            self._start_global(msg)
            return
        self._init = InitialPose()
        self._init.CopyFrom(msg)
        del self._init.covariance[:]
        self._init.covariance.extend(cov.ravel().tolist())
        self._graph = None
        self._last = None
        self._map_cov = np.zeros((3, 3))
        self._floor = MapErrorFloor(self.config.map_memory_s)
        self._last_feature_ns = int(msg.header.stamp_ns)
        self._last_scan_ns = int(msg.header.stamp_ns)
        self._rejected_unmatched = 0

    @property
    def initialised(self) -> bool:
        return self._last is not None

    def _start_global(self, msg: InitialPose) -> None:
        """Global initialisation (module ``globalinit``) from the next scan; no pose until it answers."""
        self._init, self._graph, self._last, self._global = None, None, None, None
        try:
            if self._global_search is None:
                self._global_search = GlobalSearch(self.model, movable=self.movable_walls)
            self._global = GlobalRequest(self._global_search, msg, self.robot)
        except ValueError as e:
            log.error("global initialisation: %s", e)
            self._global_out.append(Output("global_init", failed_result(self.robot, msg, str(e))))

    def _global_scan(self, scan: LaserScan) -> None:
        assert self._global is not None
        done = self._global.add(scan, self.odom, self.config.mount)
        if done is None:
            return
        self._global = None
        result, start = done
        log.info("global initialisation: %s (%.2f s CPU)", result.reason, result.cpu_s)
        self._global_out.append(Output("global_init", result))
        if start is not None:
            self.initialise(start)

    # --- scans
    def _process_pending(self) -> None:
        while self._pending and len(self.odom):
            scan = self._pending[0]
            end_ns = scan.header.stamp_ns + (max(scan.beam_time_offset_us, default=0) * 1000)
            if self.odom.last_stamp_ns < end_ns:
                return
            self._pending.pop(0)
            if self._global is not None:
                self._global_scan(scan)
            elif self._init is not None:
                self.process_scan(scan)

    def process_scan(self, scan: LaserScan) -> ScanReport:
        stamp = int(scan.header.stamp_ns)
        self._stamp_ns = stamp
        odom_now = self.odom.at(np.array([stamp]))[0]
        factors = gtsam.NonlinearFactorGraph()
        if self._graph is None:
            pred, pred_cov = self._start(stamp, factors)
        else:
            pred, pred_cov = self._odometry(odom_now, factors)
        beams = scan_beams(scan, self.config.mount, self.odom, self.config.motion_compensation)
        report = self._measurements(beams, pred, pred_cov, factors)
        report.stamp_ns = stamp
        pose, cov = self._optimise(stamp, pred, factors)
        self._last = (stamp, odom_now, pose, cov)
        if self.on_scan is not None:
            self.on_scan(ScanRecord(stamp, odom_now, pred, pose, tuple(self._accepted)))
        self.scans_processed += 1
        self._last_scan_ns = stamp
        if report.measurements:
            self._last_feature_ns, self._rejected_unmatched = stamp, 0
        else:
            self._rejected_unmatched += report.rejected
        if self.keep_reports:
            self.reports.append(report)
        return report

    def _start(self, stamp: int, factors: gtsam.NonlinearFactorGraph) -> tuple[np.ndarray, np.ndarray]:
        """Step 1: a prior on the first pose from the request, moved by the odometry since."""
        assert self._init is not None
        self._graph = PoseGraph(self.config.lag_s, self.config.landmark_memory_s, self.config.range_bias)
        init = np.array([self._init.x_m, self._init.y_m, self._init.yaw_rad])
        if len(self.odom):
            rel = relative_poses(
                self.odom.at(np.array([self._init.header.stamp_ns]))[0], self.odom.at(np.array([stamp]))
            )[0]
            if self._init.header.stamp_ns > 0 and abs(stamp - self._init.header.stamp_ns) < 5e9:
                init = _compose(init, rel)
        cov = _to_local(np.array(self._init.covariance).reshape(3, 3), init[2])
        self._graph.key = 0
        factors.add(gtsam.PriorFactorPose2(X(0), _pose2(init), gtsam.noiseModel.Gaussian.Covariance(cov)))
        return init, cov

    def _odometry(
        self, odom_now: np.ndarray, factors: gtsam.NonlinearFactorGraph
    ) -> tuple[np.ndarray, np.ndarray]:
        """Step 2: the odometry between the previous scan and this one."""
        assert self._graph is not None and self._last is not None
        _, odom_prev, pose_prev, cov_prev = self._last
        delta = relative_poses(odom_prev, odom_now[None])[0]
        in_contact = self._in_contact(self._last[0])
        self._contact_steps = self._contact_steps + 1 if in_contact else 0
        step_cov = self._odometry_cov(delta, self._contact_steps)
        self._graph.key += 1
        k = self._graph.key
        noise = gtsam.noiseModel.Gaussian.Covariance(step_cov)
        factors.add(gtsam.BetweenFactorPose2(X(k - 1), X(k), _pose2(delta), noise))
        pred = _compose(_vec(pose_prev), delta)
        world = _propagate(cov_prev, _vec(pose_prev), delta)
        return pred, _to_local(world, pred[2]) + step_cov

    def _measurements(
        self, beams, pred: np.ndarray, pred_cov: np.ndarray, factors: gtsam.NonlinearFactorGraph
    ) -> ScanReport:
        """Step 3: a factor per feature measurement that passes the residual test."""
        assert self._graph is not None
        pos_sigma = math.sqrt(max(np.linalg.eigvalsh(pred_cov[:2, :2]).max(), 0.0))
        yaw_sigma = math.sqrt(max(pred_cov[2, 2], 0.0))
        report = ScanReport(0)
        graph = self._graph
        t = graph.time_s(self._stamp_ns)
        shifts = self.config.cad_shift_variables
        laser = _compose(pred, np.array([self.config.mount_x_m, self.config.mount_y_m, 0.0]))
        self._accepted = []
        for m in self.extractor.extract(beams, pred, pos_sigma, yaw_sigma):
            shift = graph.shift(m.feature, t) if shifts else fx.NO_SHIFT
            if self.config.robust and not _passes(m, pred, pred_cov, graph.bias, shift):
                report.rejected += 1
                continue
            self._floor.add(m, pred, t)
            self._accepted.append(m)
            m = self._views.weigh(m, laser, pred, t)
            shift_key = graph.shift_key(m.feature, t) if shifts else None
            bias_key = graph.bias_key
            if (
                bias_key is not None
                and not self.config.far_ranges_bias
                and getattr(m, "kind", "") == "pillar_rb"
            ):
                m, bias_key = _bias_corrected(m, graph.bias), None
            factors.add(m.factor(X(graph.key), bias_key, shift_key))
            report.measurements += 1
            kind = type(m).__name__.replace("Measurement", "").lower()
            kind = getattr(m, "kind", kind)
            report.kinds[kind] = report.kinds.get(kind, 0) + 1
        if self.config.map_error_floor:
            self._map_cov = self._floor.cov(t, pred[2])
        return report

    def _optimise(
        self, stamp: int, pred: np.ndarray, factors: gtsam.NonlinearFactorGraph
    ) -> tuple[np.ndarray, np.ndarray]:
        """Step 4: the smoother update, the newest pose and its marginal covariance."""
        assert self._graph is not None
        pose, cov = self._graph.add(stamp, _pose2(pred), factors)
        return _vec(pose), cov

    # --- output
    def current_pose(self, stamp_ns: int) -> PoseEstimate | None:
        """The latest optimised pose composed with the odometry since, with its covariance and status."""
        if self._last is None:
            return None
        _, odom_scan, pose, cov = self._last
        odom_now = self.odom.at(np.array([stamp_ns]))[0]
        delta = relative_poses(odom_scan, odom_now[None])[0]
        out = _compose(pose, delta)
        cov = cov + self._map_cov
        steps = self._contact_steps + 1 if self._in_contact(self._last[0]) else 0
        step_cov = self._odometry_cov(delta, steps)
        cov_now = _propagate(cov, pose, delta) + _to_world(step_cov, pose[2])
        self._seq += 1
        return PoseEstimate(
            header=Header(stamp_ns=stamp_ns, frame_id="map", robot=self.robot, seq=self._seq),
            x_m=float(out[0]),
            y_m=float(out[1]),
            yaw_rad=float(out[2]),
            covariance=cov_now.ravel().tolist(),
            status=self._status(stamp_ns, cov_now),
        )

    def _in_contact(self, since_ns: int) -> bool:
        """A bumper touched something since ``since_ns`` (``bumper_slip``)."""
        return self.config.bumper_slip and self._contact_ns is not None and self._contact_ns >= since_ns

    def _odometry_cov(self, delta: np.ndarray, contact_steps: int) -> np.ndarray:
        """The odometry step's covariance; the ``contact_steps``-th step of a bumper contact is
        uncertain by its own size, as a slip repeated on every step (``bumper_slip``)."""
        cov = self.config.odometry_cov(delta)
        if contact_steps > 0:
            cov = cov + (2 * contact_steps - 1) * np.diag(np.square(delta))
        return cov

    def _status(self, stamp_ns: int, cov: np.ndarray) -> int:
        sigma = math.sqrt(max(np.linalg.eigvalsh(cov[:2, :2]).max(), 0.0))
        last_feature = stamp_ns if self._last_feature_ns is None else self._last_feature_ns
        last_scan = stamp_ns if self._last_scan_ns is None else self._last_scan_ns
        unmatched_s = (stamp_ns - last_feature) * 1e-9 if self._rejected_unmatched else 0.0
        blind_s = (stamp_ns - last_scan) * 1e-9
        if sigma > self.config.lost_sigma_m or max(unmatched_s, blind_s) > self.config.lost_after_s:
            return PoseStatus.POSE_STATUS_LOST
        if sigma > self.config.uncertain_sigma_m:
            return PoseStatus.POSE_STATUS_UNCERTAIN
        return PoseStatus.POSE_STATUS_LOCALISED


class ViewWeights:
    """How much new information a measurement of a map entity brings, given where it was last seen from.

    Much of a feature's error is the same on consecutive scans (which beams clip a far pillar's
    silhouette, the beam model's residual on a face, the entity's CAD error): a smoother that takes
    every scan as independent averages it away and ends up confidently wrong. A measurement's
    covariance is divided by w = (laser travel / ``per_m`` + turn / ``per_rad``) since the entity's
    previous measurement, clipped to [``floor``, 1], so a stretch of travel contributes about as
    many independent measurements as it spans decorrelation lengths. ``per_m`` 0: every scan counts.

    The entity's CAD error (a shift s of covariance sigma^2 I, ``Measurement.shift_jacobian``) does
    not decorrelate with travel at all (``map_share``). "scan" divides it by w with the rest, so an
    entity in view for n decorrelation lengths (a 60 m side wall along a row) counts its CAD error
    n times and outweighs the pillars that pass by. "once" counts it once per entity: the views'
    noise (the covariance without the map share, divided by w) adds up to an information J about
    where the entity appears to be; what the views tell about the pose is then
    (J^-1 + sigma^2 I)^-1, and each view brings the increase of that, in the directions it sees
    (a pillar first seen far ahead, then abeam, brings news across when abeam). The count starts
    afresh when the entity was out of view for ``memory_s``, and J fades by e per ``forget_m`` of
    the laser's travel (0: never): the smoother's odometry ties the pose now to views taken a few
    metres back, not to those of a whole row.
    """

    def __init__(
        self,
        per_m: float,
        per_rad: float,
        floor: float,
        map_share: str = "scan",
        memory_s: float = 10.0,
        forget_m: float = 0.0,
    ) -> None:
        self.per_m, self.per_rad, self.floor = per_m, per_rad, floor
        self.map_share, self.memory_s, self.forget_m = map_share, memory_s, forget_m
        self._seen: dict[tuple[str, int], np.ndarray] = {}
        self._info: dict[tuple[str, int], tuple[Sym, float]] = {}  # entity -> (J, last seen s)
        self._moved_m = 0.0  # the laser's travel since the entity's last view (``weight``)

    def weight(self, entity: tuple[str, int], laser: np.ndarray) -> float:
        """The weight of a measurement of ``entity`` from the laser pose (x, y, yaw) now."""
        last = self._seen.get(entity)
        self._seen[entity] = laser
        self._moved_m = 0.0 if last is None else math.hypot(laser[0] - last[0], laser[1] - last[1])
        if self.per_m <= 0 or last is None:
            return 1.0
        moved = self._moved_m / self.per_m
        turned = abs(float(wrap_angle(laser[2] - last[2]))) / self.per_rad
        return float(np.clip(moved + turned, self.floor, 1.0))

    def weigh(
        self, m: Measurement, laser: np.ndarray, pose: np.ndarray | None = None, t: float = 0.0
    ) -> Measurement:
        """``m`` with its covariance for the information it adds, seen from ``laser`` at time ``t``
        (``pose``, the robot's, for its map share: ``map_share`` "once")."""
        entity = _entity(m)
        w = self.weight(entity, laser)
        if self.map_share == "once" and pose is not None:
            cov = self._once(entity, m, pose, w, t)
        elif w >= 1.0:
            return m
        else:
            cov = m.cov / w
        if isinstance(m, BearingMeasurement):
            return dataclasses.replace(m, sigma_rad=math.sqrt(float(cov[0, 0])))
        return dataclasses.replace(m, cov=cov)

    def _once(
        self, entity: tuple[str, int], m: Measurement, pose: np.ndarray, w: float, t: float
    ) -> np.ndarray:
        """The covariance of a view that counts the entity's CAD error once with all its other views.

        J and the CAD error live in the map frame (the entity's shift); each measurement kind maps
        its own frame to it. All 2 x 2 symmetric (a, b, c) in floats: this runs for every measurement.
        """
        sigma2 = fx.MAP_SIGMA_M**2
        J0, seen = self._info.get(entity, (_SYM_ZERO, -math.inf))
        if t - seen > self.memory_s:
            J0 = _SYM_ZERO
        elif self.forget_m > 0.0:  # the odometry forgets, over the way, where the views were taken
            J0 = _sym_scale(J0, math.exp(-self._moved_m / self.forget_m))
        if isinstance(m, PointMeasurement):  # its CAD shift moves it in both directions
            c, s = math.cos(pose[2]), math.sin(pose[2])
            (p, q), (_, r) = m.cov.tolist()
            noise = _sym_floor(_sym_rotate((p - sigma2, q, r - sigma2), c, s), 1e-10)
            J1 = _sym_add(J0, _sym_scale(_sym_inv(noise), w))
            news = _sym_floor(_sym_sub(_with_cad(J1, sigma2), _with_cad(J0, sigma2)), 1e-2)
            cov = np.array(_sym_matrix(_sym_rotate(_sym_inv(news), c, -s)))
        else:  # one direction h (map frame) that the CAD shift moves: a bearing, a wall's range
            h = m.shift_jacobian(pose)[0]
            hx, hy = float(h[0]), float(h[1])
            hh = hx * hx + hy * hy
            noise = max(float(m.cov[0, 0]) - sigma2 * hh, 1e-10)
            J1 = _sym_add(J0, (w * hx * hx / noise, w * hx * hy / noise, w * hy * hy / noise))
            a, b, d = _sym_sub(_with_cad(J1, sigma2), _with_cad(J0, sigma2))
            info = max((a * hx * hx + 2.0 * b * hx * hy + d * hy * hy) / (hh * hh), 1e-2)
            if isinstance(m, BearingMeasurement):
                cov = np.array([[1.0 / info]])
            else:  # what the map's error does not touch (the wall's angle) counts as a view
                cov = np.array([[1.0 / info, 0.0], [0.0, float(m.cov[1, 1]) / w]])
        self._info[entity] = (J1, t)
        return cov


Sym = tuple[float, float, float]  # a symmetric 2 x 2 matrix [[a, b], [b, c]]
_SYM_ZERO: Sym = (0.0, 0.0, 0.0)


def _sym_add(x: Sym, y: Sym) -> Sym:
    return (x[0] + y[0], x[1] + y[1], x[2] + y[2])


def _sym_sub(x: Sym, y: Sym) -> Sym:
    return (x[0] - y[0], x[1] - y[1], x[2] - y[2])


def _sym_scale(x: Sym, k: float) -> Sym:
    return (k * x[0], k * x[1], k * x[2])


def _sym_inv(x: Sym) -> Sym:
    a, b, c = x
    det = a * c - b * b
    return (c / det, -b / det, a / det)


def _sym_rotate(x: Sym, c: float, s: float) -> Sym:
    """R x R^T for the rotation R = [[c, -s], [s, c]]."""
    a, b, d = x
    return (
        c * c * a - 2.0 * c * s * b + s * s * d,
        c * s * (a - d) + (c * c - s * s) * b,
        s * s * a + 2.0 * c * s * b + c * c * d,
    )


def _sym_floor(x: Sym, floor: float) -> Sym:
    """``x`` with its eigenvalues raised to at least ``floor``."""
    a, b, d = x
    mid, half = 0.5 * (a + d), math.hypot(0.5 * (a - d), b)
    if mid - half >= floor:
        return x
    hi, lo = max(mid + half, floor), max(mid - half, floor)
    angle = 0.5 * math.atan2(2.0 * b, a - d)
    c, s = math.cos(angle), math.sin(angle)
    return (hi * c * c + lo * s * s, (hi - lo) * c * s, hi * s * s + lo * c * c)


def _sym_matrix(x: Sym) -> list[list[float]]:
    return [[x[0], x[1]], [x[1], x[2]]]


def _with_cad(J: Sym, sigma2: float) -> Sym:
    """(J^-1 + sigma2 I)^-1 without inverting J (which may be singular): J (I + sigma2 J)^-1."""
    a, b, c = J
    p, q, r = 1.0 + sigma2 * a, sigma2 * b, 1.0 + sigma2 * c
    det = p * r - q * q
    return ((a * r - b * q) / det, (b * p - a * q) / det, (c * p - b * q) / det)


class MapErrorFloor:
    """The map's share of the pose's error: what the CAD errors of the entities in view put into it.

    The smoother counts each scan's measurements as new evidence (``ViewWeights`` slows that down
    but does not stop it), so after many views of the same pillars its covariance falls below their
    CAD error, which is the same on every scan: the published covariance would be overconfident and
    the marking gate would never refuse. A pose fixed from the entities seen within ``memory_s``,
    each once (its latest view: information W = H^T C^-1 H, A = sum W), moves by
    A^-1 sum H^T C^-1 ds for their CAD shifts ds of covariance R_map each: covariance
    A^-1 (sum H^T C^-1 R_map C^-1 H) A^-1, added to the smoother's. Views are kept in map axes; a
    weak ridge stands for the odometry in directions no measurement sees (no map error there).
    """

    RIDGE = np.diag([1.0, 1.0, 100.0])  # (1 m)^-2, (1 m)^-2, (0.1 rad)^-2

    def __init__(self, memory_s: float) -> None:
        self.memory_s = memory_s
        self._views: dict[tuple[str, int], tuple[float, np.ndarray, np.ndarray]] = {}

    def add(self, m: Measurement, pose: np.ndarray, t: float) -> None:
        """One accepted measurement (its single-scan covariance, before view weighting) at time ``t``."""
        _, H = m.error(pose)
        T = _rotation3(pose[2])
        W = T @ H.T @ np.linalg.inv(m.cov)  # map axes
        self._views[_entity(m)] = (t, W @ H @ T.T, W @ m.map_cov(pose) @ W.T)

    def cov(self, t: float, yaw_rad: float) -> np.ndarray:
        """The map's share of the covariance at time ``t``, in the body frame of heading ``yaw_rad``."""
        self._views = {k: v for k, v in self._views.items() if t - v[0] <= self.memory_s}
        A, B = self.RIDGE.copy(), np.zeros((3, 3))
        for _, info, share in self._views.values():
            A += info
            B += share
        A_inv = np.linalg.inv(A)
        T = _rotation3(yaw_rad)
        out = T.T @ A_inv @ B @ A_inv @ T
        return 0.5 * (out + out.T)


def _entity(m: Measurement) -> tuple[str, int]:
    """The map entity a measurement sees (its kind and number where it has no map feature)."""
    return ("map", m.feature) if m.feature >= 0 else (type(m).__name__, getattr(m, "ident", -1))


def _rotation3(yaw_rad: float) -> np.ndarray:
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _bias_corrected(m: PointMeasurement, bias: np.ndarray) -> PointMeasurement:
    """A point measurement with the range bias's current estimate taken off (a factor without ``c``)."""
    v = m.z - m.mount_m
    u = v / max(float(np.hypot(*v)), 1e-9)
    b = float(fx.range_bias_basis(math.atan2(u[1], u[0])) @ bias)
    return dataclasses.replace(m, z=m.z - b * u)


def _passes(
    m: Measurement, pred: np.ndarray, pred_cov: np.ndarray, bias: np.ndarray, shift: np.ndarray
) -> bool:
    """Chi-square test of the measurement's innovation against the predicted pose, bias and shift."""
    e, H = m.error(pred, bias, shift)
    S = H @ pred_cov @ H.T + m.cov
    chi2 = float(e @ np.linalg.solve(S, e))
    return chi2 < CHI2_GATE[e.size]


def _to_local(world_cov: np.ndarray, yaw_rad: float) -> np.ndarray:
    """A map-frame (x, y, yaw) covariance in the body frame of a pose of heading ``yaw_rad``."""
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return R.T @ world_cov @ R


def _to_world(local_cov: np.ndarray, yaw_rad: float) -> np.ndarray:
    """A body-frame (x, y, yaw) covariance of a pose of heading ``yaw_rad`` in map axes."""
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return R @ local_cov @ R.T


def _pose2(v: np.ndarray) -> gtsam.Pose2:
    return gtsam.Pose2(float(v[0]), float(v[1]), float(v[2]))


def _vec(p: gtsam.Pose2 | np.ndarray) -> np.ndarray:
    if isinstance(p, np.ndarray):
        return p
    return np.array([p.x(), p.y(), p.theta()])


def _compose(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    c, s = math.cos(a[2]), math.sin(a[2])
    return np.array([a[0] + c * b[0] - s * b[1], a[1] + s * b[0] + c * b[1], float(wrap_angle(a[2] + b[2]))])


def _propagate(cov: np.ndarray, pose: np.ndarray, delta: np.ndarray) -> np.ndarray:
    """Covariance of pose * delta in the map frame's (x, y, yaw) when only pose is uncertain.

    gtsam's marginals are in the pose's local (body) frame; rotate them to map axes first.
    """
    c, s = math.cos(pose[2]), math.sin(pose[2])
    R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    world = R @ cov @ R.T
    dx = c * delta[0] - s * delta[1]
    dy = s * delta[0] + c * delta[1]
    J = np.array([[1.0, 0.0, -dy], [0.0, 1.0, dx], [0.0, 0.0, 1.0]])
    return J @ world @ J.T
