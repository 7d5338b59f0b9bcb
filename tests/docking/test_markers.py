"""Marker detection and pose on rendered docking frames, AprilTag families, and ``sextant markers detect``."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from sextant.drivers.sim.camera import (
    CameraIntrinsics,
    DockingCamera,
    DockingSceneConfig,
    ImagingConfig,
    lighting_for_lux,
)
from sextant.services.docking.markers import MarkerDetectorConfig, MarkerPoseEstimator, planar_from_rt
from sextant.services.docking.simulation import d_to_world
from sextant.world.geometry import Pose2, wrap_angle

from .render import project_plane


def truth_planar(camera: DockingCamera, pose: Pose2) -> Pose2:
    t = camera.camera_from_marker(pose)
    return planar_from_rt(cv2.Rodrigues(t[:3, :3])[0], t[:3, 3])


@pytest.mark.parametrize(("lux", "max_yaw_deg"), [(7.0, 10.0), (90.0, 2.0)])
def test_pose_of_a_rendered_marker_at_the_docking_goal(lux: float, max_yaw_deg: float) -> None:
    camera = DockingCamera(
        DockingSceneConfig(), np.random.default_rng(1001), imaging=ImagingConfig(max_blur_subframes=1)
    )
    camera.set_lighting(lighting_for_lux(lux))
    estimator = MarkerPoseEstimator(MarkerDetectorConfig(), camera.intrinsics)
    pose = d_to_world(Pose2(1.3, 0.04, math.pi + 0.05))
    truth = truth_planar(camera, pose)
    errors = []
    for _ in range(5):
        found = estimator.detect(camera.render(pose))
        assert len(found) == 1 and found[0].marker_id == 0
        p = found[0].pose.camera_from_marker
        # Seen almost square on, IPPE's two solutions are both plausible: the tracker takes the one its
        # prediction supports, so the nearer one is what counts here.
        candidates = [found[0].pose, found[0].alternative]
        yaw = min(
            abs(float(wrap_angle(c.camera_from_marker.yaw_rad - truth.yaw_rad))) for c in candidates if c
        )
        errors.append((p.x_m - truth.x_m, p.y_m - truth.y_m, yaw))
    e = np.abs(np.array(errors)).max(axis=0)
    # Auto exposure on the whole frame clips the white from ~30 lux: the range then reads up to ~2 %
    # long (the docking core meters on the marker instead; test_edges_and_exposure).
    assert e[0] < 0.025 and e[1] < 0.005 and math.degrees(e[2]) < max_yaw_deg, e


def test_the_legacy_estimate_is_kept_for_comparison() -> None:
    camera = DockingCamera(
        DockingSceneConfig(), np.random.default_rng(1002), imaging=ImagingConfig(max_blur_subframes=1)
    )
    estimator = MarkerPoseEstimator(MarkerDetectorConfig(), camera.intrinsics)
    image = camera.render(d_to_world(Pose2(1.6, 0.0, math.pi)))
    legacy, ippe = estimator.detect(image, "legacy"), estimator.detect(image)
    corners_only = MarkerPoseEstimator(MarkerDetectorConfig(edge_yaw=False), camera.intrinsics).detect(image)
    assert legacy and ippe and corners_only and legacy[0].alternative is None
    assert corners_only[0].alternative is not None, "IPPE's two solutions, without the edge yaw"
    assert ippe[0].alternative is None, "the edge yaw has chosen between IPPE's solutions"
    assert abs(legacy[0].pose.camera_from_marker.x_m - ippe[0].pose.camera_from_marker.x_m) < 0.05


def tag_image(dictionary: str, marker_id: int, side_m: float, distance_m: float) -> np.ndarray:
    d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, dictionary))
    px = 200
    code = cv2.aruco.generateImageMarker(d, marker_id, px)
    margin = px // 4
    texture = np.pad(code, margin, constant_values=255)
    texel = side_m / px
    centre = (px / 2 + margin) * texel
    rvec = np.array([0.0, 0.2, 0.0])  # texture rows down the image, turned a little
    r, _ = cv2.Rodrigues(rvec)
    tvec = np.array([0.05, 0.0, distance_m]) - r @ np.array([centre, centre, 0.0])
    return project_plane(texture, texel, rvec, tvec, CameraIntrinsics())


def test_apriltag_families_are_detected() -> None:
    image = tag_image("DICT_APRILTAG_36h11", 7, 0.15, 1.0)
    estimator = MarkerPoseEstimator(
        MarkerDetectorConfig(dictionary="DICT_APRILTAG_36h11", marker_id=-1), CameraIntrinsics()
    )
    found = estimator.detect(image)
    assert [o.marker_id for o in found] == [7]
    assert found[0].pose.camera_from_marker.x_m == pytest.approx(1.0, abs=0.03)


def test_markers_detect_prints_json(tmp_path: Path) -> None:
    path = tmp_path / "tag.png"
    cv2.imwrite(str(path), tag_image("DICT_4X4_50", 3, 0.15, 1.2))
    calib = tmp_path / "calib.json"
    CameraIntrinsics().save_json(calib)
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "sextant",
            "markers",
            "detect",
            str(path),
            "--calib",
            str(calib),
            "--dict",
            "DICT_4X4_50",
            "--size-m",
            "0.15",
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    (marker,) = out["images"][0]["markers"]
    assert marker["id"] == 3 and len(marker["corners_px"]) == 4
    assert marker["pose"]["planar"]["x_m"] == pytest.approx(1.2, abs=0.03)
    bad = subprocess.run(
        [
            sys.executable,
            "-m",
            "sextant",
            "markers",
            "detect",
            str(path),
            "--dict",
            "DICT_NOPE",
            "--size-m",
            "0.15",
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert bad.returncode == 2 and "dictionary" in bad.stderr
