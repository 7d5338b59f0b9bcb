"""Simulated docking camera: JPEG frames of the shutter's ArUco marker as a 640×480 web camera sees it.

What the docking seed (`003_…` §III–V) says the camera faces, and what this model renders:

* a 640×480 web camera (C930 class) at 25 FPS, pinhole with radial/tangential distortion (OpenCV's
  five-coefficient model, the one ``cv2.projectPoints`` uses), vignetting and lens blur;
* the marker: 21 × 21 cm in all, a white margin (1.5, 2, 2.5 or 3 cm) around the black-bordered code, of
  laminated matte paper (``matte``, the seed's MM), white-reflective/black-anti-reflective (``wrba``,
  the seed's choice) or glossy laminated paper (``paper``), on the shutter's front face, with the
  floor below and a cluttered wall behind;
* lighting from 7 to 90 lux: part diffuse, part from one lamp that casts specular highlights on glossy
  material (reflections in the bright) and, optionally, a soft shadow across the marker (shadows in the
  dark);
* an auto-exposing sensor: exposure time up to the frame period, then analogue gain, so a dark scene is
  dim and noisy (shot noise, read noise, pixel non-uniformity) and a bright one may clip (metered on
  the whole frame, the white marker on a dark shutter clips from ~30 lux); or a manual exposure
  (``set_exposure``), as UVC cameras take one;
* motion blur from the robot's motion during the exposure, by averaging sub-frames;
* 8-bit gamma-encoded grey, JPEG-compressed, in a ``CameraFrame``.

Rendering is per pixel: each (super-sampled) pixel's ray, undistorted once per camera, is intersected
with the scene's planes through their homographies, and the textures are sampled with ``cv2.remap``.

Frames: world x, y on the floor, z up; the robot base x forward, y left, z up; the camera optical frame
x right, y down, z forward; the marker frame as OpenCV's ArUco uses it (origin at the code's centre,
x right, y up, z out of the marker towards the viewer).

Calibration files: ``CameraIntrinsics.save_json`` writes, ``load_json`` reads, this JSON:
``{"intrinsics_id", "width_px", "height_px", "camera_matrix": 3×3 rows, "distortion": [k1, k2, p1, p2,
k3], "model": "opencv_pinhole_radtan"}``; ``CameraFrame.intrinsics_id`` names it.

The model is pure: no I/O (apart from the explicit calibration file helpers), no clock reads; randomness
comes from the ``numpy.random.Generator`` passed in.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from sextant.schemas import CameraFrame, Header
from sextant.world.geometry import Pose2

NS_PER_S = 1_000_000_000

# Camera optical axes expressed in the robot base frame: z forward, x right (-y base), y down (-z base).
R_BASE_OPTICAL = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


def _require(condition: bool, message: str) -> None:
    if not condition:
        raise ValueError(message)


# -- intrinsics -----------------------------------------------------------------------------------------


@dataclass(frozen=True)
class CameraIntrinsics:
    """Pinhole camera with OpenCV's (k1, k2, p1, p2, k3) distortion.

    The defaults are representative of a C930-class web camera at 640×480, not a calibration of a unit.
    """

    intrinsics_id: str = "sim_c930_640x480"
    width_px: int = 640
    height_px: int = 480
    fx_px: float = 540.0
    fy_px: float = 541.5
    cx_px: float = 322.4
    cy_px: float = 236.8
    distortion: tuple[float, float, float, float, float] = (0.09, -0.21, 0.0008, -0.0006, 0.10)

    def __post_init__(self) -> None:
        _require(self.width_px > 0 and self.height_px > 0, "image size must be positive")
        _require(self.fx_px > 0.0 and self.fy_px > 0.0, "focal lengths must be positive")
        _require(0.0 <= self.cx_px < self.width_px, "cx_px must lie inside the image")
        _require(0.0 <= self.cy_px < self.height_px, "cy_px must lie inside the image")
        _require(len(self.distortion) == 5, "distortion must be (k1, k2, p1, p2, k3)")

    def camera_matrix(self) -> np.ndarray:
        return np.array([[self.fx_px, 0.0, self.cx_px], [0.0, self.fy_px, self.cy_px], [0.0, 0.0, 1.0]])

    def dist_coeffs(self) -> np.ndarray:
        return np.array(self.distortion, float)

    def project(self, points_cam_m: np.ndarray) -> np.ndarray:
        """Pixel coordinates (N, 2) of camera-frame points (N, 3), with distortion."""
        pts, _ = cv2.projectPoints(
            np.asarray(points_cam_m, float).reshape(-1, 1, 3),
            np.zeros(3),
            np.zeros(3),
            self.camera_matrix(),
            self.dist_coeffs(),
        )
        return pts.reshape(-1, 2)

    def to_json(self) -> str:
        return json.dumps(
            {
                "intrinsics_id": self.intrinsics_id,
                "model": "opencv_pinhole_radtan",
                "width_px": self.width_px,
                "height_px": self.height_px,
                "camera_matrix": self.camera_matrix().tolist(),
                "distortion": list(self.distortion),
            },
            indent=2,
        )

    @staticmethod
    def from_json(text: str) -> CameraIntrinsics:
        try:
            d = json.loads(text)
            k = d["camera_matrix"]
            return CameraIntrinsics(
                intrinsics_id=str(d["intrinsics_id"]),
                width_px=int(d["width_px"]),
                height_px=int(d["height_px"]),
                fx_px=float(k[0][0]),
                fy_px=float(k[1][1]),
                cx_px=float(k[0][2]),
                cy_px=float(k[1][2]),
                distortion=tuple(float(x) for x in d["distortion"]),  # type: ignore[arg-type]
            )
        except (KeyError, IndexError, TypeError, json.JSONDecodeError) as exc:
            raise ValueError(f"not a camera calibration file: {exc}") from exc

    def save_json(self, path: str | Path) -> None:
        Path(path).write_text(self.to_json() + "\n", encoding="utf-8")

    @staticmethod
    def load_json(path: str | Path) -> CameraIntrinsics:
        try:
            return CameraIntrinsics.from_json(Path(path).read_text(encoding="utf-8"))
        except (ValueError, OSError) as exc:
            raise ValueError(f"{path}: {exc}") from exc


# -- scene ----------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Material:
    """Surface of the marker's white and black parts: diffuse albedo and a Phong specular lobe."""

    white_albedo: float
    black_albedo: float
    white_specular: float
    black_specular: float
    shininess: float


MATERIALS: dict[str, Material] = {
    # Laminated under matte plastic: a dull sheen over both parts.
    "matte": Material(0.80, 0.05, 0.03, 0.03, 6.0),
    # Reflective white sticker (bright broad sheen), anti-reflective black cloth (no highlight).
    "wrba": Material(0.92, 0.02, 0.35, 0.0, 4.0),
    # Glossy laminated paper: sharp highlights that turn black cells white.
    "paper": Material(0.80, 0.06, 0.08, 0.08, 300.0),
}


@dataclass(frozen=True)
class MarkerConfig:
    """The docking marker. ``outer_size_m`` includes the white margin; the code inside measures
    ``code_size_m`` (the marker length for pose estimation)."""

    dictionary: str = "DICT_4X4_50"  # the seed does not name one
    marker_id: int = 0
    outer_size_m: float = 0.21
    margin_m: float = 0.03
    material: str = "wrba"
    texel_m: float = 0.00025

    def __post_init__(self) -> None:
        _require(hasattr(cv2.aruco, self.dictionary), f"unknown ArUco dictionary {self.dictionary!r}")
        _require(self.material in MATERIALS, f"material must be one of {sorted(MATERIALS)}")
        _require(self.outer_size_m > 0.0, "outer_size_m must be positive")
        _require(0.0 <= self.margin_m < self.outer_size_m / 2.0, "margin_m must leave a code inside")
        _require(0.0 < self.texel_m < self.code_size_m / 20.0, "texel_m too coarse for the code")
        size = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary)).bytesList.shape[0]
        _require(0 <= self.marker_id < size, f"marker_id {self.marker_id} not in {self.dictionary}")

    @property
    def code_size_m(self) -> float:
        return self.outer_size_m - 2.0 * self.margin_m


def marker_corners_m(code_size_m: float) -> np.ndarray:
    """The code's corners in the marker frame, in ArUco's order (top-left, top-right, bottom-right,
    bottom-left), for ``cv2.solvePnP`` with ``SOLVEPNP_IPPE_SQUARE``."""
    h = code_size_m / 2.0
    return np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]])


@dataclass(frozen=True)
class DockingSceneConfig:
    """Where the marker is and what surrounds it.

    The marker faces world direction ``marker_yaw_rad`` (its z axis), centred at (x, y, z). The shutter
    face is a plane around it from the floor up; a cluttered wall stands ``wall_behind_m`` behind it.
    """

    marker: MarkerConfig = field(default_factory=MarkerConfig)
    marker_x_m: float = 0.0
    marker_y_m: float = 0.0
    marker_z_m: float = 0.40
    marker_yaw_rad: float = math.pi  # faces -x: the robot approaches from -x
    shutter_width_m: float = 1.6
    shutter_height_m: float = 1.2
    shutter_albedo: float = 0.12  # dark painted steel
    floor_albedo: float = 0.25
    wall_behind_m: float = 3.0
    wall_width_m: float = 12.0
    wall_height_m: float = 4.0

    def __post_init__(self) -> None:
        _require(self.marker_z_m > self.marker.outer_size_m / 2.0, "the marker must be above the floor")
        _require(
            self.shutter_height_m > self.marker_z_m + self.marker.outer_size_m / 2.0,
            "the shutter face must hold the marker",
        )
        _require(self.shutter_width_m > self.marker.outer_size_m, "the shutter face must hold the marker")
        for name in ("shutter_albedo", "floor_albedo"):
            _require(0.0 <= getattr(self, name) <= 1.0, f"{name} must be in [0, 1]")
        _require(self.wall_behind_m > 0.0, "wall_behind_m must be positive")

    def world_from_marker(self) -> np.ndarray:
        """4×4 pose of the marker frame in the world."""
        c, s = math.cos(self.marker_yaw_rad), math.sin(self.marker_yaw_rad)
        z_axis = np.array([c, s, 0.0])
        y_axis = np.array([0.0, 0.0, 1.0])
        x_axis = np.cross(y_axis, z_axis)
        t = np.eye(4)
        t[:3, :3] = np.column_stack([x_axis, y_axis, z_axis])
        t[:3, 3] = (self.marker_x_m, self.marker_y_m, self.marker_z_m)
        return t


@dataclass(frozen=True)
class Shadow:
    """A soft-edged shadow across the marker plane: light drops by ``depth`` beyond a line.

    The line is ``offset_m`` from the marker centre along ``direction_rad`` (in the marker plane, from
    its x axis towards y); the side it points to is shadowed; ``softness_m`` is the penumbra width.
    """

    direction_rad: float = 0.7
    offset_m: float = 0.02
    softness_m: float = 0.06
    depth: float = 0.6

    def __post_init__(self) -> None:
        _require(0.0 <= self.depth <= 1.0, "shadow depth must be in [0, 1]")
        _require(self.softness_m > 0.0, "shadow softness_m must be positive")


@dataclass(frozen=True)
class Lighting:
    """Light on the shutter: ``illuminance_lux`` as a lux meter on the marker reads it, of which
    ``key_fraction`` comes from one lamp at ``key_light_marker_m`` (marker frame), the rest diffuse."""

    illuminance_lux: float = 30.0
    key_fraction: float = 0.4
    key_light_marker_m: tuple[float, float, float] = (0.3, 1.0, 2.5)
    shadow: Shadow | None = None

    def __post_init__(self) -> None:
        _require(self.illuminance_lux > 0.0, "illuminance_lux must be positive")
        _require(0.0 <= self.key_fraction <= 1.0, "key_fraction must be in [0, 1]")
        _require(self.key_light_marker_m[2] > 0.0, "the key light must be in front of the marker")


def lighting_for_lux(illuminance_lux: float) -> Lighting:
    """The seed's two regimes (Fig. 3): dim light from one lamp casts a shadow across the marker; bright
    light comes partly from a lamp almost behind the camera, whose reflection lands on the marker."""
    if illuminance_lux < 20.0:
        return Lighting(illuminance_lux, 0.5, (0.6, 1.5, 1.5), Shadow())
    if illuminance_lux < 60.0:
        return Lighting(illuminance_lux, 0.4, (0.4, 1.2, 2.5), None)
    return Lighting(illuminance_lux, 0.5, (0.05, 0.22, 2.6), None)


# -- sensor ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ImagingConfig:
    """Sensor, exposure and output. ``electrons_per_nit_s``: photo-electrons per pixel per second per
    cd/m² of scene luminance (optics, pixel size and quantum efficiency together).

    With the defaults, at 7 lux exposure and gain are both at their limits and the frame is about five
    times darker than auto-exposure wants; from about 30 lux up it is correctly exposed. Auto-exposure
    settles within the frame (a real camera takes a few frames).
    """

    frame_rate_hz: float = 25.0
    max_exposure_s: float = 0.033
    min_exposure_s: float = 0.0001
    max_gain: float = 16.0
    target_level: float = 0.18  # auto-exposure aims the mean linear signal here (mid grey)
    electrons_per_nit_s: float = 1500.0
    full_well_e: float = 5000.0
    read_noise_e: float = 4.0
    prnu_fraction: float = 0.01  # fixed pixel-to-pixel gain spread of this unit
    lens_blur_px: float = 0.6  # Gaussian sigma
    denoise_px_at_max_gain: float = 0.8  # the camera's own noise reduction, growing with gain (sigma)
    vignetting: bool = True
    supersample: int = 2
    max_blur_subframes: int = 12
    jpeg_quality: int = 80
    frame_id: str = "camera"

    def __post_init__(self) -> None:
        _require(self.frame_rate_hz > 0.0, "frame_rate_hz must be positive")
        _require(
            0.0 < self.min_exposure_s <= self.max_exposure_s <= 1.0 / self.frame_rate_hz,
            "exposure must satisfy 0 < min <= max <= frame period",
        )
        _require(self.max_gain >= 1.0, "max_gain must be >= 1")
        _require(0.0 < self.target_level < 1.0, "target_level must be in (0, 1)")
        for name in ("electrons_per_nit_s", "full_well_e"):
            _require(getattr(self, name) > 0.0, f"{name} must be positive")
        for name in ("read_noise_e", "prnu_fraction", "lens_blur_px", "denoise_px_at_max_gain"):
            _require(getattr(self, name) >= 0.0, f"{name} must be >= 0")
        _require(self.supersample in (1, 2, 3, 4), "supersample must be 1..4")
        _require(self.max_blur_subframes >= 1, "max_blur_subframes must be >= 1")
        _require(1 <= self.jpeg_quality <= 100, "jpeg_quality must be in [1, 100]")


@dataclass(frozen=True)
class CameraMount:
    """Camera optical centre and orientation on the robot base (base frame; yaw, then pitch down)."""

    x_m: float = 0.20
    y_m: float = 0.05
    z_m: float = 0.40
    yaw_rad: float = 0.0
    pitch_rad: float = 0.0  # positive looks down

    def base_from_camera(self) -> np.ndarray:
        cy, sy = math.cos(self.yaw_rad), math.sin(self.yaw_rad)
        cp, sp = math.cos(self.pitch_rad), math.sin(self.pitch_rad)
        yaw = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
        pitch = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])  # about base y: + tilts down
        t = np.eye(4)
        t[:3, :3] = yaw @ pitch @ R_BASE_OPTICAL
        t[:3, 3] = (self.x_m, self.y_m, self.z_m)
        return t


@dataclass(frozen=True)
class Exposure:
    """What auto-exposure chose for a frame (for evaluation conditions)."""

    exposure_s: float
    gain: float
    mean_level: float
    subframes: int


# -- rendering internals --------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Texture:
    """A two-channel (albedo, specular) texture covering [u0, u1] × [v0, v1] of its plane, with mipmaps."""

    levels: tuple[np.ndarray, ...]
    texel_m: float
    u0: float
    v1: float  # top edge: row 0 of the image

    @staticmethod
    def build(image: np.ndarray, texel_m: float, u0: float, v1: float) -> _Texture:
        levels: list[np.ndarray] = [image.astype(np.float32)]
        while min(levels[-1].shape[:2]) > 16 and not any(n % 2 for n in levels[-1].shape[:2]):
            h, w = levels[-1].shape[:2]
            # An exact box filter by two keeps texel centres where they were (pyrDown would shift them).
            levels.append(cv2.resize(levels[-1], (w // 2, h // 2), interpolation=cv2.INTER_AREA))
        return _Texture(tuple(levels), texel_m, u0, v1)

    def sample(self, u: np.ndarray, v: np.ndarray, footprint_m: float) -> np.ndarray:
        """(albedo, specular) at plane points (N,), from the mip level whose texels match the footprint."""
        ratio = max(footprint_m / self.texel_m, 1.0)
        level = int(np.clip(math.ceil(math.log2(ratio)), 0, len(self.levels) - 1))
        image = self.levels[level]
        texel_m = self.texel_m * 2**level
        map_x = ((u - self.u0) / texel_m - 0.5).astype(np.float32)
        map_y = ((self.v1 - v) / texel_m - 0.5).astype(np.float32)
        # remap wants 2D maps shorter than 32767 a side: fold the points into rows.
        n = map_x.size
        width = 1024
        rows = -(-n // width)
        pad = rows * width - n
        mx = np.pad(map_x, (0, pad)).reshape(rows, width)
        my = np.pad(map_y, (0, pad)).reshape(rows, width)
        out = cv2.remap(image, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        return out.reshape(-1, image.shape[2])[:n]


@dataclass(frozen=True)
class _Plane:
    """A bounded plane of the scene: uniform albedo, optionally a texture over part of it."""

    world_from_plane: np.ndarray
    u_range: tuple[float, float]
    v_range: tuple[float, float]
    albedo: float
    texture: _Texture | None = None
    texture_u: tuple[float, float] = (0.0, 0.0)
    texture_v: tuple[float, float] = (0.0, 0.0)
    lit_by_key: bool = False  # highlights and shadows are computed on the marker plane only
    shininess: float = 0.0


def _marker_texture(marker: MarkerConfig) -> tuple[np.ndarray, float]:
    """(albedo, specular) image of the marker with its white margin, row 0 at the top, and its texel size.

    Texels are a whole fraction of a code cell so that cell edges fall on texel edges."""
    dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, marker.dictionary))
    cells = dictionary.markerSize + 2
    px_per_cell = max(round(marker.code_size_m / cells / marker.texel_m), 4)
    code_px = px_per_cell * cells
    margin_px = round(marker.margin_m / (marker.code_size_m / code_px))
    code = cv2.aruco.generateImageMarker(dictionary, marker.marker_id, code_px, borderBits=1)
    white = np.pad(code, margin_px, constant_values=255).astype(np.float32) / 255.0
    m = MATERIALS[marker.material]
    albedo = m.black_albedo + white * (m.white_albedo - m.black_albedo)
    specular = m.black_specular + white * (m.white_specular - m.black_specular)
    return np.dstack([albedo, specular]), marker.code_size_m / code_px


def _clutter_texture(width_m: float, height_m: float, texel_m: float, rng: np.random.Generator) -> np.ndarray:
    """A wall of boxes, posters and pipes: rectangles of random grey on a mid-grey ground."""
    h, w = int(height_m / texel_m), int(width_m / texel_m)
    img: np.ndarray = np.full((h, w), 0.3, np.float32)
    for _ in range(60):
        x0, y0 = int(rng.integers(0, w)), int(rng.integers(0, h))
        x1, y1 = x0 + int(rng.integers(5, w // 6)), y0 + int(rng.integers(5, h // 3))
        img[y0:y1, x0:x1] = rng.uniform(0.05, 0.6)
    img = cv2.GaussianBlur(img, (0, 0), 1.0)
    return np.dstack([img, np.zeros_like(img)])


def _floor_texture(size_m: float, texel_m: float, albedo: float, rng: np.random.Generator) -> np.ndarray:
    """Concrete: low-frequency blotches and fine grain around ``albedo``."""
    n = int(size_m / texel_m)
    coarse = cv2.resize(
        rng.normal(0.0, 1.0, (n // 32, n // 32)).astype(np.float32), (n, n), interpolation=cv2.INTER_CUBIC
    )
    fine = rng.normal(0.0, 1.0, (n, n)).astype(np.float32)
    img = np.clip(albedo * (1.0 + 0.15 * coarse + 0.05 * fine), 0.02, 1.0)
    return np.dstack([img, np.zeros_like(img)])


def _scene_planes(scene: DockingSceneConfig, rng: np.random.Generator) -> list[_Plane]:
    marker = scene.marker
    w_m = scene.world_from_marker()
    marker_image, marker_texel_m = _marker_texture(marker)
    half = marker_image.shape[1] * marker_texel_m / 2.0
    shutter = _Plane(
        w_m,
        (-scene.shutter_width_m / 2.0, scene.shutter_width_m / 2.0),
        (-scene.marker_z_m, scene.shutter_height_m - scene.marker_z_m),
        scene.shutter_albedo,
        _Texture.build(marker_image, marker_texel_m, -half, half),
        (-half, half),
        (-half, half),
        lit_by_key=True,
        shininess=MATERIALS[marker.material].shininess,
    )
    wall_pose = w_m @ _translation(0.0, scene.wall_height_m / 2.0 - scene.marker_z_m, -scene.wall_behind_m)
    wall_tex = _Texture.build(
        _clutter_texture(scene.wall_width_m, scene.wall_height_m, 0.01, rng),
        0.01,
        -scene.wall_width_m / 2.0,
        scene.wall_height_m / 2.0,
    )
    wall = _Plane(
        wall_pose,
        (-scene.wall_width_m / 2.0, scene.wall_width_m / 2.0),
        (-scene.wall_height_m / 2.0, scene.wall_height_m / 2.0),
        0.3,
        wall_tex,
        (-scene.wall_width_m / 2.0, scene.wall_width_m / 2.0),
        (-scene.wall_height_m / 2.0, scene.wall_height_m / 2.0),
    )
    floor_size = 12.0
    floor_pose = np.eye(4)
    floor_pose[:3, 3] = (scene.marker_x_m, scene.marker_y_m, 0.0)
    floor_tex = _Texture.build(
        _floor_texture(floor_size, 0.01, scene.floor_albedo, rng), 0.01, -floor_size / 2.0, floor_size / 2.0
    )
    floor = _Plane(
        floor_pose,
        (-floor_size / 2.0, floor_size / 2.0),
        (-floor_size / 2.0, floor_size / 2.0),
        scene.floor_albedo,
        floor_tex,
        (-floor_size / 2.0, floor_size / 2.0),
        (-floor_size / 2.0, floor_size / 2.0),
    )
    return [shutter, wall, floor]


def _translation(x: float, y: float, z: float) -> np.ndarray:
    t = np.eye(4)
    t[:3, 3] = (x, y, z)
    return t


class _Renderer:
    """Linear scene luminance (cd/m²) per output pixel of one camera.

    The whole frame is traced once per pixel; the region around the marker, where edges decide what the
    detector sees, is traced again ``supersample``² times per pixel and box-filtered.
    """

    def __init__(
        self, intrinsics: CameraIntrinsics, planes: list[_Plane], supersample: int, roi_corners: np.ndarray
    ) -> None:
        self.intrinsics = intrinsics
        self.planes = planes
        self.supersample = supersample
        self.roi_corners = roi_corners  # (4, 3) world points whose image bounds the fine region
        self.rays = _undistorted_rays(intrinsics, 1)
        self.fine_rays = _undistorted_rays(intrinsics, supersample) if supersample > 1 else None

    def luminance(self, world_from_camera: np.ndarray, lighting: Lighting) -> np.ndarray:
        camera_from_world = np.linalg.inv(world_from_camera)
        lum = self._trace(self.rays, 1, camera_from_world, lighting)
        roi = self._fine_roi(camera_from_world)
        if roi is not None and self.fine_rays is not None:
            r0, r1, c0, c1 = roi
            s = self.supersample
            fine = self._trace(
                self.fine_rays[:, r0 * s : r1 * s, c0 * s : c1 * s], s, camera_from_world, lighting
            )
            lum[r0:r1, c0:c1] = cv2.resize(fine, (c1 - c0, r1 - r0), interpolation=cv2.INTER_AREA)
        return lum

    def _fine_roi(self, camera_from_world: np.ndarray) -> tuple[int, int, int, int] | None:
        """Output-pixel rectangle (rows, cols, half-open) around the marker, or None if it is not in view."""
        pts = (camera_from_world[:3, :3] @ self.roi_corners.T).T + camera_from_world[:3, 3]
        if np.any(pts[:, 2] < 0.05):
            return None
        px = self.intrinsics.project(pts)
        pad = 4  # pixels: lens blur and the bowing of distorted edges
        c0, r0 = np.floor(px.min(axis=0)).astype(int) - pad
        c1, r1 = np.ceil(px.max(axis=0)).astype(int) + pad
        c0, c1 = max(c0, 0), min(c1, self.intrinsics.width_px)
        r0, r1 = max(r0, 0), min(r1, self.intrinsics.height_px)
        return (int(r0), int(r1), int(c0), int(c1)) if c1 > c0 and r1 > r0 else None

    def _trace(
        self, rays: np.ndarray, scale: int, camera_from_world: np.ndarray, lighting: Lighting
    ) -> np.ndarray:
        x, y = rays[0].ravel(), rays[1].ravel()
        depth = np.full(x.shape, np.inf, np.float32)
        lum = np.zeros(x.shape, np.float32)
        for plane in self.planes:
            self._draw(plane, camera_from_world @ plane.world_from_plane, lighting, x, y, scale, depth, lum)
        return lum.reshape(rays.shape[1:])

    def _draw(
        self,
        plane: _Plane,
        cam_from_plane: np.ndarray,
        lighting: Lighting,
        x: np.ndarray,
        y: np.ndarray,
        scale: int,
        depth: np.ndarray,
        lum: np.ndarray,
    ) -> None:
        """Z-buffered: where this plane is nearer than what is drawn, it replaces it."""
        r, t = cam_from_plane[:3, :3], cam_from_plane[:3, 3]
        if float(r[:, 2] @ t) >= 0.0:
            return  # seen from behind
        u, v, z = _intersect(r, t, x, y)
        hit = np.flatnonzero((z > 0.0) & (z < depth) & _inside(u, v, plane.u_range, plane.v_range))
        if hit.size == 0:
            return
        u, v, z = u[hit], v[hit], z[hit]
        albedo = np.full(hit.size, plane.albedo, np.float32)
        specular = np.zeros(hit.size, np.float32)
        if plane.texture is not None:
            in_tex = _inside(u, v, plane.texture_u, plane.texture_v)
            if in_tex.any():
                footprint_m = float(np.median(z[in_tex])) / (self.intrinsics.fx_px * scale)
                sampled = plane.texture.sample(u[in_tex], v[in_tex], footprint_m)
                albedo[in_tex], specular[in_tex] = sampled[:, 0], sampled[:, 1]
        radiance = albedo * np.float32(lighting.illuminance_lux / math.pi)
        if plane.lit_by_key:
            glossy = np.flatnonzero(specular > 0.0)
            if glossy.size and plane.shininess > 0.0 and lighting.key_fraction > 0.0:
                lobe = _highlight(cam_from_plane, lighting, u[glossy], v[glossy], plane.shininess)
                radiance[glossy] += specular[glossy] * lobe
            radiance *= _shadow_factor(lighting.shadow, u, v)
        depth[hit] = z
        lum[hit] = radiance


def _intersect(
    r: np.ndarray, t: np.ndarray, x: np.ndarray, y: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Plane coordinates (u, v) and camera depth z (negative: behind) where rays (x, y, 1) meet the plane.

    The plane-to-normalised-image map is the homography [r1 r2 t]; its inverse takes rays to the plane.
    """
    h_inv = np.linalg.inv(np.column_stack([r[:, 0], r[:, 1], t])).astype(np.float32)
    w = h_inv[2, 0] * x + h_inv[2, 1] * y + h_inv[2, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        z = np.where(w > 0.0, 1.0 / w, -1.0).astype(np.float32)
    u = (h_inv[0, 0] * x + h_inv[0, 1] * y + h_inv[0, 2]) * z
    v = (h_inv[1, 0] * x + h_inv[1, 1] * y + h_inv[1, 2]) * z
    return u, v, z


def _highlight(
    cam_from_plane: np.ndarray, lighting: Lighting, u: np.ndarray, v: np.ndarray, shininess: float
) -> np.ndarray:
    """Energy-normalised Phong lobe of the key lamp (cd/m² per unit specular coefficient)."""
    cam = -cam_from_plane[:3, :3].T @ cam_from_plane[:3, 3]  # camera centre in the plane frame
    lamp = lighting.key_light_marker_m
    vx, vy, vz = cam[0] - u, cam[1] - v, float(cam[2])
    lx, ly, lz = lamp[0] - u, lamp[1] - v, float(lamp[2])
    # The lamp direction mirrored about the normal (0, 0, 1), compared with the direction to the camera.
    cos_a = (-lx * vx - ly * vy + lz * vz) / np.sqrt(
        (vx * vx + vy * vy + vz * vz) * (lx * lx + ly * ly + lz * lz)
    )
    e_key = lighting.illuminance_lux * lighting.key_fraction
    return e_key * (shininess + 2.0) / (2.0 * math.pi) * np.clip(cos_a, 0.0, 1.0) ** shininess


def _inside(
    u: np.ndarray, v: np.ndarray, u_range: tuple[float, float], v_range: tuple[float, float]
) -> np.ndarray:
    return (u >= u_range[0]) & (u <= u_range[1]) & (v >= v_range[0]) & (v <= v_range[1])


def _shadow_factor(shadow: Shadow | None, u: np.ndarray, v: np.ndarray) -> np.ndarray | float:
    if shadow is None:
        return 1.0
    s = u * math.cos(shadow.direction_rad) + v * math.sin(shadow.direction_rad) - shadow.offset_m
    ramp = np.clip(0.5 + s / shadow.softness_m, 0.0, 1.0)
    return 1.0 - shadow.depth * ramp


def _undistorted_rays(intrinsics: CameraIntrinsics, supersample: int) -> np.ndarray:
    """Normalised undistorted (x, y) of every super-sampled pixel centre, shape (2, H·s, W·s)."""
    s = supersample
    cols = (np.arange(intrinsics.width_px * s) + 0.5) / s - 0.5
    rows = (np.arange(intrinsics.height_px * s) + 0.5) / s - 0.5
    uu, vv = np.meshgrid(cols, rows)
    pts = np.stack([uu.ravel(), vv.ravel()], axis=-1).reshape(-1, 1, 2)
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 30, 1e-8)
    und = cv2.undistortPoints(pts, intrinsics.camera_matrix(), intrinsics.dist_coeffs(), criteria=criteria)
    return und.reshape((*uu.shape, 2)).transpose(2, 0, 1).astype(np.float32)


# -- the camera -----------------------------------------------------------------------------------------


class DockingCamera:
    """The robot's docking camera looking at the scene; ``measure`` gives the frame a driver publishes.

    With the default scene the marker faces -x from the origin, so a robot at (-1.5, 0) with yaw 0
    looks straight at it from 1.5 m (minus the camera's forward offset on the robot).
    """

    def __init__(
        self,
        scene: DockingSceneConfig,
        rng: np.random.Generator,
        intrinsics: CameraIntrinsics | None = None,
        imaging: ImagingConfig | None = None,
        mount: CameraMount | None = None,
        lighting: Lighting | None = None,
    ) -> None:
        self.scene = scene
        self.intrinsics = intrinsics or CameraIntrinsics()
        self.imaging = imaging or ImagingConfig()
        self.mount = mount or CameraMount()
        self.lighting = lighting or Lighting()
        self.last_exposure: Exposure | None = None
        self._manual: tuple[float, float] | None = None
        self._rng = rng
        self._base_from_camera = self.mount.base_from_camera()
        half = scene.marker.outer_size_m / 2.0
        roi_corners = (
            scene.world_from_marker()
            @ np.array([[-half, half, 0, 1], [half, half, 0, 1], [half, -half, 0, 1], [-half, -half, 0, 1]]).T
        ).T
        self._renderer = _Renderer(
            self.intrinsics, _scene_planes(scene, rng), self.imaging.supersample, roi_corners[:, :3]
        )
        shape = (self.intrinsics.height_px, self.intrinsics.width_px)
        self._pixel_gain = (1.0 + rng.normal(0.0, self.imaging.prnu_fraction, shape)).astype(np.float32)
        self._vignette = _vignette(self.intrinsics) if self.imaging.vignetting else np.ones(shape, np.float32)

    @property
    def frame_period_ns(self) -> int:
        """Time between frames at the configured frame rate (the caller schedules ``measure``)."""
        return round(1e9 / self.imaging.frame_rate_hz)

    def set_exposure(self, exposure_s: float, gain: float = 1.0) -> None:
        """Manual exposure, as a UVC camera takes it (clamped to the sensor's limits); ``exposure_s``
        of 0 hands the exposure back to the camera's auto exposure."""
        if exposure_s < 0.0 or gain <= 0.0:
            raise ValueError(f"exposure: {exposure_s} s at gain {gain} is not an exposure")
        c = self.imaging
        if exposure_s == 0.0:
            self._manual = None
            return
        self._manual = (
            float(np.clip(exposure_s, c.min_exposure_s, c.max_exposure_s)),
            float(np.clip(gain, 1.0, c.max_gain)),
        )

    def set_lighting(self, lighting: Lighting) -> None:
        """The light changes over the day; frames from now on see ``lighting``."""
        self.lighting = lighting

    def world_from_camera(self, pose: Pose2) -> np.ndarray:
        return _world_from_base(pose) @ self._base_from_camera

    def camera_from_marker(self, pose: Pose2) -> np.ndarray:
        """Ground truth: the marker frame in the camera frame (what ``cv2.solvePnP`` estimates)."""
        return np.linalg.inv(self.world_from_camera(pose)) @ self.scene.world_from_marker()

    def measure(
        self, stamp_ns: int, pose: Pose2, linear_mps: float = 0.0, angular_radps: float = 0.0
    ) -> CameraFrame:
        """The JPEG frame exposed around ``stamp_ns`` with the robot at ``pose`` moving as given."""
        image = self.render(pose, linear_mps, angular_radps)
        ok, jpeg = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, self.imaging.jpeg_quality])
        if not ok:
            raise RuntimeError("JPEG encoding failed")
        return CameraFrame(
            header=Header(stamp_ns=stamp_ns, frame_id=self.imaging.frame_id),
            encoding="jpeg",
            data=jpeg.tobytes(),
            width=self.intrinsics.width_px,
            height=self.intrinsics.height_px,
            intrinsics_id=self.intrinsics.intrinsics_id,
            exposure_s=self.last_exposure.exposure_s if self.last_exposure else 0.0,
            gain=self.last_exposure.gain if self.last_exposure else 0.0,
        )

    def luminance(self, pose: Pose2) -> np.ndarray:
        """Linear scene luminance (cd/m²) per pixel through the lens, before the sensor: for tests."""
        return self._luminance(self.world_from_camera(pose))

    def render(self, pose: Pose2, linear_mps: float = 0.0, angular_radps: float = 0.0) -> np.ndarray:
        """The 8-bit grey image before JPEG (for tests and plots)."""
        lum = self._luminance(self.world_from_camera(pose))
        exposure_s, gain = self._manual or self._auto_exposure(lum)
        subframes = self._subframe_count(pose, linear_mps, angular_radps, exposure_s)
        if subframes > 1:
            # The shutter is open from -t/2 to +t/2 around the stamp; average what it sees meanwhile.
            offsets_s = ((np.arange(subframes) + 0.5) / subframes - 0.5) * exposure_s
            lum = np.mean(
                [
                    self._luminance(self.world_from_camera(_moved(pose, linear_mps, angular_radps, dt)))
                    for dt in offsets_s
                ],
                axis=0,
            )
        self.last_exposure = Exposure(exposure_s, gain, float(np.mean(lum * self._vignette)), subframes)
        return self._expose(lum, exposure_s, gain)

    # -- internals ------------------------------------------------------------------------------------

    def _luminance(self, world_from_camera: np.ndarray) -> np.ndarray:
        lum = self._renderer.luminance(world_from_camera, self.lighting)
        size = (self.intrinsics.width_px, self.intrinsics.height_px)
        if self.imaging.supersample > 1:
            lum = cv2.resize(lum, size, interpolation=cv2.INTER_AREA)
        if self.imaging.lens_blur_px > 0.0:
            lum = cv2.GaussianBlur(lum, (0, 0), self.imaging.lens_blur_px)
        return lum

    def _auto_exposure(self, lum: np.ndarray) -> tuple[float, float]:
        """Longest exposure up to the frame period first, then gain: what web cameras do in the dark."""
        c = self.imaging
        mean_e_per_s = c.electrons_per_nit_s * float(np.mean(lum * self._vignette))
        needed = c.target_level * c.full_well_e / max(mean_e_per_s, 1e-9)  # exposure × gain
        exposure_s = float(np.clip(needed, c.min_exposure_s, c.max_exposure_s))
        gain = float(np.clip(needed / exposure_s, 1.0, c.max_gain))
        return exposure_s, gain

    def _subframe_count(self, pose: Pose2, linear_mps: float, angular_radps: float, exposure_s: float) -> int:
        """Enough sub-frames that the marker's image moves at most 0.75 px between two of them.

        The smear is measured where the detector looks: the marker's corners, projected at the opening
        and the closing of the shutter. (Driving straight at the marker barely moves its image, only
        scales it; the background at the frame's edges may then be under-sampled, which no detector
        reads.)"""
        if linear_mps == 0.0 and angular_radps == 0.0:
            return 1
        corners = self._renderer.roi_corners
        px = []
        for dt in (-0.5 * exposure_s, 0.5 * exposure_s):
            camera_from_world = np.linalg.inv(
                self.world_from_camera(_moved(pose, linear_mps, angular_radps, dt))
            )
            pts = (camera_from_world[:3, :3] @ corners.T).T + camera_from_world[:3, 3]
            if np.any(pts[:, 2] < 0.05):
                return self.imaging.max_blur_subframes
            px.append(self.intrinsics.project(pts))
        blur_px = float(np.max(np.linalg.norm(px[1] - px[0], axis=1)))
        return int(np.clip(math.ceil(blur_px / 0.75), 1, self.imaging.max_blur_subframes))

    def _expose(self, lum: np.ndarray, exposure_s: float, gain: float) -> np.ndarray:
        c = self.imaging
        electrons = c.electrons_per_nit_s * exposure_s * lum * self._vignette * self._pixel_gain
        shape = electrons.shape
        noisy = electrons + np.sqrt(np.maximum(electrons, 0.0)) * self._rng.standard_normal(shape, np.float32)
        noisy += c.read_noise_e * self._rng.standard_normal(shape, np.float32)
        level = np.clip(noisy * (gain / c.full_well_e), 0.0, 1.0)
        encoded = _srgb_encode(level)
        if c.denoise_px_at_max_gain > 0.0 and c.max_gain > 1.0:
            # Web cameras smooth harder as they amplify more: it hides noise and thin bright lines alike.
            sigma = c.denoise_px_at_max_gain * (gain - 1.0) / (c.max_gain - 1.0)
            if sigma > 0.2:
                encoded = cv2.GaussianBlur(encoded, (0, 0), sigma)
        return np.round(255.0 * encoded).astype(np.uint8)


def _srgb_encode(linear: np.ndarray) -> np.ndarray:
    """The sRGB transfer curve (linear toe, then 1/2.4 power) that web cameras output."""
    return np.where(
        linear <= 0.0031308,
        12.92 * linear,
        1.055 * np.power(np.maximum(linear, 0.0031308), 1.0 / 2.4) - 0.055,
    ).astype(np.float32)


def _world_from_base(pose: Pose2) -> np.ndarray:
    c, s = math.cos(pose.yaw_rad), math.sin(pose.yaw_rad)
    t = np.eye(4)
    t[:3, :3] = [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
    t[:3, 3] = (pose.x_m, pose.y_m, 0.0)
    return t


def _moved(pose: Pose2, linear_mps: float, angular_radps: float, dt_s: float) -> Pose2:
    """Where a unicycle moving at constant speed is ``dt_s`` later (or earlier)."""
    mid_yaw = pose.yaw_rad + 0.5 * angular_radps * dt_s
    return Pose2(
        pose.x_m + linear_mps * dt_s * math.cos(mid_yaw),
        pose.y_m + linear_mps * dt_s * math.sin(mid_yaw),
        pose.yaw_rad + angular_radps * dt_s,
    )


def _vignette(intrinsics: CameraIntrinsics) -> np.ndarray:
    """Natural cos⁴ fall-off of the off-axis irradiance."""
    x, y = _undistorted_rays(intrinsics, 1)
    return (1.0 / (1.0 + x * x + y * y) ** 2).astype(np.float32)
