"""The camera driver: settings and JPEG encoding, and the ``camera`` process reading a real video file
through the same ``cv2.VideoCapture`` path a camera takes, with the "camera" missing and vanishing."""

from __future__ import annotations

import itertools
import os
from pathlib import Path

import cv2
import numpy as np
import pytest

from sextant.drivers import camera
from sextant.schemas import Header
from sextant.schemas.control_pb2 import CameraExposure
from sextant.services.bus.config import ConfigError, from_table
from tests.drivers.harness import launch_driver, observer

FRAMES = 40
LEVELS = [40 + 4 * i for i in range(FRAMES)]
"""Grey level of each frame of the test video, so a decoded frame says which one it was."""


def write_video(path: Path, width: int = 640, height: int = 480, fps: float = 25.0) -> None:
    """An MJPG AVI, written beside ``path`` and renamed so that no reader sees half a file."""
    tmp = path.with_name("partial-" + path.name)
    writer = cv2.VideoWriter(str(tmp), cv2.VideoWriter.fourcc(*"MJPG"), fps, (width, height))
    assert writer.isOpened()
    for level in LEVELS:
        image = np.full((height, width, 3), level, np.uint8)
        cv2.putText(image, str(level), (20, 100), cv2.FONT_HERSHEY_SIMPLEX, 2, (255, 255, 255), 3)
        writer.write(image)
    writer.release()
    os.replace(tmp, path)


def test_encode_frame_keeps_size_and_calibration_name():
    config = from_table(camera.CameraConfig, {"intrinsics_id": "c930-640x480", "jpeg_quality": 50}, "t")
    image = np.random.default_rng(1).integers(0, 255, (480, 640, 3), np.uint8)
    msg = camera.encode_frame(image, config, stamp_ns=123)
    assert (msg.width, msg.height, msg.encoding, msg.intrinsics_id) == (640, 480, "jpeg", "c930-640x480")
    assert msg.header.stamp_ns == 123 and msg.header.frame_id == "camera"
    decoded = cv2.imdecode(np.frombuffer(msg.data, np.uint8), cv2.IMREAD_COLOR)
    assert decoded.shape == (480, 640, 3)
    better = camera.encode_frame(image, from_table(camera.CameraConfig, {"jpeg_quality": 95}, "t"), 0)
    assert len(better.data) > len(msg.data)


def test_settings_switch_auto_exposure_off_before_the_exposure_time():
    config = from_table(
        camera.CameraConfig, {"fourcc": "MJPG", "exposure_mode": "manual", "exposure": 100.0}, "t"
    )
    props = [prop for prop, _ in camera.capture_settings(config)]
    assert props[0] == cv2.CAP_PROP_FOURCC
    assert props.index(cv2.CAP_PROP_AUTO_EXPOSURE) < props.index(cv2.CAP_PROP_EXPOSURE)
    assert cv2.CAP_PROP_EXPOSURE not in [p for p, _ in camera.capture_settings(camera.CameraConfig())]


def test_device_index_from_a_string():
    assert from_table(camera.CameraConfig, {"device": "2"}, "t").source() == 2
    assert from_table(camera.CameraConfig, {"device": 1}, "t").source() == 1
    assert from_table(camera.CameraConfig, {"device": "/dev/video0"}, "t").source() == "/dev/video0"


def test_config_errors_name_the_key():
    with pytest.raises(ConfigError, match=r"exposure: needed"):
        from_table(camera.CameraConfig, {"exposure_mode": "manual"}, "x.toml [camera]")
    with pytest.raises(ConfigError, match=r"jpeg_quality: 0 is outside"):
        from_table(camera.CameraConfig, {"jpeg_quality": 0}, "x.toml [camera]")


def level_of(msg) -> int:
    image = cv2.imdecode(np.frombuffer(msg.data, np.uint8), cv2.IMREAD_GRAYSCALE)
    return int(np.median(image))


def test_driver_waits_for_the_camera_publishes_frames_and_reopens_it(procs, write_config, bus_port, tmp_path):
    video = tmp_path / "camera.avi"
    config = write_config(
        f'[camera]\ndevice = "{video}"\nfps = 50.0\nintrinsics_id = "c930-640x480"\njpeg_quality = 80\n'
        "max_read_failures = 2\nreconnect_initial_s = 0.2\nreconnect_max_s = 0.4\n"
    )
    with observer(bus_port) as obs:
        out = launch_driver(procs, "camera", config)
        # No camera yet: the driver says what it tried and keeps trying.
        out.wait_line(f"cannot open camera {video}")
        assert str(video) in obs.wait_alert("camera.unavailable").text

        write_video(video)
        frames = obs.wait_count("camera", 10, timeout_s=20)[:10]
        obs.wait_alert("camera.back")
        assert {(m.width, m.height, m.encoding, m.intrinsics_id) for m in frames} == {
            (640, 480, "jpeg", "c930-640x480")
        }
        assert all(m.header.robot == "r1" for m in frames)
        levels = [level_of(m) for m in frames]
        assert all(min(abs(level - lv) for lv in LEVELS) <= 3 for level in levels), levels
        assert levels == sorted(levels)  # frames in order
        stamps = [m.header.stamp_ns for m in frames]
        # Paced at 50 FPS on average (one late frame may be followed by a quick one under load);
        # a file read as fast as it decodes would come a millisecond apart.
        intervals = [b - a for a, b in itertools.pairwise(stamps)]
        assert sum(intervals) / len(intervals) > 15e6, intervals

        # The "camera" goes: at the end of the file reads fail, and it cannot be opened again.
        os.replace(video, tmp_path / "away.avi")
        obs.wait_alert("camera.lost")
        os.replace(tmp_path / "away.avi", video)
        obs.wait_alert("camera.back", timeout_s=15, count=2)
        obs.wait_count("camera", len(obs.messages("camera")) + 5)
        obs.wait_health(lambda h: h["frames"] >= 15, 10, "the frame counter", "camera")


def test_exposure_commands_map_onto_v4l2_exposure_and_gain():
    config = from_table(camera.CameraConfig, {"gain_min": 0, "gain_max": 255, "gain_max_factor": 16.0}, "t")
    assert camera.exposure_settings(0.010, 1.0, config) == [
        (cv2.CAP_PROP_AUTO_EXPOSURE, 1.0),
        (cv2.CAP_PROP_EXPOSURE, 100.0),  # V4L2's 100 µs steps
        (cv2.CAP_PROP_GAIN, 0.0),
    ]
    assert camera.exposure_settings(0.0, 1.0, config) == [(cv2.CAP_PROP_AUTO_EXPOSURE, 3.0)]
    settings = dict(camera.exposure_settings(0.00004, 16.0, config))
    assert settings[cv2.CAP_PROP_EXPOSURE] == 1.0 and settings[cv2.CAP_PROP_GAIN] == 255.0
    for factor in (1.0, 2.5, 7.0, 16.0):
        assert camera.gain_factor(camera.device_gain(factor, config), config) == pytest.approx(factor)
    assert camera.device_gain(100.0, config) == 255.0 and camera.device_gain(0.5, config) == 0.0
    for exposure_s, gain in ((-0.01, 1.0), (0.01, 0.0), (float("nan"), 1.0)):
        with pytest.raises(ValueError, match=r"camera_exposure: .* is not an exposure"):
            camera.exposure_settings(exposure_s, gain, config)
    with pytest.raises(ConfigError, match=r"gain_max: 10\.0 must exceed gain_min 10\.0"):
        from_table(camera.CameraConfig, {"gain_min": 10, "gain_max": 10}, "x.toml [camera]")


def test_driver_takes_exposure_commands_and_says_when_the_device_refuses(
    procs, write_config, bus_port, tmp_path
):
    """A video file goes through the same capture path as a camera but has no exposure control: the
    command is received, tried on the capture, refused, logged and counted; frames do not claim it."""
    video = tmp_path / "camera.avi"
    write_video(video)
    config = write_config(f'[camera]\ndevice = "{video}"\nfps = 25.0\n')
    with observer(bus_port) as obs:
        out = launch_driver(procs, "camera", config)
        obs.wait_count("camera", 3, timeout_s=20)
        obs.bus.publish("camera_exposure", CameraExposure(header=Header(), exposure_s=-1.0, gain=1.0), "r1")
        out.wait_line("camera_exposure: -1.0 s at gain 1.0 is not an exposure")
        command = CameraExposure(header=Header(), exposure_s=0.008, gain=2.0)
        obs.bus.publish("camera_exposure", command, "r1")
        out.wait_line("camera: exposure 8.0 ms at gain 2.00 refused by camera")
        obs.wait_health(lambda h: h["exposure_refused"] >= 2 and h["exposure_commands"] >= 1, 10, "refusals")
        assert all(m.exposure_s == 0.0 for m in obs.messages("camera"))


@pytest.mark.skipif(not Path("/dev/video0").exists(), reason="needs a V4L2 camera at /dev/video0")
def test_a_v4l2_camera_takes_the_commanded_exposure():
    config = from_table(camera.CameraConfig, {"device": "/dev/video0", "api": "v4l2"}, "t")
    cap = cv2.VideoCapture(config.source(), camera.APIS[config.api])
    try:
        assert cap.isOpened()
        for prop, value in camera.exposure_settings(0.010, 2.0, config):
            assert cap.set(prop, value), prop
        assert cap.get(cv2.CAP_PROP_EXPOSURE) == pytest.approx(100.0, abs=2.0)
    finally:
        cap.release()
