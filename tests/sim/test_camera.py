"""Rendered docking-camera frames are what OpenCV's ArUco detector and solvePnP can work with across the
seed's 7–90 lux at 1–2 m, carry the defects the seed describes (dark noise, highlights on glossy
markers, motion blur), and nothing is detected when the marker is out of view."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from sextant.drivers.sim.camera import (
    CameraIntrinsics,
    DockingCamera,
    DockingSceneConfig,
    ImagingConfig,
    Lighting,
    MarkerConfig,
    lighting_for_lux,
    marker_corners_m,
)
from sextant.world.geometry import Pose2

DICTIONARY = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50)


def detector(refine: bool = False) -> cv2.aruco.ArucoDetector:
    params = cv2.aruco.DetectorParameters()
    # As the docking service sets it (services/docking/markers.py): with OpenCV's default 0.125 the
    # white margin's outline, nested around the code, can make the detector drop the code itself.
    params.minMarkerDistanceRate = 0.0
    if refine:
        params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    return cv2.aruco.ArucoDetector(DICTIONARY, params)


def decode(frame_data: bytes) -> np.ndarray:
    image = cv2.imdecode(np.frombuffer(frame_data, np.uint8), cv2.IMREAD_GRAYSCALE)
    assert image is not None, "not a JPEG"
    return np.asarray(image)


def facing(camera: DockingCamera, distance_m: float, lateral_m: float = 0.0, yaw_rad: float = 0.0) -> Pose2:
    """Robot pose whose camera is ``distance_m`` in front of the marker (default scene: marker faces -x)."""
    mount = camera.mount
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    x = -distance_m - (c * mount.x_m - s * mount.y_m)
    y = lateral_m - (s * mount.x_m + c * mount.y_m)
    return Pose2(x, y, yaw_rad)


@pytest.fixture(scope="module")
def camera() -> DockingCamera:
    return DockingCamera(DockingSceneConfig(), np.random.default_rng(1000))


@pytest.mark.parametrize("lux", [7.0, 30.0, 70.0, 90.0])
def test_marker_detected_across_the_lux_range_at_one_to_two_metres(camera: DockingCamera, lux: float) -> None:
    camera.set_lighting(lighting_for_lux(lux))
    find = detector()
    for distance_m in (1.0, 1.5, 2.0):
        for k in range(3):
            frame = camera.measure(k, facing(camera, distance_m, lateral_m=0.03 * k, yaw_rad=0.05 * (k - 1)))
            assert (frame.encoding, frame.width, frame.height) == ("jpeg", 640, 480)
            _, ids, _ = find.detectMarkers(decode(frame.data))
            # the code, possibly twice (its outline and the margin's): the docking service keeps one
            assert ids is not None and set(ids.ravel()) == {0}, (lux, distance_m, k)


def test_pose_from_solvepnp_matches_the_rendered_truth_at_one_metre(camera: DockingCamera) -> None:
    camera.set_lighting(lighting_for_lux(30.0))
    intr = camera.intrinsics
    corners_m = marker_corners_m(camera.scene.marker.code_size_m)
    find = detector(refine=True)
    for lateral_m, yaw_rad in [(0.0, 0.0), (0.08, 0.1), (-0.1, -0.15)]:
        pose = facing(camera, 1.0, lateral_m, yaw_rad)
        corners, ids, _ = find.detectMarkers(decode(camera.measure(0, pose).data))
        assert ids is not None
        ok, rvec, tvec = cv2.solvePnP(
            corners_m, corners[0].reshape(4, 2), intr.camera_matrix(), intr.dist_coeffs(),
            flags=cv2.SOLVEPNP_IPPE_SQUARE,
        )  # fmt: skip
        truth = camera.camera_from_marker(pose)
        assert ok
        assert np.linalg.norm(tvec.ravel() - truth[:3, 3]) < 0.03
        rotation_error = cv2.Rodrigues(cv2.Rodrigues(rvec)[0].T @ truth[:3, :3])[0]
        # Raw single-marker orientation is noisy (a few degrees near frontal views): the seed fuses the
        # IMU for exactly this reason. Only gross errors (a mirrored or misplaced marker) fail here.
        assert np.degrees(np.linalg.norm(rotation_error)) < 8.0


def test_truth_corners_project_onto_the_rendered_edges(camera: DockingCamera) -> None:
    """The renderer and cv2.projectPoints agree: the code's left edge is where projection puts it."""
    camera.set_lighting(Lighting(90.0, key_fraction=0.0))
    pose = facing(camera, 1.0)
    truth = camera.camera_from_marker(pose)
    corners_px = camera.intrinsics.project(
        (truth[:3, :3] @ marker_corners_m(camera.scene.marker.code_size_m).T).T + truth[:3, 3]
    )
    lum = camera.luminance(pose)  # linear, before noise and gamma
    row = round(corners_px[:, 1].mean())
    left = corners_px[[0, 3], 0].mean()
    profile = lum[row, int(left) - 6 : int(left) + 6]
    half = (profile.max() + profile.min()) / 2.0
    i = int(np.flatnonzero(np.diff(np.sign(profile - half)))[0])
    edge = int(left) - 6 + i + (half - profile[i]) / (profile[i + 1] - profile[i])
    assert edge == pytest.approx(left, abs=0.3)


def test_not_detected_when_the_marker_is_out_of_view(camera: DockingCamera) -> None:
    camera.set_lighting(lighting_for_lux(90.0))
    find = detector()
    for pose in (
        facing(camera, 1.5, yaw_rad=math.radians(70.0)),  # turned away
        facing(camera, 1.5, lateral_m=3.0),  # off to the side
        Pose2(1.0, 0.0, 0.0),  # behind the shutter
    ):
        _, ids, _ = find.detectMarkers(decode(camera.measure(0, pose).data))
        assert ids is None or 0 not in ids.ravel()


def test_same_seed_same_frames() -> None:
    def frames(seed: int) -> list[bytes]:
        cam = DockingCamera(DockingSceneConfig(), np.random.default_rng(seed), lighting=lighting_for_lux(7.0))
        return [cam.measure(k, facing(cam, 1.2, 0.01 * k)).SerializeToString() for k in range(2)]

    assert frames(5) == frames(5)
    assert frames(5) != frames(6)


def test_dark_frames_are_dim_and_noisy(camera: DockingCamera) -> None:
    pose = facing(camera, 1.5)
    relative_noise, level = {}, {}
    for lux in (7.0, 90.0):
        camera.set_lighting(Lighting(lux, key_fraction=0.0))
        img = camera.render(pose).astype(float)
        patch = img[40:80, 140:200]  # flat shutter face, left of the marker
        level[lux] = patch.mean()
        relative_noise[lux] = np.std(patch - cv2.GaussianBlur(patch, (0, 0), 3.0)) / patch.mean()
        if lux == 7.0:
            assert camera.last_exposure is not None
            assert camera.last_exposure.gain == camera.imaging.max_gain  # out of exposure time
    assert level[7.0] < 0.7 * level[90.0]
    assert relative_noise[7.0] > 1.5 * relative_noise[90.0]


def test_glossy_marker_turns_black_white_under_a_bright_lamp() -> None:
    """The seed's reason for an anti-reflective black: laminated paper mirrors the lamp."""
    gained = {}
    for material in ("paper", "wrba"):
        scene = DockingSceneConfig(marker=MarkerConfig(material=material))
        cam = DockingCamera(scene, np.random.default_rng(7))
        pose = facing(cam, 1.0)
        truth = cam.camera_from_marker(pose)
        inner = marker_corners_m(scene.marker.code_size_m) * 0.6  # the code's bits, inside its border
        px = cam.intrinsics.project((truth[:3, :3] @ inner.T).T + truth[:3, 3])
        c0, r0 = np.floor(px.min(axis=0)).astype(int)
        c1, r1 = np.ceil(px.max(axis=0)).astype(int)
        saturated = []
        for lighting in (Lighting(90.0, key_fraction=0.0), lighting_for_lux(90.0)):  # without, with lamp
            cam.set_lighting(lighting)
            saturated.append(float(np.mean(cam.render(pose)[r0:r1, c0:c1] >= 250)))
        gained[material] = saturated[1] - saturated[0]  # pixels the lamp's reflection turned white
    assert gained["paper"] > 0.2
    assert gained["wrba"] < 0.05


def test_motion_blur_softens_edges(camera: DockingCamera) -> None:
    camera.set_lighting(lighting_for_lux(30.0))
    pose = facing(camera, 1.2)

    def sharpness(angular_radps: float) -> float:
        img = camera.render(pose, linear_mps=0.0, angular_radps=angular_radps).astype(np.float32)
        return float(np.mean(np.abs(cv2.Sobel(img[180:300, 260:380], cv2.CV_32F, 1, 0))))

    still = sharpness(0.0)
    turning = sharpness(0.8)
    assert camera.last_exposure is not None and camera.last_exposure.subframes > 1
    assert turning < 0.8 * still


def test_intrinsics_round_trip_through_the_calibration_file(tmp_path) -> None:  # type: ignore[no-untyped-def]
    intr = CameraIntrinsics()
    path = tmp_path / "cam.json"
    intr.save_json(path)
    assert CameraIntrinsics.load_json(path) == intr
    pts = np.array([[0.1, -0.05, 1.0], [-0.4, 0.3, 1.5]])
    expected, _ = cv2.projectPoints(pts, np.zeros(3), np.zeros(3), intr.camera_matrix(), intr.dist_coeffs())
    np.testing.assert_allclose(intr.project(pts), expected.reshape(-1, 2))
    path.write_text("{}")
    with pytest.raises(ValueError, match="calibration"):
        CameraIntrinsics.load_json(path)


def test_bad_configuration_is_refused_clearly() -> None:
    with pytest.raises(ValueError, match="dictionary"):
        MarkerConfig(dictionary="DICT_9X9_1")
    with pytest.raises(ValueError, match="margin"):
        MarkerConfig(margin_m=0.11)
    with pytest.raises(ValueError, match="exposure"):
        ImagingConfig(max_exposure_s=0.1)
    with pytest.raises(ValueError, match="illuminance"):
        Lighting(0.0)
