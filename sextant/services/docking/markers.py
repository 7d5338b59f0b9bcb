"""Fiducial-marker detection and pose, reduced to the plane as the docking seed does (``003_…`` §IV-B1).

Detection uses OpenCV's ``cv2.aruco.ArucoDetector`` with any predefined dictionary, the AprilTag
families included (``DICT_APRILTAG_16h5`` … ``DICT_APRILTAG_36h11``). Pose comes from
``cv2.solvePnPGeneric`` with ``SOLVEPNP_IPPE_SQUARE``, which returns both solutions of the planar
ambiguity with their reprojection errors, so a tracker may pick the one that agrees with its prediction.
The seed's estimate (OpenCV 4.5 ``estimatePoseSingleMarkers``: ``solvePnP`` with the default iterative
method on unrefined corners) is kept as ``legacy`` for side-by-side comparison. With the edge refit,
the planar yaw is taken from the directions of the marker's horizontal edges instead of from IPPE
(:func:`yaw_from_edges`): at the docking goal IPPE's two solutions lie a few degrees apart with
reprojection errors a hundredth of a pixel apart, and the edges' directions decide between them.

Frames: the camera optical frame (x right, y down, z forward); the marker frame of ArUco (x right, y up,
z out towards the viewer). In the plane, the camera frame ``C`` has x forward, y left; the marker frame
``D`` has x out of the marker (towards the robot), y along the marker's x axis, z up.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np

from sextant.drivers.sim.camera import CameraIntrinsics, marker_corners_m
from sextant.services.docking.edges import TRANSFERS, refine_corners
from sextant.world.geometry import Pose2, wrap_angle

CORNER_REFINEMENTS = {
    "none": cv2.aruco.CORNER_REFINE_NONE,
    "subpix": cv2.aruco.CORNER_REFINE_SUBPIX,
    "contour": cv2.aruco.CORNER_REFINE_CONTOUR,
    "apriltag": cv2.aruco.CORNER_REFINE_APRILTAG,
}
POSE_METHODS = ("ippe_square", "legacy")


@dataclass
class MarkerDetectorConfig:
    """What to look for and how.

    ``parameters`` sets any other ``cv2.aruco.DetectorParameters`` attribute by name (e.g.
    ``{"adaptiveThreshWinSizeMax": 53}``); an unknown name is an error.
    """

    dictionary: str = "DICT_4X4_50"
    marker_id: int = 0
    """The docking marker's id; ``-1`` accepts any id of the dictionary."""
    code_size_m: float = 0.15
    """Side of the black code square (the marker length of pose estimation), without the white margin."""
    corner_refinement: str = "subpix"
    """OpenCV's refinement of the detected corners (the starting point of ``edge_refinement``)."""
    edge_refinement: bool = True
    """Refit the corners from the four edges in linear light (:mod:`.edges`); off for the legacy method."""
    edge_yaw: bool = True
    """With the edge refit: take the planar yaw from the directions of the marker's horizontal edges
    (:func:`yaw_from_edges`) and of IPPE's two solutions the one nearer that yaw. At the goal it is
    3x less noisy than IPPE's yaw and has no two-fold ambiguity; IPPE's choice between its two
    solutions, a few degrees apart there, set the arrival yaw apart in two groups."""
    reprojection_ok_px: float = 0.1
    """Corner reprojection error of a clean frame; beyond it (a shadow's penumbra bends the edges)
    the edge yaw's standard deviation is scaled up in proportion."""
    transfer: str = "srgb"
    """The camera's output encoding, undone before the edge fit: ``srgb`` (web cameras) or ``linear``."""
    pose_method: str = "ippe_square"
    pixel_noise_px: float = 0.05
    """Assumed corner noise, the floor of the per-frame estimate used for the yaw's uncertainty."""
    min_marker_distance_rate: float = 0.0
    """OpenCV's ``minMarkerDistanceRate``. Its default (0.125 of the perimeter) makes the detector drop
    one of two nested candidates whose corners are close: a 3 cm white margin on a dark shutter puts
    the margin's outer contour 15 px from the code's at 2 m, and the code was dropped in most frames."""
    parameters: dict[str, float] = field(default_factory=dict)

    def validate(self) -> None:
        if not self.dictionary.startswith("DICT_") or not hasattr(cv2.aruco, self.dictionary):
            raise ValueError(f"dictionary: unknown dictionary {self.dictionary!r}")
        if self.code_size_m <= 0.0:
            raise ValueError("code_size_m: must be positive")
        if self.corner_refinement not in CORNER_REFINEMENTS:
            raise ValueError(f"corner_refinement: one of {', '.join(CORNER_REFINEMENTS)}")
        if self.transfer not in TRANSFERS:
            raise ValueError(f"transfer: one of {', '.join(TRANSFERS)}")
        if self.pixel_noise_px <= 0.0:
            raise ValueError("pixel_noise_px: must be positive")
        if self.min_marker_distance_rate < 0.0:
            raise ValueError("min_marker_distance_rate: must be >= 0")
        if self.reprojection_ok_px <= 0.0:
            raise ValueError("reprojection_ok_px: must be positive")
        if self.pose_method not in POSE_METHODS:
            raise ValueError(f"pose_method: one of {', '.join(POSE_METHODS)}")
        probe = cv2.aruco.DetectorParameters()
        for name in self.parameters:
            if not hasattr(probe, name):
                raise ValueError(f"parameters.{name}: not a cv2.aruco.DetectorParameters attribute")


@dataclass(frozen=True)
class PlanarPose:
    """A 6-DOF marker pose in the camera (``rvec``, ``tvec``) and its reduction to the plane.

    ``camera_from_marker``: the marker frame D in the planar camera frame C (x forward, y left), z, roll
    and pitch dropped as the seed does. ``reprojection_px``: RMS corner reprojection error.
    """

    rvec: np.ndarray
    tvec_m: np.ndarray
    reprojection_px: float
    camera_from_marker: Pose2
    yaw_std_rad: float
    """First-order standard deviation of the planar yaw from the corners' pixel noise."""
    planar_cov: np.ndarray
    """3×3 first-order covariance of ``camera_from_marker`` (forward m, left m, yaw rad)."""


@dataclass(frozen=True)
class MarkerObservation:
    marker_id: int
    corners_px: np.ndarray  # (4, 2) in ArUco order
    pose: PlanarPose
    alternative: PlanarPose | None  # the other IPPE solution (None for the legacy method)


def make_detector(config: MarkerDetectorConfig) -> cv2.aruco.ArucoDetector:
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = CORNER_REFINEMENTS[config.corner_refinement]
    params.minMarkerDistanceRate = config.min_marker_distance_rate
    for name, value in config.parameters.items():
        current = getattr(params, name)
        setattr(params, name, type(current)(value))
    dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, config.dictionary))
    return cv2.aruco.ArucoDetector(dictionary, params)


def planar_from_rt(rvec: np.ndarray, tvec_m: np.ndarray) -> Pose2:
    """The marker's pose in the planar camera frame: forward = optical z, left = -optical x; its heading
    is the direction of the marker's z axis (out of the marker) seen from above."""
    r, _ = cv2.Rodrigues(np.asarray(rvec, float).reshape(3))
    t = np.asarray(tvec_m, float).reshape(3)
    return Pose2(float(t[2]), float(-t[0]), math.atan2(-r[0, 2], r[2, 2]))


def rt_from_planar(pose: Pose2, height_m: float) -> np.ndarray:
    """4×4 camera-from-marker transform of a vertical marker at optical height ``height_m`` (y down)
    whose planar pose is ``pose``: the seed's reconstruction of the homogeneous matrix from a yaw."""
    c, s = math.cos(pose.yaw_rad), math.sin(pose.yaw_rad)
    z_axis = np.array([-s, 0.0, c])  # marker normal in optical coordinates
    y_axis = np.array([0.0, -1.0, 0.0])  # marker up = optical -y
    x_axis = np.cross(y_axis, z_axis)
    t = np.eye(4)
    t[:3, :3] = np.column_stack([x_axis, y_axis, z_axis])
    t[:3, 3] = (-pose.y_m, height_m, pose.x_m)
    return t


class MarkerPoseEstimator:
    """Detect markers in a grey image and estimate their poses with the configured intrinsics."""

    def __init__(self, config: MarkerDetectorConfig, intrinsics: CameraIntrinsics) -> None:
        self.config = config
        self.intrinsics = intrinsics
        self._detector = make_detector(config)
        legacy = MarkerDetectorConfig(**{**config.__dict__, "corner_refinement": "none"})
        self._legacy_detector = make_detector(legacy)
        self._object_m = marker_corners_m(config.code_size_m)
        self._k = intrinsics.camera_matrix()
        self._d = intrinsics.dist_coeffs()
        self._cells = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, config.dictionary)).markerSize + 2
        self._last_corners: np.ndarray | None = None

    def detect(self, image: np.ndarray, method: str | None = None) -> list[MarkerObservation]:
        """Every marker found (only the configured id unless it is -1), best first."""
        return self._detect(image, method or self.config.pose_method, (0, 0, image.shape[1], image.shape[0]))

    def track(self, image: np.ndarray, method: str | None = None) -> list[MarkerObservation]:
        """Like :meth:`detect`, but searching first around where the marker was in the last frame
        (a twentieth of the pixels at 2 m), then the whole frame."""
        method = method or self.config.pose_method
        if self._last_corners is not None:
            found = self._detect(image, method, _roi(self._last_corners, image.shape, 2.2))
            if found:
                self._last_corners = found[0].corners_px
                return found
        found = self.detect(image, method)
        self._last_corners = found[0].corners_px if found else None
        return found

    def _detect(
        self, image: np.ndarray, method: str, roi: tuple[int, int, int, int]
    ) -> list[MarkerObservation]:
        x0, y0, x1, y1 = roi
        detector = self._legacy_detector if method == "legacy" else self._detector
        corners, ids, _ = detector.detectMarkers(image[y0:y1, x0:x1])
        if ids is None:
            return []
        refine = method != "legacy" and self.config.edge_refinement
        out = []
        seen: set[int] = set()
        for c, marker_id in zip(corners, ids.ravel(), strict=True):
            if self.config.marker_id >= 0 and int(marker_id) != self.config.marker_id:
                continue
            if int(marker_id) in seen:
                continue  # the same marker found twice (its nested contours), the first is kept
            seen.add(int(marker_id))
            corners_px, corner_std_px = np.asarray(c, float).reshape(4, 2) + np.array([x0, y0]), None
            edge_yaw = None
            if refine:
                edges = refine_corners(image, self.config.transfer, corners_px, self._cells, self._k, self._d)
                if edges is not None:
                    corners_px, corner_std_px = edges.corners_px, edges.corner_std_px
                    if self.config.edge_yaw:
                        edge_yaw = yaw_from_edges(edges.lines, edges.angle_std_rad)
            obs = self.estimate(corners_px, int(marker_id), method, corner_std_px, edge_yaw)
            if obs is not None:
                out.append(obs)
        return sorted(out, key=lambda o: o.pose.reprojection_px)

    def estimate(
        self,
        corners_px: np.ndarray,
        marker_id: int,
        method: str,
        corner_std_px: float | None = None,
        edge_yaw: tuple[float, float] | None = None,
    ) -> MarkerObservation | None:
        """Pose from four corners; ``corner_std_px``: their noise if known (the edge fit's scatter);
        ``edge_yaw``: (yaw, std) from the edges' directions, which then replaces IPPE's yaw."""
        noise_px = max(self.config.pixel_noise_px, corner_std_px or 0.0)
        if method == "legacy":
            ok, rvec, tvec = cv2.solvePnP(self._object_m, corners_px, self._k, self._d)
            if not ok:
                return None
            pose = self._pose(rvec, tvec, corners_px, noise_px)
            return MarkerObservation(marker_id, corners_px, pose, None)
        n, rvecs, tvecs, errors = cv2.solvePnPGeneric(
            self._object_m, corners_px, self._k, self._d, flags=cv2.SOLVEPNP_IPPE_SQUARE
        )
        if n == 0:
            return None
        poses = [self._pose(rvecs[i], tvecs[i], corners_px, noise_px, float(errors[i][0])) for i in range(n)]
        if edge_yaw is not None and method == "ippe_square":
            best = min(poses, key=lambda p: yaw_distance_rad(p.camera_from_marker.yaw_rad, edge_yaw[0]))
            return MarkerObservation(marker_id, corners_px, self._with_yaw(best, *edge_yaw), None)
        return MarkerObservation(marker_id, corners_px, poses[0], poses[1] if n > 1 else None)

    def _with_yaw(self, pose: PlanarPose, yaw_rad: float, yaw_std_rad: float) -> PlanarPose:
        """``pose`` with the edge directions' yaw; its uncertainty scaled up when the corners fit the
        square worse than a clean frame's do. The translation keeps IPPE's."""
        std = yaw_std_rad * max(1.0, pose.reprojection_px / self.config.reprojection_ok_px)
        cov = pose.planar_cov.copy()
        cov[2, :] = cov[:, 2] = 0.0
        cov[2, 2] = std**2
        planar = Pose2(pose.camera_from_marker.x_m, pose.camera_from_marker.y_m, yaw_rad)
        return PlanarPose(pose.rvec, pose.tvec_m, pose.reprojection_px, planar, std, cov)

    def _pose(
        self,
        rvec: np.ndarray,
        tvec: np.ndarray,
        corners_px: np.ndarray,
        noise_px: float,
        error_px: float | None = None,
    ) -> PlanarPose:
        rvec, tvec = np.asarray(rvec, float).reshape(3), np.asarray(tvec, float).reshape(3)
        projected, jacobian = cv2.projectPoints(self._object_m, rvec, tvec, self._k, self._d)
        if error_px is None:
            error_px = float(np.sqrt(np.mean(np.sum((projected.reshape(4, 2) - corners_px) ** 2, axis=1))))
        # 8 residuals, 6 parameters: the RMS underestimates the noise by sqrt(8 / 2).
        sigma_px = max(noise_px, 2.0 * error_px)
        cov = _planar_cov(rvec, tvec, jacobian[:, :6], sigma_px)
        planar = planar_from_rt(rvec, tvec)
        return PlanarPose(rvec, tvec, error_px, planar, math.sqrt(cov[2, 2]), cov)


def _roi(corners_px: np.ndarray, shape: tuple[int, ...], grow: float) -> tuple[int, int, int, int]:
    """Pixel box (x0, y0, x1, y1) around corners grown by ``grow`` about their centre, in the image."""
    centre = corners_px.mean(axis=0)
    grown = centre + grow * (corners_px - centre)
    x0, y0 = np.floor(grown.min(axis=0)).astype(int)
    x1, y1 = np.ceil(grown.max(axis=0)).astype(int) + 1
    return max(int(x0), 0), max(int(y0), 0), min(int(x1), shape[1]), min(int(y1), shape[0])


def _planar_cov(rvec: np.ndarray, tvec: np.ndarray, jacobian: np.ndarray, sigma_px: float) -> np.ndarray:
    """Propagate isotropic corner noise through the PnP normal equations to (forward, left, yaw)."""
    try:
        cov6 = sigma_px**2 * np.linalg.inv(jacobian.T @ jacobian)
    except np.linalg.LinAlgError:
        return np.diag([1.0, 1.0, math.pi**2])
    x0 = np.concatenate([rvec, tvec])

    def planar(x: np.ndarray) -> np.ndarray:
        p = planar_from_rt(x[:3], x[3:])
        return np.array([p.x_m, p.y_m, p.yaw_rad])

    y0 = planar(x0)
    g = np.zeros((3, 6))
    for i in range(6):
        dx = np.zeros(6)
        dx[i] = 1e-6
        dy = planar(x0 + dx) - y0
        dy[2] = float(wrap_angle(dy[2]))
        g[:, i] = dy / 1e-6
    return g @ cov6 @ g.T


def yaw_distance_rad(a_rad: float, b_rad: float) -> float:
    return abs(float(wrap_angle(a_rad - b_rad)))


def observation_json(obs: MarkerObservation) -> dict:
    """A JSON-ready description of one observation (``sextant markers detect``)."""

    def pose(p: PlanarPose) -> dict:
        c = p.camera_from_marker
        return {
            "rvec": [round(float(v), 6) for v in p.rvec],
            "tvec_m": [round(float(v), 6) for v in p.tvec_m],
            "reprojection_px": round(p.reprojection_px, 4),
            "planar": {
                "x_m": round(c.x_m, 6),
                "y_m": round(c.y_m, 6),
                "yaw_deg": round(math.degrees(c.yaw_rad), 4),
            },
        }

    return {
        "id": obs.marker_id,
        "corners_px": [[round(float(x), 3), round(float(y), 3)] for x, y in obs.corners_px],
        "pose": pose(obs.pose),
        "alternative": pose(obs.alternative) if obs.alternative is not None else None,
    }


def yaw_from_edges(lines: np.ndarray, angle_std_rad: np.ndarray) -> tuple[float, float]:
    """The marker's planar yaw (as :func:`planar_from_rt` defines it) from the directions of its top
    and bottom edges, and its first-order standard deviation.

    ``lines``: the four sides (top, right, bottom, left) in normalised undistorted coordinates
    (:class:`~.edges.EdgeCorners`). The plane through the camera centre and an image line contains
    the edge in space, so the horizontal edges' direction is the cross product of their two planes'
    normals: no distance, no side lengths, and no two-fold ambiguity as IPPE's square has. An offset of
    an edge (a light gradient across it moves it sideways) does not turn it, so this yaw is free of
    the biases that move the corners."""
    corners = [_meet(lines[i - 1], lines[i]) for i in range(4)]
    points = [0.5 * (corners[0] + corners[1]), 0.5 * (corners[2] + corners[3])]
    angles = [math.atan2(-lines[i][0], lines[i][1]) for i in (0, 2)]

    def yaw(top_rad: float, bottom_rad: float) -> float:
        normals = []
        for p, phi in zip(points, (top_rad, bottom_rad), strict=True):
            n = np.array([-math.sin(phi), math.cos(phi)])
            normals.append(np.array([n[0], n[1], -float(n @ p)]))
        d = np.cross(normals[0], normals[1])
        if d[0] < 0.0:
            d = -d  # the marker's x axis points to the image's right
        return math.atan2(-d[2], -d[0])

    y0 = yaw(*angles)
    step = 1e-6
    gt = float(wrap_angle(yaw(angles[0] + step, angles[1]) - y0)) / step
    gb = float(wrap_angle(yaw(angles[0], angles[1] + step) - y0)) / step
    std = math.hypot(gt * float(angle_std_rad[0]), gb * float(angle_std_rad[2]))
    return y0, std


def _meet(l1: np.ndarray, l2: np.ndarray) -> np.ndarray:
    return np.linalg.solve(np.array([l1[:2], l2[:2]]), np.array([l1[2], l2[2]]))
