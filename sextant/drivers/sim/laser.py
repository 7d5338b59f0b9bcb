"""SICK LMS 291 model: vectorised ray casting against map segments with the sensor's real faults.

What the model reproduces, and where the figures come from:

- **Scan geometry and timing.** 180 deg at 0.5 deg made of two interlaced 1 deg sweeps
  (``000_…`` §5.2). The mirror turns at 75 Hz, one turn (one sweep) every 13.33 ms; the 180 deg
  field is swept in the first half of the turn. A 0.5 deg scan is sweep 0 at 0, 1, 2 ... deg and
  sweep 1 at 0.5, 1.5 ... deg, one turn later, so the two halves of a scan are 13.33 ms apart and a
  full scan takes 26.7 ms (SICK LMS 2xx technical description; the 37.5 Hz figure of the Orca and
  Player drivers). Every beam is cast from the pose of the robot at its own time, and the scan carries
  ``beam_time_offset_us`` and ``interlace_phase`` per beam.
- **Beam width.** ~0.01 rad full angle (``000_…`` §4.1, "in the order of 0.01 rad"). Each beam is
  cast as ``sub_rays`` rays across its width. On a rough surface the nearest part of the footprint
  returns first, so a beam at incidence alpha on a wall at distance d reads d / cos(alpha - beta/2):
  equation (1) of the seed, a line-direction bias of about beta/2 (equation (2)). Smooth surfaces
  return from a narrower effective width, ``smooth_width_fraction`` of it (with 5 sub-rays: the
  centre ray alone, so no bias), and fall off faster with incidence (the seed: "just as ignoring
  the beam width is bad, erroneously compensating for it is equally bad").
- **Mixed pixels.** A footprint straddling an edge with the background closer behind than a pulse
  length returns a range between the two (Ye & Borenstein 2004, cited in ``000_…`` §4.2.2).
- **Range errors.** 10 mm resolution (cm mode, 80 m), statistical error 1 sigma ~10 mm, systematic
  error up to +-35 mm (LMS 2xx technical description, LMS 291 column; "in the order of centimeters",
  ``000_…`` §6.1). The systematic part is drawn once per device: an offset plus a slow variation
  with beam angle.
- **Maximum range by reflectivity.** 30 m at 10 % remission, 80 m at most (LMS 291 data sheet); the
  returned energy falls as reflectivity * incidence factor / r^2, so range at remission rho is
  30 m * sqrt(rho / 0.1), capped at 80 m.
- **Glass** (``laser_visible`` False) is not seen; the beam goes through.
- **Floor tilt.** On an uneven floor a small pitch or roll sends long beams into the floor or over
  low walls (``000_…`` §4.2). The lower edge of the beam is what touches first.
- **Dynamic obstacles**: people and leaned material are passed per call as ``Circles`` and extra
  ``Segments``.

Pure: no I/O, no clock; noise from the ``numpy.random.Generator`` given at construction.
Cost: about 1-2 ms per 361-beam scan against a 6500-segment hall (``benchmarks/sim_laser.py``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from sextant.drivers.sim._validate import fraction, non_negative, positive, require
from sextant.drivers.sim.kinematics import FloorField, PoseAt
from sextant.drivers.sim.obstacles import Circles
from sextant.schemas import Header, LaserScan
from sextant.world.geometry import SegmentKind, Segments
from sextant.world.raycast import CastHits, RayBundle, SegmentCaster, wrap_once

DEFAULT_TOP_HEIGHT_M: dict[int, float] = {
    SegmentKind.WALL: 6.0,
    SegmentKind.PILLAR: 15.0,
    SegmentKind.GLASS: 3.0,
    SegmentKind.DOOR: 2.1,
    SegmentKind.OBSTACLE: 1.0,
    SegmentKind.STICK: 1.5,
    SegmentKind.SLIDING_WALL: 3.0,
    SegmentKind.BUILDING: 10.0,
}
"""Height of the top of each kind of segment above the floor; a beam rising over it goes on."""

_NO_SURFACE = -1
_FLOOR_SURFACE = -2


@dataclass(frozen=True)
class LaserConfig:
    """An LMS 291 as mounted on the marking robot. Defaults are the device's figures (module docstring)."""

    fov_rad: float = math.pi
    resolution_rad: float = math.radians(0.5)
    sweep_step_rad: float = math.radians(1.0)  # the mirror fires once per degree in each sweep
    sweep_period_s: float = 1.0 / 75.0  # one mirror turn: 13.33 ms
    beam_width_rad: float = 0.01
    sub_rays: int = 5
    smooth_width_fraction: float = 0.3
    smooth_incidence_exponent: float = 4.0
    range_min_m: float = 0.1
    range_max_m: float = 80.0
    range_at_10pct_m: float = 30.0
    range_resolution_m: float = 0.01  # 0 disables the quantisation
    range_noise_std_m: float = 0.01
    systematic_max_m: float = 0.035
    systematic_offset_std_m: float = 0.015
    systematic_angular_std_m: float = 0.01
    mixed_pixel_max_separation_m: float = 1.0  # echoes closer than ~ a pulse length merge
    continuity_step_m: float = 0.05  # adjacent sub-rays on different surfaces closer than this: one echo
    default_reflectivity: float = 0.5  # for segments whose reflectivity is NaN
    mount_x_m: float = 0.15
    mount_y_m: float = 0.0
    mount_yaw_rad: float = 0.0
    mount_height_m: float = 0.4
    floor_reflectivity: float = 0.25
    floor_edge_fraction: float = 0.5  # how much of the lower half-beam must be on the floor to return
    floor_samples: int = 24  # along each beam, geometric spacing from 0.5 m to range_max_m
    top_height_m: Mapping[int, float] = field(default_factory=lambda: dict(DEFAULT_TOP_HEIGHT_M))
    unknown_top_height_m: float = 3.0
    frame_id: str = "laser"

    def __post_init__(self) -> None:
        positive(self, "fov_rad", "resolution_rad", "sweep_step_rad", "sweep_period_s", "range_max_m")
        positive(self, "range_at_10pct_m", "mixed_pixel_max_separation_m", "unknown_top_height_m")
        non_negative(self, "beam_width_rad", "range_min_m", "range_resolution_m", "range_noise_std_m")
        non_negative(self, "systematic_max_m", "systematic_offset_std_m", "systematic_angular_std_m")
        non_negative(self, "continuity_step_m", "smooth_incidence_exponent", "mount_height_m")
        fraction(self, "smooth_width_fraction", "default_reflectivity", "floor_reflectivity")
        fraction(self, "floor_edge_fraction")
        interlace = self.sweep_step_rad / self.resolution_rad
        require(
            abs(interlace - round(interlace)) < 1e-6,
            self,
            "sweep_step_rad must be a multiple of resolution_rad",
        )
        require(
            self.fov_rad <= 2.0 * math.pi - self.resolution_rad, self, "fov_rad must be below a full turn"
        )
        require(self.sub_rays >= 1, self, f"sub_rays must be >= 1, got {self.sub_rays}")
        require(self.floor_samples >= 2, self, "floor_samples must be >= 2")
        require(self.range_min_m < self.range_max_m, self, "range_min_m must be below range_max_m")
        for kind, top in self.top_height_m.items():
            require(top > 0.0, self, f"top_height_m[{kind}] must be > 0, got {top}")

    @property
    def interlace(self) -> int:
        """Number of sweeps that make one scan: 1 at 1 deg, 2 at 0.5 deg, 4 at 0.25 deg."""
        return round(self.sweep_step_rad / self.resolution_rad)

    @property
    def beam_count(self) -> int:
        return round(self.fov_rad / self.resolution_rad) + 1


# ---------------------------------------------------------------------------------------- casting


def cast_circles(circles: Circles, rays: RayBundle, max_range_m: float) -> CastHits:
    """Nearest hit per ray on vertical cylinders, pairing rays and circles by bearing as for segments."""
    n_rays = rays.angles_rad.size
    if not len(circles) or not n_rays:
        return CastHits.none(n_rays)
    rel = circles.center_m - rays.ref_xy_m
    dist = np.hypot(rel[:, 0], rel[:, 1])
    near = np.flatnonzero(dist - circles.radius_m <= max_range_m + rays.motion_m)
    ratio = (circles.radius_m[near] + rays.motion_m) / np.maximum(dist[near], 1e-9)
    half = np.where(ratio >= 1.0, math.pi, np.arcsin(np.minimum(ratio, 1.0))) + 1e-9
    centre = wrap_once(np.arctan2(rel[near, 1], rel[near, 0]) - rays.ref_yaw_rad)
    owner, ray = rays.bearings.pairs(centre - half, 2.0 * half)
    circle = near[owner]
    dx, dy = np.cos(rays.angles_rad[ray]), np.sin(rays.angles_rad[ray])
    ox = rays.origins_m[ray, 0] - circles.center_m[circle, 0]
    oy = rays.origins_m[ray, 1] - circles.center_m[circle, 1]
    b = dx * ox + dy * oy
    c = ox * ox + oy * oy - circles.radius_m[circle] ** 2
    disc = b * b - c
    root = np.sqrt(np.maximum(disc, 0.0))
    t = -b - root
    ok = (disc >= 0.0) & (c > 0.0) & (t > 1e-6) & (t <= max_range_m)
    if rays.rise is not None:
        ok &= rays.base_height_m + t * rays.rise[ray] < circles.height_m[circle]
    circle, ray, t, root = circle[ok], ray[ok], t[ok], root[ok]
    return CastHits.nearest(n_rays, ray, t, circle, root / circles.radius_m[circle])


# ------------------------------------------------------------------------------------------ sensor
@dataclass(frozen=True)
class _Surfaces:
    """Per sub-ray: range (inf = nothing), surface identity, reflectivity, rough flag, |cos incidence|."""

    range_m: np.ndarray
    surface: np.ndarray
    reflectivity: np.ndarray
    rough: np.ndarray
    cos_incidence: np.ndarray


class Lms291:
    """The simulated scanner. ``measure()`` returns one ``LaserScan`` (the lead publishes it on ``scan``).

    ``systematic_error_m`` (per beam) is this device's truth, for evaluation; no service may read it.
    """

    def __init__(
        self, config: LaserConfig, world: Segments, rng: np.random.Generator, robot: str = ""
    ) -> None:
        self.config = config
        self._rng = rng
        self._robot = robot
        self._seq = 0
        self._world = world
        self._world_caster = SegmentCaster(world, self._tops(world))
        self._world_refl = _reflectivity(world, config.default_reflectivity)
        self._world_surface = _surface_ids(world, 0)
        self._world_rough = np.append(np.asarray(world.rough, bool), True)
        self._init_schedule()
        self.systematic_error_m = self._draw_systematic()

    # --- schedule and device constants
    def _init_schedule(self) -> None:
        cfg = self.config
        n = cfg.beam_count
        self.beam_angles_rad = -0.5 * cfg.fov_rad + cfg.resolution_rad * np.arange(n)
        self.interlace_phase = (np.arange(n) % cfg.interlace).astype(np.uint32)
        # Within a sweep the mirror reaches each beam's angle at its fraction of a full turn.
        sweep_fraction = (self.beam_angles_rad - self.beam_angles_rad[0]) / (2.0 * math.pi)
        self.beam_time_offsets_s = (self.interlace_phase + sweep_fraction) * cfg.sweep_period_s
        self._offsets_ns = np.round(self.beam_time_offsets_s * 1e9).astype(np.int64)
        k = cfg.sub_rays
        self._sub_offsets_rad = np.linspace(-0.5, 0.5, k) * cfg.beam_width_rad if k > 1 else np.zeros(1)
        self._sub_weight = 1.0 / k
        # Sub-rays near enough the beam axis to return from a smooth surface, for every beam.
        smooth_half = cfg.smooth_width_fraction * 0.5 * cfg.beam_width_rad + 1e-12
        lit = np.abs(self._sub_offsets_rad) <= smooth_half
        # ... which then carry the whole beam's energy: a smooth wall is not darker, only narrower.
        self._smooth_weight = np.tile(np.where(lit, 1.0 / lit.sum(), 0.0), n)

    @property
    def scan_duration_s(self) -> float:
        """Time from the first beam of the first sweep to the first beam after the scan."""
        return self.config.interlace * self.config.sweep_period_s

    def _draw_systematic(self) -> np.ndarray:
        cfg = self.config
        offset = self._rng.normal(0.0, cfg.systematic_offset_std_m)
        amplitude = self._rng.normal(0.0, cfg.systematic_angular_std_m)
        phase = self._rng.uniform(0.0, 2.0 * math.pi)
        bias = offset + amplitude * np.cos(self.beam_angles_rad + phase)
        return np.clip(bias, -cfg.systematic_max_m, cfg.systematic_max_m)

    def _tops(self, segments: Segments) -> np.ndarray:
        cfg = self.config
        table = {int(k): v for k, v in cfg.top_height_m.items()}
        return np.array([table.get(int(k), cfg.unknown_top_height_m) for k in segments.kind], float)

    # --- the measurement
    def measure(
        self,
        stamp_ns: int,
        pose_at: PoseAt,
        *,
        tilt_rad: tuple[float, float] = (0.0, 0.0),
        floor: FloorField | None = None,
        extra: Segments | None = None,
        circles: Circles | None = None,
    ) -> LaserScan:
        """One scan whose first beam is taken at ``stamp_ns``.

        ``pose_at`` gives the robot base pose at each beam's time (e.g. ``DiffDrive.pose_at``);
        ``tilt_rad`` is the body's (pitch, roll) on the floor; ``floor`` the floor heights;
        ``extra``/``circles`` are obstacles that are in the world but not in the map.
        """
        cfg = self.config
        origins, angles, robot_xy = self._beam_rays(stamp_ns, pose_at)
        elevation = self._elevation(tilt_rad)
        k = cfg.sub_rays
        surfaces = self._surfaces(self._sub_rays(origins, angles, elevation), extra, circles)
        floor_m = self._floor_range(origins, angles, elevation, floor, robot_xy)
        surfaces = _with_floor(surfaces, np.repeat(floor_m, k), cfg.floor_reflectivity)
        range_m, energy = self._returns(surfaces)
        reading = self._read(range_m, energy, elevation)
        # Remission of the footprint (range-independent), what the device's reflectivity output follows.
        with np.errstate(invalid="ignore"):
            intensity = np.where(
                np.isfinite(reading), energy * (range_m / cfg.range_at_10pct_m) ** 2 * 0.1, 0.0
            )
        return self._message(stamp_ns, reading, intensity)

    def _beam_rays(self, stamp_ns: int, pose_at: PoseAt) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        cfg = self.config
        x, y, yaw = pose_at(stamp_ns + self._offsets_ns)
        c, s = np.cos(yaw), np.sin(yaw)
        origins = np.column_stack(
            [x + c * cfg.mount_x_m - s * cfg.mount_y_m, y + s * cfg.mount_x_m + c * cfg.mount_y_m]
        )
        angles = yaw + cfg.mount_yaw_rad + self.beam_angles_rad
        return origins, angles, np.array([x[0], y[0]])

    def _elevation(self, tilt_rad: tuple[float, float]) -> np.ndarray:
        """Elevation of each beam's centre from the body's pitch (nose down +) and roll (left up +)."""
        pitch, roll = tilt_rad
        bearing = self.config.mount_yaw_rad + self.beam_angles_rad
        return np.arcsin(
            np.clip(-math.sin(pitch) * np.cos(bearing) + math.sin(roll) * np.sin(bearing), -1, 1)
        )

    def _sub_rays(self, origins: np.ndarray, angles: np.ndarray, elevation: np.ndarray) -> RayBundle:
        """``sub_rays`` rays across each beam's width; the bundle's centre from the beams themselves."""
        cfg = self.config
        k = cfg.sub_rays
        ref = origins.mean(axis=0)
        motion = float(np.max(np.hypot(origins[:, 0] - ref[0], origins[:, 1] - ref[1]))) + 1e-6
        return RayBundle(
            origins_m=np.repeat(origins, k, axis=0),
            angles_rad=(angles[:, None] + self._sub_offsets_rad[None, :]).ravel(),
            ref_xy_m=ref,
            ref_yaw_rad=float(angles[angles.size // 2]),
            motion_m=motion,
            rise=np.repeat(np.tan(elevation - 0.5 * cfg.beam_width_rad), k),
            base_height_m=cfg.mount_height_m,
        )

    def _surfaces(self, rays: RayBundle, extra: Segments | None, circles: Circles | None) -> _Surfaces:
        """Nearest surface of every sub-ray among the world, the extra segments and the circles."""
        cfg = self.config
        hits = self._world_caster.cast(rays, cfg.range_max_m)
        found = _Surfaces(
            hits.range_m,
            self._world_surface[hits.index],
            self._world_refl[hits.index],
            self._world_rough[hits.index],
            hits.cos_incidence,
        )
        if extra is not None and len(extra):
            hits = SegmentCaster(extra, self._tops(extra)).cast(rays, cfg.range_max_m)
            refl = _reflectivity(extra, cfg.default_reflectivity)
            found = _nearest(found, hits, _surface_ids(extra, 1), refl, np.asarray(extra.rough, bool))
        if circles is not None and len(circles):
            hits = cast_circles(circles, rays, cfg.range_max_m)
            ids = 2_000_000_000 + np.arange(len(circles))
            found = _nearest(found, hits, ids, circles.reflectivity, np.ones(len(circles), bool))
        return found

    def _floor_range(
        self,
        origins: np.ndarray,
        angles: np.ndarray,
        elevation: np.ndarray,
        floor: FloorField | None,
        robot_xy: np.ndarray,
    ) -> np.ndarray:
        """Horizontal range at which enough of each beam's lower half meets the floor (inf: never)."""
        cfg = self.config
        slope = np.tan(elevation - cfg.floor_edge_fraction * 0.5 * cfg.beam_width_rad)
        if floor is None:  # flat floor: only the body's tilt matters
            with np.errstate(divide="ignore"):
                return np.where(slope < 0.0, cfg.mount_height_m / -slope, np.inf)
        base = float(floor.height_at(robot_xy[0], robot_xy[1])) + cfg.mount_height_m
        out = np.full(angles.size, np.inf)
        # Only beams that sink below the floor's highest point within range can meet the floor.
        rows = np.flatnonzero(base + slope * cfg.range_max_m <= floor.max_height_m)
        if not rows.size:
            return out
        r = np.geomspace(0.5, cfg.range_max_m, cfg.floor_samples)
        px = origins[rows, 0:1] + np.cos(angles[rows])[:, None] * r[None, :]
        py = origins[rows, 1:2] + np.sin(angles[rows])[:, None] * r[None, :]
        clearance = base + slope[rows, None] * r[None, :] - floor.height_at(px, py)
        below = clearance <= 0.0
        first = np.argmax(below, axis=1)
        hit = below.any(axis=1) & (first > 0)
        rows, j = rows[hit], first[hit]
        c0, c1 = clearance[hit, j - 1], clearance[hit, j]
        out[rows] = r[j - 1] + (r[j] - r[j - 1]) * c0 / (c0 - c1)
        return out

    def _returns(self, surf: _Surfaces) -> tuple[np.ndarray, np.ndarray]:
        """Range the device reports per beam (NaN: no return) and the relative energy of that echo."""
        cfg = self.config
        k = cfg.sub_rays
        energy = self._sub_energy(surf).reshape(-1, k)
        rng_m = surf.range_m.reshape(-1, k)
        surface = surf.surface.reshape(-1, k)
        # Most beams fall on one surface: one patch, the nearest returning part of the footprint.
        one = np.all(surface == surface[:, :1], axis=1)
        total = energy.sum(axis=1)
        range_m = np.where(total >= 1.0, np.where(energy > 0.0, rng_m, np.inf).min(axis=1), np.nan)
        split = np.flatnonzero(~one)
        if split.size:
            c = np.clip(surf.cos_incidence.reshape(-1, k)[split], 1e-3, 1.0)
            spacing = cfg.beam_width_rad / max(k - 1, 1)
            near, patch_energy = _patches(
                rng_m[split],
                surface[split],
                energy[split],
                np.sqrt(1.0 - c * c) / c,
                spacing,
                cfg.continuity_step_m,
            )
            order = np.argsort(near, axis=1)
            near = np.take_along_axis(near, order, axis=1)
            patch_energy = np.take_along_axis(patch_energy, order, axis=1)
            range_m[split], total[split] = _decide(near, patch_energy, cfg.mixed_pixel_max_separation_m)
        return range_m, total

    def _sub_energy(self, surf: _Surfaces) -> np.ndarray:
        """Echo energy of each sub-ray, normalised so that 1 is the detection threshold."""
        cfg = self.config
        # A smooth surface sends back only what hits it near the beam's axis, and less so when oblique.
        weight = np.where(surf.rough, self._sub_weight, self._smooth_weight)
        incidence = np.where(
            surf.rough, surf.cos_incidence, surf.cos_incidence**cfg.smooth_incidence_exponent
        )
        incidence = np.where(surf.surface == _FLOOR_SURFACE, 1.0, incidence)
        with np.errstate(divide="ignore"):
            falloff = (cfg.range_at_10pct_m / surf.range_m) ** 2
        e = weight * surf.reflectivity * incidence * falloff / 0.1
        ok = np.isfinite(surf.range_m) & (weight > 0.0) & (surf.range_m >= cfg.range_min_m)
        return np.where(ok, e, 0.0)

    def _read(self, range_m: np.ndarray, energy: np.ndarray, elevation: np.ndarray) -> np.ndarray:
        """Add the device's errors to the true echo ranges: noise, systematic bias, slant, quantisation."""
        cfg = self.config
        with np.errstate(invalid="ignore", divide="ignore"):
            # Weak echoes are noisier; at the detection threshold the noise is sqrt(2) times the nominal.
            sigma = cfg.range_noise_std_m * np.sqrt(1.0 + 1.0 / np.maximum(energy, 1e-9))
        noise = self._rng.standard_normal(range_m.size) * sigma
        reading = range_m / np.cos(elevation) + noise + self.systematic_error_m
        if cfg.range_resolution_m > 0.0:
            reading = np.round(reading / cfg.range_resolution_m) * cfg.range_resolution_m
        valid = np.isfinite(reading) & (reading >= cfg.range_min_m) & (reading <= cfg.range_max_m)
        return np.where(valid, reading, np.nan)

    def _message(self, stamp_ns: int, reading: np.ndarray, intensity: np.ndarray) -> LaserScan:
        cfg = self.config
        self._seq += 1
        return LaserScan(
            header=Header(stamp_ns=stamp_ns, frame_id=cfg.frame_id, robot=self._robot, seq=self._seq),
            angle_min_rad=float(self.beam_angles_rad[0]),
            angle_increment_rad=cfg.resolution_rad,
            ranges_m=reading.tolist(),
            intensities=np.round(intensity, 4).tolist(),
            beam_width_rad=cfg.beam_width_rad,
            interlace_phase=self.interlace_phase.tolist(),
            beam_time_offset_us=np.round(self.beam_time_offsets_s * 1e6).astype(np.int64).tolist(),
            range_min_m=cfg.range_min_m,
            range_max_m=cfg.range_max_m,
            device_status=0,
        )


def _reflectivity(segments: Segments, default: float) -> np.ndarray:
    refl = np.asarray(segments.reflectivity, float)
    # One extra slot so that index -1 (no hit) gathers a harmless value.
    return np.append(np.where(np.isfinite(refl), refl, default), 0.0)


def _surface_ids(segments: Segments, source: int) -> np.ndarray:
    """Identity of the surface each segment belongs to: its owner (a pillar, a wall) or the segment."""
    n = len(segments)
    owner = np.asarray(segments.owner, np.int64)
    ids = np.where(owner >= 0, owner, 500_000_000 + np.arange(n)) + source * 1_000_000_000
    return np.append(ids, _NO_SURFACE)


def _nearest(
    found: _Surfaces, hits: CastHits, ids: np.ndarray, refl: np.ndarray, rough: np.ndarray
) -> _Surfaces:
    closer = hits.range_m < found.range_m
    idx = hits.index[closer]
    found.range_m[closer] = hits.range_m[closer]
    found.surface[closer] = ids[idx]
    found.reflectivity[closer] = refl[idx]
    found.rough[closer] = rough[idx]
    found.cos_incidence[closer] = hits.cos_incidence[closer]
    return found


def _with_floor(found: _Surfaces, floor_m: np.ndarray, reflectivity: float) -> _Surfaces:
    closer = floor_m < found.range_m
    found.range_m[closer] = floor_m[closer]
    found.surface[closer] = _FLOOR_SURFACE
    found.reflectivity[closer] = reflectivity
    found.rough[closer] = True
    found.cos_incidence[closer] = 1.0
    return found


def _patches(
    range_m: np.ndarray,
    surface: np.ndarray,
    energy: np.ndarray,
    tan_incidence: np.ndarray,
    spacing_rad: float,
    step_m: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Group each beam's sub-rays (in angle order) into surface patches.

    Neighbouring sub-rays belong to one patch when they hit the same surface, or surfaces whose ranges
    differ by no more than an oblique surface could explain (a wall meeting a pillar, a corner): at
    least ``step_m``, or 1.5 r * spacing * tan(incidence). Returns per (beam, patch slot) the nearest
    range among the patch's returning sub-rays and the patch's summed energy.
    """
    beams, k = range_m.shape
    with np.errstate(invalid="ignore"):
        step = np.abs(range_m[:, 1:] - range_m[:, :-1])
        oblique = 1.5 * spacing_rad * np.minimum(range_m[:, 1:], range_m[:, :-1])
        oblique *= np.minimum(np.maximum(tan_incidence[:, 1:], tan_incidence[:, :-1]), 10.0)
        jump = (surface[:, 1:] != surface[:, :-1]) & ~(step <= np.maximum(step_m, oblique))
    label = np.concatenate([np.zeros((beams, 1), np.int64), np.cumsum(jump, axis=1)], axis=1)
    flat = (np.arange(beams)[:, None] * k + label).ravel()
    lit = energy.ravel() > 0.0
    near = np.full(beams * k, np.inf)
    np.minimum.at(near, flat[lit], range_m.ravel()[lit])
    total = np.bincount(flat, weights=energy.ravel(), minlength=beams * k)
    return near.reshape(beams, k), total.reshape(beams, k)


def _decide(near: np.ndarray, energy: np.ndarray, mixed_m: float) -> tuple[np.ndarray, np.ndarray]:
    """The echo the device reports, from patches sorted by range.

    Two nearest patches closer than ``mixed_m`` merge into one echo at their energy-weighted range (a
    mixed pixel). Otherwise the first patch with enough energy on its own is reported.
    """
    r1, r2 = near[:, 0], near[:, 1] if near.shape[1] > 1 else np.full(near.shape[0], np.inf)
    e1, e2 = energy[:, 0], energy[:, 1] if energy.shape[1] > 1 else np.zeros(near.shape[0])
    with np.errstate(invalid="ignore"):
        mixed = np.isfinite(r2) & (r2 - r1 < mixed_m) & (e2 > 0.0)
        e12 = e1 + e2
        r_mixed = (e1 * r1 + e2 * np.where(mixed, r2, 0.0)) / np.where(e12 > 0.0, e12, 1.0)
    strong = (energy >= 1.0) & np.isfinite(near)
    first = np.argmax(strong, axis=1)
    rows = np.arange(near.shape[0])
    r_single = np.where(strong.any(axis=1), near[rows, first], np.nan)
    e_single = np.where(strong.any(axis=1), energy[rows, first], 0.0)
    range_m = np.where(mixed, np.where(e12 >= 1.0, r_mixed, np.nan), r_single)
    return range_m, np.where(mixed, e12, e_single)
