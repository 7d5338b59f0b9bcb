"""Corners from the marker's edges in linear light, the exposure metered on the marker, and what the
camera model needs for both: rendered frames through the real detector."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from sextant.drivers.sim.camera import (
    DockingCamera,
    DockingSceneConfig,
    ImagingConfig,
    lighting_for_lux,
    marker_corners_m,
)
from sextant.services.docking.edges import linear_light
from sextant.services.docking.exposure import ExposureConfig, MarkerExposure, white_level
from sextant.services.docking.markers import MarkerDetectorConfig, MarkerPoseEstimator
from sextant.services.docking.simulation import d_to_world
from sextant.world.geometry import Pose2

SHARP = ImagingConfig(max_blur_subframes=1)
POSES = [Pose2(2.2, 0.1355, math.pi + math.radians(10.0)), Pose2(1.3, 0.0355, math.pi)]


def srgb(linear: np.ndarray) -> np.ndarray:
    encoded = np.where(linear <= 0.0031308, 12.92 * linear, 1.055 * np.power(linear, 1.0 / 2.4) - 0.055)
    return np.round(255.0 * np.clip(encoded, 0.0, 1.0)).astype(np.uint8)


def corner_errors_px(camera: DockingCamera, image: np.ndarray, pose: Pose2, edges: bool) -> np.ndarray:
    estimator = MarkerPoseEstimator(MarkerDetectorConfig(edge_refinement=edges), camera.intrinsics)
    (found,) = estimator.detect(image)
    t = camera.camera_from_marker(pose)
    truth = camera.intrinsics.project((t[:3, :3] @ marker_corners_m(0.15).T).T + t[:3, 3])
    centre = truth.mean(axis=0)
    outward = (truth - centre) / np.linalg.norm(truth - centre, axis=1, keepdims=True)
    return np.sum((found.corners_px - truth) * outward, axis=1)  # > 0: the corner is found outside


@pytest.mark.parametrize("marker_pose", POSES)
def test_edge_fit_in_linear_light_removes_the_gamma_shrink(marker_pose: Pose2) -> None:
    camera = DockingCamera(DockingSceneConfig(), np.random.default_rng(3), imaging=SHARP)
    pose = d_to_world(marker_pose)
    lum = camera.luminance(pose)
    image = srgb(0.9 * lum / lum.max())  # a gamma-encoded frame without sensor noise
    subpix = corner_errors_px(camera, image, pose, edges=False)
    edges = corner_errors_px(camera, image, pose, edges=True)
    assert subpix.mean() < -0.2, subpix  # the corners of the black square move inward
    assert np.abs(edges).max() < 0.08, edges


def test_linear_light_decodes_srgb_and_rejects_other_images() -> None:
    levels = np.array([[0, 128, 255]], np.uint8)
    assert linear_light(levels, "srgb")[0] == pytest.approx([0.0, 0.2158605, 1.0], abs=1e-6)
    assert linear_light(levels, "linear")[0] == pytest.approx([0.0, 128 / 255, 1.0])
    with pytest.raises(ValueError, match="transfer"):
        linear_light(levels, "gamma22")
    with pytest.raises(ValueError, match="8-bit"):
        linear_light(levels.astype(np.float32), "srgb")


def test_metering_on_the_marker_unclips_its_white_and_the_range_bias_goes() -> None:
    camera = DockingCamera(
        DockingSceneConfig(), np.random.default_rng(4), imaging=SHARP, lighting=lighting_for_lux(76.0)
    )
    estimator = MarkerPoseEstimator(MarkerDetectorConfig(), camera.intrinsics)
    metering = MarkerExposure(ExposureConfig())
    pose = d_to_world(POSES[1])
    truth_m = camera.camera_from_marker(pose)[2, 3]
    first = camera.render(pose)
    (found,) = estimator.detect(first)
    clipped_range_m = found.pose.tvec_m[2]
    assert white_level(first, found.corners_px)[1], "auto exposure on the whole frame clips the white"
    for _ in range(6):
        image = camera.render(pose)
        (found,) = estimator.detect(image)
        e = camera.last_exposure
        assert e is not None
        wanted = metering.next_exposure(image, found.corners_px, e.exposure_s, e.gain)
        if wanted is not None:
            camera.set_exposure(*wanted)
    level, clipped = white_level(image, found.corners_px)
    assert not clipped and 150 < level < 240, level
    assert abs(found.pose.tvec_m[2] / truth_m - 1.0) < 0.002
    assert clipped_range_m / truth_m - 1.0 > 0.004, "the clipped frame read long: the test must see it"


def test_camera_takes_a_manual_exposure_and_reports_it_in_the_frame() -> None:
    camera = DockingCamera(DockingSceneConfig(), np.random.default_rng(5), imaging=SHARP)
    camera.set_exposure(0.004, 2.0)
    frame = camera.measure(1, d_to_world(POSES[0]))
    assert frame.exposure_s == pytest.approx(0.004) and frame.gain == pytest.approx(2.0)
    camera.set_exposure(5.0, 100.0)  # clamped to the sensor's limits
    frame = camera.measure(2, d_to_world(POSES[0]))
    assert frame.exposure_s == pytest.approx(SHARP.max_exposure_s) and frame.gain == SHARP.max_gain
    with pytest.raises(ValueError, match="exposure"):
        camera.set_exposure(-1.0)


def test_the_marker_on_a_dark_shutter_is_found_despite_its_nested_margin_contour() -> None:
    camera = DockingCamera(
        DockingSceneConfig(), np.random.default_rng(3), imaging=SHARP, lighting=lighting_for_lux(50.0)
    )
    image = camera.render(d_to_world(POSES[0]))
    found = MarkerPoseEstimator(MarkerDetectorConfig(), camera.intrinsics).detect(image)
    assert [o.marker_id for o in found] == [0]
    opencv_default = MarkerDetectorConfig(min_marker_distance_rate=0.125)
    params = cv2.aruco.DetectorParameters()
    assert opencv_default.min_marker_distance_rate == pytest.approx(params.minMarkerDistanceRate)
