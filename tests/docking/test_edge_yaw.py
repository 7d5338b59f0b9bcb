"""The marker's yaw from the directions of its edges, and the light flattened before the edge fit:
exact lines, then rendered frames through the real detector at the docking goal."""

from __future__ import annotations

import math

import cv2
import numpy as np

from sextant.drivers.sim.camera import (
    DockingCamera,
    DockingSceneConfig,
    ImagingConfig,
    Lighting,
    Shadow,
    marker_corners_m,
)
from sextant.services.docking.edges import linear_light, refine_corners
from sextant.services.docking.exposure import ExposureConfig, MarkerExposure
from sextant.services.docking.markers import (
    MarkerDetectorConfig,
    MarkerPoseEstimator,
    planar_from_rt,
    yaw_from_edges,
)
from sextant.services.docking.simulation import d_to_world
from sextant.world.geometry import Pose2, wrap_angle

SHARP = ImagingConfig(max_blur_subframes=1)
GOAL = Pose2(1.3, 0.0155, math.pi - math.radians(1.0))  # robot base in the marker frame D
SHADOWED = Lighting(50.0, 0.5, (0.6, 1.5, 1.5), Shadow())


def truth_yaw_rad(camera: DockingCamera, pose: Pose2) -> float:
    t = camera.camera_from_marker(pose)
    return planar_from_rt(cv2.Rodrigues(t[:3, :3])[0], t[:3, 3]).yaw_rad


def line_through(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    d = (q - p) / np.linalg.norm(q - p)
    n = np.array([d[1], -d[0]])
    return np.array([n[0], n[1], float(n @ p)])


def test_yaw_from_exact_edges_is_the_marker_yaw() -> None:
    camera = DockingCamera(DockingSceneConfig(), np.random.default_rng(1))
    for marker_pose in (GOAL, Pose2(2.2, 0.1355, math.pi + math.radians(10.0))):
        pose = d_to_world(marker_pose)
        t = camera.camera_from_marker(pose)
        cam = (t[:3, :3] @ marker_corners_m(0.15).T).T + t[:3, 3]
        corners = cam[:, :2] / cam[:, 2:]  # normalised, undistorted: top-left, top-right, ...
        lines = np.array([line_through(corners[i], corners[(i + 1) % 4]) for i in range(4)])
        yaw, std = yaw_from_edges(lines, np.full(4, 1e-4))
        assert abs(float(wrap_angle(yaw - truth_yaw_rad(camera, pose)))) < 1e-9
        assert 0.0 < std < math.radians(2.0)


def metered_frames(lighting: Lighting, seed: int, count: int) -> tuple[DockingCamera, list[np.ndarray]]:
    """Frames at the goal with the exposure metered on the marker, as the docking core does."""
    rng = np.random.default_rng(seed)
    camera = DockingCamera(DockingSceneConfig(), rng, imaging=SHARP, lighting=lighting)
    estimator = MarkerPoseEstimator(MarkerDetectorConfig(), camera.intrinsics)
    metering = MarkerExposure(ExposureConfig())
    frames = []
    for k in range(6 + count):
        image = camera.render(d_to_world(GOAL))
        (found,) = estimator.detect(image)
        e = camera.last_exposure
        assert e is not None
        wanted = metering.next_exposure(image, found.corners_px, e.exposure_s, e.gain)
        if wanted is not None:
            camera.set_exposure(*wanted)
        if k >= 6:
            frames.append(image)
    return camera, frames


def yaw_errors_deg(
    camera: DockingCamera, frames: list[np.ndarray], config: MarkerDetectorConfig
) -> np.ndarray:
    estimator = MarkerPoseEstimator(config, camera.intrinsics)
    truth = truth_yaw_rad(camera, d_to_world(GOAL))
    errors = []
    for image in frames:
        (found,) = estimator.detect(image)
        errors.append(math.degrees(float(wrap_angle(found.pose.camera_from_marker.yaw_rad - truth))))
    return np.array(errors)


def test_at_the_goal_the_edge_yaw_beats_the_corners_and_has_one_mode() -> None:
    camera, frames = metered_frames(Lighting(40.0), seed=11, count=8)
    edges = yaw_errors_deg(camera, frames, MarkerDetectorConfig())
    corners = yaw_errors_deg(camera, frames, MarkerDetectorConfig(edge_yaw=False))
    assert np.abs(edges).max() < 2.0, edges
    assert np.sqrt(np.mean(edges**2)) < 0.6 * np.sqrt(np.mean(corners**2)), (edges, corners)


def test_a_shadow_across_the_marker_no_longer_turns_its_edges_by_degrees() -> None:
    camera = DockingCamera(DockingSceneConfig(), np.random.default_rng(3), imaging=SHARP, lighting=SHADOWED)
    pose = d_to_world(GOAL)
    lum = camera.luminance(pose)
    linear = np.clip(0.9 * lum / lum.max(), 0.0, 1.0)
    encoded = np.where(linear <= 0.0031308, 12.92 * linear, 1.055 * linear ** (1 / 2.4) - 0.055)
    image = np.round(255.0 * encoded).astype(np.uint8)  # a gamma-encoded frame without sensor noise
    assert float(np.max(np.abs(linear_light(image, "srgb") - linear))) < 0.01
    (found,) = MarkerPoseEstimator(MarkerDetectorConfig(), camera.intrinsics).detect(image)
    k, d = camera.intrinsics.camera_matrix(), camera.intrinsics.dist_coeffs()
    edges = refine_corners(image, "srgb", found.corners_px, 6, k, d)
    assert edges is not None
    yaw, _ = yaw_from_edges(edges.lines, edges.angle_std_rad)
    error_deg = math.degrees(abs(float(wrap_angle(yaw - truth_yaw_rad(camera, pose)))))
    # The area rule's lines read 6 degrees off here, and 2.5 with the light divided out first.
    assert error_deg < 1.0, error_deg
