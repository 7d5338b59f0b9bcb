"""Cameras through OpenCV capture: settings, JPEG encoding and the ``camera`` driver.

The docking robot (seed `003_…`) captures 640×480 at 25–30 FPS from a USB web camera (Logitech
C930). Any source ``cv2.VideoCapture`` opens works: a device index (``0``), a device path
(``/dev/video0``), a video file, or a stream URL (``rtsp://…``). The driver asks for the configured
resolution, frame rate, pixel format and exposure, reads back what the device granted (a camera
is free to refuse; a mismatch is logged once per connection), and publishes each frame as JPEG in a
``CameraFrame`` whose ``intrinsics_id`` names the calibration that goes with the camera.

Exposure: ``exposure_mode = "manual"`` switches auto exposure off and sets ``exposure`` in the
backend's unit (V4L2: 100 µs steps, so 100 is 10 ms); ``"auto"`` switches it on; ``"leave"`` keeps
whatever the camera has. The values written to ``CAP_PROP_AUTO_EXPOSURE`` are V4L2's menu values
(1 manual, 3 aperture priority), which is what OpenCV's V4L2 backend passes through.

``camera_exposure`` commands (``CameraExposure``: seconds and an analogue gain factor, from the docking
core's metering on the marker) are applied as the simulated camera applies them: auto exposure off,
``CAP_PROP_EXPOSURE`` = seconds / ``exposure_unit_s``, ``CAP_PROP_GAIN`` mapped linearly from the
factor (1 … ``gain_max_factor``) onto the device's range (``gain_min`` … ``gain_max``); 0 s hands the
exposure back to the camera's auto exposure. Frames then say how they were exposed (``exposure_s``,
``gain``), which the metering scales from. A command the device refuses is logged and counted, and
the frames keep saying what the device has.

A camera that vanishes (USB unplugged, stream down, end of a file) makes ``read()`` fail; after
``max_read_failures`` failures in a row the driver releases it, raises an alert and reopens it with
back-off. Frames are stamped when ``read()`` returns them; a real camera delivers at its own rate,
and a file is paced at ``fps`` so that it plays like a camera.

The encoding and settings are pure functions; :func:`run` is the process.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal

import cv2
import numpy as np
from google.protobuf.message import Message

from sextant.drivers.device import DeviceEvents
from sextant.drivers.link import Backoff
from sextant.schemas import CameraFrame, Header

if TYPE_CHECKING:
    from sextant.services.bus.shell import ServiceContext

log = logging.getLogger(__name__)

APIS = {"any": cv2.CAP_ANY, "v4l2": cv2.CAP_V4L2, "ffmpeg": cv2.CAP_FFMPEG, "gstreamer": cv2.CAP_GSTREAMER}
V4L2_AUTO_EXPOSURE = {"manual": 1.0, "auto": 3.0}

# --- settings and encoding ----------------------------------------------------------------------


@dataclass
class CameraConfig:
    """The ``[camera]`` table."""

    device: int | str = 0
    """Device index, device path, video file or URL."""
    api: Literal["any", "v4l2", "ffmpeg", "gstreamer"] = "any"
    width_px: int = 640
    height_px: int = 480
    fps: float = 25.0
    fourcc: str = ""
    """Pixel format to ask for, e.g. "MJPG" (USB 2 cameras need it for high resolutions); "" leaves it."""
    exposure_mode: Literal["leave", "auto", "manual"] = "leave"
    exposure: float | None = None
    gain: float | None = None
    jpeg_quality: int = 90
    intrinsics_id: str = ""
    """Name of the calibration file these frames go with."""
    frame_id: str = "camera"
    max_read_failures: int = 5
    reconnect_initial_s: float = 0.5
    reconnect_max_s: float = 10.0
    exposure_unit_s: float = 0.0001
    """Seconds per unit of ``CAP_PROP_EXPOSURE`` (V4L2's ``exposure_time_absolute``: 100 µs)."""
    gain_min: float = 0.0
    gain_max: float = 255.0
    """The device's ``CAP_PROP_GAIN`` range (``v4l2-ctl --list-ctrls`` shows it; a C930 has 0-255)."""
    gain_max_factor: float = 16.0
    """Analogue gain factor at ``gain_max`` (``gain_min`` is a factor of 1)."""

    def source(self) -> int | str:
        """What ``cv2.VideoCapture`` opens: "2" in a TOML string is index 2, as ``cv2`` tools take it."""
        if isinstance(self.device, str) and self.device.isdigit():
            return int(self.device)
        return self.device

    def validate(self) -> None:
        if self.width_px <= 0 or self.height_px <= 0:
            raise ValueError(f"width_px/height_px: {self.width_px}x{self.height_px} is not a resolution")
        if self.fps <= 0:
            raise ValueError("fps: must be positive")
        if not 1 <= self.jpeg_quality <= 100:
            raise ValueError(f"jpeg_quality: {self.jpeg_quality} is outside 1-100")
        if self.fourcc and len(self.fourcc) != 4:
            raise ValueError(f"fourcc: {self.fourcc!r} is not four characters")
        if self.exposure_mode == "manual" and self.exposure is None:
            raise ValueError("exposure: needed when exposure_mode is manual")
        if self.max_read_failures < 1:
            raise ValueError("max_read_failures: must be at least 1")
        if not 0 < self.reconnect_initial_s <= self.reconnect_max_s:
            raise ValueError("reconnect_initial_s: must be positive and at most reconnect_max_s")
        if self.exposure_unit_s <= 0:
            raise ValueError("exposure_unit_s: must be positive")
        if self.gain_max <= self.gain_min:
            raise ValueError(f"gain_max: {self.gain_max} must exceed gain_min {self.gain_min}")
        if self.gain_max_factor <= 1.0:
            raise ValueError("gain_max_factor: must exceed 1")


def capture_settings(config: CameraConfig) -> list[tuple[int, float]]:
    """The (property, value) pairs to set on a freshly opened capture, in order.

    The pixel format goes first: some drivers reset the size when it changes. Auto exposure goes off
    before the exposure time is written, or the camera ignores it.
    """
    settings: list[tuple[int, float]] = []
    if config.fourcc:
        settings.append((cv2.CAP_PROP_FOURCC, float(cv2.VideoWriter.fourcc(*config.fourcc))))
    settings += [
        (cv2.CAP_PROP_FRAME_WIDTH, float(config.width_px)),
        (cv2.CAP_PROP_FRAME_HEIGHT, float(config.height_px)),
        (cv2.CAP_PROP_FPS, float(config.fps)),
    ]
    if config.exposure_mode != "leave":
        settings.append((cv2.CAP_PROP_AUTO_EXPOSURE, V4L2_AUTO_EXPOSURE[config.exposure_mode]))
    if config.exposure_mode == "manual" and config.exposure is not None:
        settings.append((cv2.CAP_PROP_EXPOSURE, float(config.exposure)))
    if config.gain is not None:
        settings.append((cv2.CAP_PROP_GAIN, float(config.gain)))
    return settings


def device_gain(factor: float, config: CameraConfig) -> float:
    """The device's ``CAP_PROP_GAIN`` value for an analogue gain factor (clamped to its range)."""
    fraction = (factor - 1.0) / (config.gain_max_factor - 1.0)
    return config.gain_min + min(max(fraction, 0.0), 1.0) * (config.gain_max - config.gain_min)


def gain_factor(value: float, config: CameraConfig) -> float:
    """The analogue gain factor of a device ``CAP_PROP_GAIN`` value: the inverse of :func:`device_gain`."""
    fraction = (value - config.gain_min) / (config.gain_max - config.gain_min)
    return 1.0 + min(max(fraction, 0.0), 1.0) * (config.gain_max_factor - 1.0)


def exposure_settings(exposure_s: float, gain: float, config: CameraConfig) -> list[tuple[int, float]]:
    """The (property, value) pairs that apply a ``CameraExposure`` command, in order: auto exposure
    off before the time is written (or the camera ignores it); 0 s turns auto exposure back on."""
    if not (exposure_s >= 0.0 and gain > 0.0):  # also false for NaN
        raise ValueError(f"camera_exposure: {exposure_s} s at gain {gain} is not an exposure")
    if exposure_s == 0.0:
        return [(cv2.CAP_PROP_AUTO_EXPOSURE, V4L2_AUTO_EXPOSURE["auto"])]
    return [
        (cv2.CAP_PROP_AUTO_EXPOSURE, V4L2_AUTO_EXPOSURE["manual"]),
        (cv2.CAP_PROP_EXPOSURE, float(max(round(exposure_s / config.exposure_unit_s), 1))),
        (cv2.CAP_PROP_GAIN, float(round(device_gain(gain, config)))),
    ]


def encode_frame(image: np.ndarray, config: CameraConfig, stamp_ns: int) -> CameraFrame:
    """The published message of one captured image (BGR or grey)."""
    ok, jpeg = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, config.jpeg_quality])
    if not ok:
        raise ValueError(f"JPEG encoding failed for an image of shape {image.shape}")
    height, width = image.shape[:2]
    return CameraFrame(
        header=Header(stamp_ns=stamp_ns, frame_id=config.frame_id),
        encoding="jpeg",
        data=jpeg.tobytes(),
        width=width,
        height=height,
        intrinsics_id=config.intrinsics_id,
    )


def describe(config: CameraConfig) -> str:
    source = config.source()
    return f"camera index {source}" if isinstance(source, int) else f"camera {source}"


# --- the driver ---------------------------------------------------------------------------------


class CameraGone(Exception):
    """The capture cannot be opened, or stopped delivering frames."""


CAMERA_COUNTERS = {
    "frames": 0.0,
    "read_failures": 0.0,
    "encode_failures": 0.0,
    "fps_measured": 0.0,
    "exposure_commands": 0.0,
    "exposure_refused": 0.0,
}


class CameraDriver:
    def __init__(
        self,
        config: CameraConfig,
        events: DeviceEvents,
        publish: Callable[[CameraFrame], None],
        now_ns: Callable[[], int],
    ) -> None:
        self.config = config
        self.events = events
        self.publish = publish
        self.now_ns = now_ns
        self.counters = events.ctx.counters
        self.capture: cv2.VideoCapture | None = None
        self.exposure: tuple[float, float] | None = None
        """(seconds, gain factor) the frames were exposed with, when known (manual exposure)."""
        self._pending: tuple[float, float] | None = None
        self._lock = threading.Lock()

    def on_exposure(self, _key: str, msg: Message) -> None:
        """A ``camera_exposure`` command: checked now, applied by the capture loop before its next read
        (the capture is not touched from the bus's thread)."""
        exposure_s, gain = float(msg.exposure_s), float(msg.gain)
        try:
            exposure_settings(exposure_s, gain, self.config)
        except ValueError as exc:
            self.counters["exposure_refused"] += 1
            log.warning("camera: %s", exc)
            return
        with self._lock:
            self._pending = (exposure_s, gain)

    def apply_pending_exposure(self) -> None:
        with self._lock:
            pending, self._pending = self._pending, None
        if pending is None or self.capture is None:
            return
        self.counters["exposure_commands"] += 1
        settings = exposure_settings(*pending, self.config)
        refused = [prop for prop, value in settings if not self.capture.set(prop, value)]
        if refused:
            self.counters["exposure_refused"] += 1
            log.warning(
                "camera: exposure %.1f ms at gain %.2f refused by %s (properties %s)",
                pending[0] * 1e3,
                pending[1],
                describe(self.config),
                ", ".join(str(p) for p in refused),
            )
            return
        if pending[0] == 0.0:
            self.exposure = None
            return
        self.exposure = self._read_back(*pending)

    def _read_back(self, exposure_s: float, gain: float | None) -> tuple[float, float]:
        """What the device holds now (it may round to its own steps); what was asked for where it
        does not say."""
        assert self.capture is not None
        granted = self.capture.get(cv2.CAP_PROP_EXPOSURE)
        held_gain = self.capture.get(cv2.CAP_PROP_GAIN)
        if granted > 0:
            exposure_s = granted * self.config.exposure_unit_s
        if gain is None or held_gain > 0:
            gain = gain_factor(held_gain, self.config)
        return exposure_s, gain

    def open(self) -> str:
        cap = cv2.VideoCapture(self.config.source(), APIS[self.config.api])
        if not cap.isOpened():
            cap.release()
            raise CameraGone(f"cannot open {describe(self.config)}")
        for prop, value in capture_settings(self.config):
            cap.set(prop, value)
        self.capture = cap
        self.exposure = None
        if self.config.exposure_mode == "manual" and self.config.exposure is not None:
            self.exposure = self._read_back(self.config.exposure * self.config.exposure_unit_s, None)
        granted = (
            cap.get(cv2.CAP_PROP_FRAME_WIDTH),
            cap.get(cv2.CAP_PROP_FRAME_HEIGHT),
            cap.get(cv2.CAP_PROP_FPS),
        )
        wanted = (self.config.width_px, self.config.height_px, self.config.fps)
        if [round(v) for v in granted] != [round(v) for v in wanted]:
            log.warning("camera: asked for %dx%d at %.0f FPS, got %.0fx%.0f at %.0f FPS", *wanted, *granted)
        return f"opened {describe(self.config)} ({cap.getBackendName()}, {granted[0]:.0f}x{granted[1]:.0f})"

    def stream(self, stop_is_set: Callable[[], bool]) -> None:
        """Read and publish until stopped; raises CameraGone when the camera stops delivering."""
        assert self.capture is not None
        period_s = 1.0 / self.config.fps
        failures = 0
        next_due = time.monotonic()
        window: list[float] = []
        while not stop_is_set():
            self.apply_pending_exposure()
            ok, image = self.capture.read()
            if not ok or image is None:
                failures += 1
                self.counters["read_failures"] += 1
                if failures >= self.config.max_read_failures:
                    raise CameraGone(f"{describe(self.config)} delivered no frame {failures} times in a row")
                time.sleep(min(period_s, 0.1))
                continue
            failures = 0
            self._publish(image, self.now_ns())
            window = _fps_window(window, time.monotonic())
            self.counters["fps_measured"] = (
                (len(window) - 1) / (window[-1] - window[0]) if len(window) > 1 else 0.0
            )
            # A camera blocks in read() until its next frame; a file would play as fast as it decodes.
            next_due = max(next_due + period_s, time.monotonic() - period_s)
            time.sleep(max(0.0, next_due - time.monotonic()))

    def _publish(self, image: np.ndarray, stamp_ns: int) -> None:
        try:
            msg = encode_frame(image, self.config, stamp_ns)
        except ValueError as exc:
            self.counters["encode_failures"] += 1
            log.warning("camera: %s", exc)
            return
        if self.exposure is not None:
            msg.exposure_s, msg.gain = self.exposure
        self.counters["frames"] += 1
        self.publish(msg)

    def close(self) -> None:
        if self.capture is not None:
            self.capture.release()
            self.capture = None


def _fps_window(window: list[float], now_s: float, span_s: float = 2.0) -> list[float]:
    window.append(now_s)
    return [t for t in window if now_s - t <= span_s]


def run(ctx: ServiceContext) -> None:
    """The ``camera`` service: capture, encode and publish; reopen with back-off when the camera goes."""
    config = ctx.table(CameraConfig)
    events = DeviceEvents(ctx, "camera", CAMERA_COUNTERS)
    driver = CameraDriver(config, events, lambda msg: ctx.bus.publish("camera", msg), ctx.now_ns)
    ctx.bus.subscribe_stream("camera_exposure", driver.on_exposure)
    retry = Backoff(config.reconnect_initial_s, config.reconnect_max_s)
    try:
        while not ctx.stop.is_set():
            try:
                events.ready(driver.open())
                retry.reset()
                driver.stream(ctx.stop.is_set)
            except CameraGone as exc:
                delay = retry.next()
                text = f"{exc}; retrying in {delay:.1f} s"
                if events.ready_now:
                    events.on_link_event("lost", text)
                else:
                    events.unavailable(text)
                ctx.stop.wait(delay)
            finally:
                driver.close()
    finally:
        events.close()
