"""Marker corners from its four edges, located in linear light: unbiased to a few hundredths of a pixel.

Why: a web camera's pixels are gamma-encoded (sRGB), while the lens and motion blur act on linear light.
A blurred black-to-white step therefore crosses the encoded mid-grey inside the black region, so
threshold contours and ``cornerSubPix`` (which also meets the rounded tip of a blurred L-corner) place
every corner of the black square up to a pixel inward: the square looks smaller, the range reads
2–4 % long, and the unequal shifts on a foreshortened marker turn into degrees of yaw. Here the image is
first decoded to linear light; across each edge, profiles are sampled and the edge is placed by the
area under the profile between its dark and bright levels (the centre of a step blurred by any
symmetric kernel, independent of the sampling phase);
the crossings, undistorted, are fitted with a straight line per side (robustly, so a hand over one part
of an edge does not bend it), and adjacent lines meet at the corners. Forty pixels of edge per side also
average the image noise that a corner window of a few pixels keeps.

The area rule wants flat dark and bright levels: before it, the light falling on the marker (a shadow's
penumbra, a lamp's fall-off) is divided out (:func:`_flatten_light`). That leaves part of a penumbra's
effect, which turns the lines by degrees; the sides' *directions*, from which the marker's yaw is
taken, are therefore fitted again to where each profile is steepest (:func:`_peak_offsets`), which a
slope of the light barely moves. The lines of :class:`EdgeCorners` are those.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

TRANSFERS = ("srgb", "linear")
ACROSS_STEP_PX = 0.25
LIGHT_FIELD_DEGREE = 3
"""Degree of the light field over the marker (:func:`_flatten_light`): a cubic takes about two thirds
of a shadow's effect off the area rule's lines (7 to 2.5 degrees of yaw at the goal); higher degrees
swing inside the code square, where the field has no white samples, and did worse."""
ALONG_FRACTIONS = (0.15, 0.85)
"""Part of each side used: the ends are left out, where the neighbouring side's blur bends the edge."""


def _srgb_decode_table() -> np.ndarray:
    v = np.arange(256, dtype=np.float64) / 255.0
    lin = np.where(v <= 0.04045, v / 12.92, ((v + 0.055) / 1.055) ** 2.4)
    return lin.astype(np.float32)


_SRGB_TO_LINEAR = _srgb_decode_table()


def linear_light(image: np.ndarray, transfer: str) -> np.ndarray:
    """8-bit grey image to linear light in [0, 1] (``srgb``: the web camera's transfer curve)."""
    if transfer not in TRANSFERS:
        raise ValueError(f"transfer: one of {', '.join(TRANSFERS)}, not {transfer!r}")
    if image.dtype != np.uint8:
        raise ValueError(f"image: 8-bit grey expected, got {image.dtype}")
    if transfer == "srgb":
        return _SRGB_TO_LINEAR[image]
    return image.astype(np.float32) / 255.0


@dataclass(frozen=True)
class EdgeCorners:
    """Refined corners (4, 2) in pixels (ArUco order, by the area rule) and the standard deviation of
    a corner from the scatter of the edge points about their lines; the four side lines through the
    steepest points (top, right, bottom, left) in normalised undistorted image coordinates,
    ``[nx, ny, c]`` with ``nx x + ny y = c``, and the standard deviation of each one's direction (rad)
    from their scatter."""

    corners_px: np.ndarray
    corner_std_px: float
    lines: np.ndarray
    angle_std_rad: np.ndarray


def refine_corners(
    image: np.ndarray,
    transfer: str,
    corners_px: np.ndarray,
    cells: int,
    camera_matrix: np.ndarray,
    dist_coeffs: np.ndarray,
) -> EdgeCorners | None:
    """Corners of the code square in the 8-bit ``image`` (encoded as ``transfer`` says) from its
    edges; ``cells``: code cells across, border included.

    First each side is moved onto its edge with the mid-level crossing over almost a cell each way (the
    detector's corners may be off by a pixel or two); then the area rule, over half a cell
    inwards (the black border is one cell wide, and the code's white cells beyond it must not lift the
    dark level) and 0.7 of a cell outwards, into the white margin. The four sides are sampled together.
    None if an edge cannot be found (too small, cut by the image border, or no step).
    """
    a = np.asarray(corners_px, np.float64).reshape(4, 2)
    b = np.roll(a, -1, axis=0)  # a -> b runs clockwise in the image: the outward normal is u turned -90°
    cell_px = float(np.mean(np.linalg.norm(b - a, axis=1))) / cells
    if cell_px < 3.0:
        return None
    # Only the marker's neighbourhood is decoded to linear light; coordinates are in that crop.
    pad = 1.5 * cell_px + 2.0
    origin = np.maximum(np.floor(a.min(axis=0) - pad), 0).astype(int)
    end = np.ceil(a.max(axis=0) + pad).astype(int) + 1
    linear = linear_light(image[origin[1] : end[1], origin[0] : end[0]], transfer)
    a, b = a - origin, b - origin
    n_along = max(int(cell_px * cells * 0.7), 6)
    wide = np.arange(-0.9 * cell_px, 0.9 * cell_px + 1e-9, ACROSS_STEP_PX)
    narrow = np.arange(-0.5 * cell_px, 0.7 * cell_px + 1e-9, ACROSS_STEP_PX)
    lines, spreads, angle_stds = [], [], []
    for across, rule in ((wide, _mid_crossings), (narrow, _area_offsets)):
        found = _side_offsets(linear, a, b, n_along, across, cell_px, rule)
        if found is None:
            return None
        along, offsets = found
        if rule is _area_offsets:
            fits = _fit_lines(a + origin, b + origin, along, offsets, camera_matrix, dist_coeffs)
            if fits is None:
                return None
            lines, spreads, angle_stds = fits
        a, b = _onto_edges(a, b, along, offsets)
    # The sides' directions from the steepest points: a slope of the light does not turn them.
    direction_lines = lines
    found = _side_offsets(linear, a, b, n_along, narrow, cell_px, _peak_offsets)
    k, d = camera_matrix, dist_coeffs
    fits = None if found is None else _fit_lines(a + origin, b + origin, *found, k, d)
    if fits is not None:
        direction_lines, _, angle_stds = fits
    norm = np.array([_intersect(lines[i - 1], lines[i]) for i in range(4)])
    if not np.all(np.isfinite(norm)):
        return None
    pts = np.column_stack([norm, np.ones(4)]).reshape(-1, 1, 3)
    pixel, _ = cv2.projectPoints(pts, np.zeros(3), np.zeros(3), camera_matrix, dist_coeffs)
    return EdgeCorners(
        pixel.reshape(4, 2), float(max(spreads)), np.array(direction_lines), np.array(angle_stds)
    )


def _frames(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per side: length, unit direction and outward normal."""
    length = np.linalg.norm(b - a, axis=1)
    u = (b - a) / length[:, None]
    return length, u, np.column_stack([u[:, 1], -u[:, 0]])


def _side_offsets(
    linear: np.ndarray,
    a: np.ndarray,
    b: np.ndarray,
    n_along: int,
    across: np.ndarray,
    cell_px: float,
    rule,
) -> tuple[np.ndarray, np.ndarray] | None:
    """Edge offsets along each side's outward normal at ``n_along`` points, by ``rule``: along
    positions (4, n) in px from ``a`` and offsets (4, n), NaN where a profile had no edge."""
    length, u, n = _frames(a, b)
    along = np.linspace(*ALONG_FRACTIONS, n_along)[None, :] * length[:, None]
    pts = (
        a[:, None, None, :]
        + along[:, :, None, None] * u[:, None, None, :]
        + across[None, None, :, None] * n[:, None, None, :]
    )
    h, w = linear.shape
    if (
        pts[..., 0].min() < 0
        or pts[..., 1].min() < 0
        or pts[..., 0].max() > w - 1
        or pts[..., 1].max() > h - 1
    ):
        return None
    flat = pts.reshape(4 * n_along, across.size, 2).astype(np.float32)
    profiles = cv2.remap(linear, flat[..., 0], flat[..., 1], cv2.INTER_LINEAR)
    dark_zone, bright_zone = across < -0.3 * cell_px, across > 0.45 * cell_px
    if rule is _area_offsets:
        profiles = _flatten_light(profiles, flat, bright_zone)
    offsets = rule(profiles, across, dark_zone, bright_zone).reshape(4, n_along)
    if np.any(np.isfinite(offsets).sum(axis=1) < 4):
        return None
    return along, offsets


def _flatten_light(profiles: np.ndarray, points_px: np.ndarray, bright_zone: np.ndarray) -> np.ndarray:
    """The profiles divided by the light falling on the marker: white ~1, black its albedo ratio.

    The area rule needs flat black and white levels on either side of an edge. A shadow's penumbra or
    a lamp's fall-off makes the white margin's level slope across the edges, by up to a quarter per
    cell, and differently along each edge (a penumbra crosses the marker at an angle): normalising by
    a flat white then pulls each edge towards the darker side by up to a pixel, by an amount that
    changes along the edge, which turns the fitted lines by degrees. One profile's few white samples
    give the slope only noisily (their lever arm across the edge is long), so the light is fitted as
    one smooth field (a cubic in the image coordinates) to all the white-margin samples of the four
    sides, thousands of them, and every sample is divided by the field where it lies. (Ringing and
    blur near the edges lower the margin's samples by the same amount all round: the field's
    constant takes that up, the ratios are unchanged.)"""
    xy = points_px.reshape(-1, 2).astype(np.float64)
    centre = xy.mean(axis=0)
    scale = float(np.abs(xy - centre).max()) or 1.0
    u, v = ((xy - centre) / scale).T
    u_powers, v_powers = [np.ones_like(u)], [np.ones_like(v)]
    for _ in range(LIGHT_FIELD_DEGREE):
        u_powers.append(u_powers[-1] * u)
        v_powers.append(v_powers[-1] * v)
    terms = [(i, d - i) for d in range(LIGHT_FIELD_DEGREE + 1) for i in range(d + 1)]
    at_samples = np.column_stack([u_powers[i] * v_powers[j] for i, j in terms])
    white = np.broadcast_to(bright_zone, profiles.shape).ravel()
    values = profiles.ravel()[white].astype(np.float64)
    coeffs, *_ = np.linalg.lstsq(at_samples[white], values, rcond=None)
    light = (at_samples @ coeffs).reshape(profiles.shape)
    if not np.all(light > 0.0):
        return profiles  # no sensible field (no white around the marker): leave the levels alone
    return (profiles / light).astype(np.float32)


def _onto_edges(
    a: np.ndarray, b: np.ndarray, along: np.ndarray, offsets: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Each side moved onto its edge: a straight least-squares fit of the offsets along it (pixels)."""
    length, _, n = _frames(a, b)
    ok = np.isfinite(offsets)
    w = ok.astype(np.float64)
    x, y = np.where(ok, along, 0.0), np.where(ok, offsets, 0.0)
    count = w.sum(axis=1)
    mx, my = x.sum(axis=1) / count, y.sum(axis=1) / count
    sxx = (w * (x - mx[:, None]) ** 2).sum(axis=1)
    sxy = (w * (x - mx[:, None]) * (y - my[:, None])).sum(axis=1)
    slope = np.where(sxx > 0.0, sxy / np.maximum(sxx, 1e-12), 0.0)
    at_a = my - slope * mx
    return a + at_a[:, None] * n, b + (at_a + slope * length)[:, None] * n


def _fit_lines(
    a: np.ndarray,
    b: np.ndarray,
    along: np.ndarray,
    offsets: np.ndarray,
    camera_matrix: np.ndarray,
    dist_coeffs: np.ndarray,
) -> tuple[list[np.ndarray], list[float], list[float]] | None:
    """Per side, the robust line through its undistorted edge points, the corner standard deviation
    (px) that the points' scatter implies and the standard deviation of the line's direction (rad)."""
    _, u, n = _frames(a, b)
    ok = np.isfinite(offsets)
    edge_px = (
        a[:, None, :]
        + along[:, :, None] * u[:, None, :]
        + np.where(ok, offsets, 0.0)[:, :, None] * n[:, None, :]
    )
    und = _undistort(edge_px.reshape(-1, 2), camera_matrix, dist_coeffs).reshape(edge_px.shape)
    lines, spreads, angle_stds = [], [], []
    for side in range(4):
        points = und[side][ok[side]]
        fit = _robust_line(points)
        if fit is None:
            return None
        line, residual_norm, used = fit
        lines.append(line)
        spreads.append(residual_norm * float(camera_matrix[0, 0]) * float(np.sqrt(4.0 / max(used, 1))))
        # A line through n points spread evenly over a length L: its direction's variance is
        # sigma² / sum(s²) = 12 sigma² / (n L²).
        extent = float(np.ptp(points @ np.array([-line[1], line[0]])))
        angle_stds.append(residual_norm * float(np.sqrt(12.0 / max(used, 1))) / max(extent, 1e-9))
    return lines, spreads, angle_stds


def _mid_crossings(
    profiles: np.ndarray, across: np.ndarray, dark_zone: np.ndarray, bright_zone: np.ndarray
) -> np.ndarray:
    """Where each profile rises through the mean of its darkest and brightest tenths, nearest the
    middle: a robust, slightly biased locator for centring the area rule's window."""
    ordered = np.sort(profiles, axis=1)
    tenth = max(profiles.shape[1] // 10, 1)
    dark, bright = ordered[:, tenth], ordered[:, -1 - tenth]
    level = 0.5 * (dark + bright)
    above = profiles >= level[:, None]
    change = above[:, 1:] & ~above[:, :-1]
    p0, p1 = profiles[:, :-1], profiles[:, 1:]
    with np.errstate(divide="ignore", invalid="ignore"):
        x = across[:-1] + (level[:, None] - p0) / (p1 - p0) * (across[1] - across[0])
    dist = np.where(change, np.abs(x), np.inf)
    best = np.argmin(dist, axis=1)
    rows = np.arange(profiles.shape[0])
    contrast = bright - dark
    valid = np.isfinite(dist[rows, best]) & (contrast > 0.25 * max(float(np.median(contrast)), 1e-6))
    return np.where(valid, x[rows, best], np.nan)


def _area_offsets(
    profiles: np.ndarray, across: np.ndarray, dark_zone: np.ndarray, bright_zone: np.ndarray
) -> np.ndarray:
    """Per profile (rows, dark inside to bright outside), the edge's offset by the area rule: a step
    at ``e`` normalised to 0..1 integrates to ``end - e`` over ``[start, end]``, whatever symmetric
    blur it went through and wherever the pixel grid samples it (interpolating a crossing instead
    would err by up to a tenth of a pixel with the sampling phase, the same along a whole edge). NaN
    where there is no clear step. The white is taken as flat across the profile: a shadow's penumbra
    on the margin pulls the edge towards the darker side (up to ~0.9 px at 1.3 m below 20 lux);
    normalising by a per-profile slope removed that on clean frames but its noise cost more in the
    light, so it is not done."""
    dark = profiles[:, dark_zone].mean(axis=1)
    bright = profiles[:, bright_zone].mean(axis=1)
    contrast = bright - dark
    with np.errstate(divide="ignore", invalid="ignore"):
        normalised = (profiles - dark[:, None]) / contrast[:, None]
    step = float(across[1] - across[0])
    area = step * (normalised[:, 1:-1].sum(axis=1) + 0.5 * (normalised[:, 0] + normalised[:, -1]))
    offset = float(across[-1]) - area
    valid = (contrast > 0.25 * max(float(np.median(contrast)), 1e-6)) & (
        np.abs(offset) < 0.4 * float(across[-1])
    )
    return np.where(valid, offset, np.nan)


def _peak_offsets(
    profiles: np.ndarray, across: np.ndarray, dark_zone: np.ndarray, bright_zone: np.ndarray
) -> np.ndarray:
    """Per profile, where it is steepest (a parabola through the largest smoothed slope and its
    neighbours). A slope of the light across the edge barely moves the steepest point (by the slope
    times the blur's variance, hundredths of a pixel) where it moves the area rule's edge by the slope
    times the window's length; the price is more noise and a bias with the pixel phase, which the
    area rule does not have."""
    step = float(across[1] - across[0])
    kernel = np.exp(-0.5 * (np.arange(-4, 5) * step / 0.5) ** 2)  # 0.5 px Gaussian
    kernel = (kernel / kernel.sum()).astype(np.float32).reshape(1, -1)
    smooth = cv2.filter2D(profiles.astype(np.float32), -1, kernel, borderType=cv2.BORDER_REPLICATE)
    slope = np.diff(smooth, axis=1)
    centres = 0.5 * (across[:-1] + across[1:])
    inner = slice(2, slope.shape[1] - 2)
    k = np.argmax(slope[:, inner], axis=1) + 2
    rows = np.arange(slope.shape[0])
    y0, y1, y2 = slope[rows, k - 1], slope[rows, k], slope[rows, k + 1]
    curvature = y0 - 2.0 * y1 + y2
    with np.errstate(divide="ignore", invalid="ignore"):
        shift = np.where(curvature < 0.0, 0.5 * (y0 - y2) / curvature, 0.0)
    offset = centres[k] + np.clip(shift, -1.0, 1.0) * step
    contrast = profiles[:, bright_zone].mean(axis=1) - profiles[:, dark_zone].mean(axis=1)
    valid = (contrast > 0.25 * max(float(np.median(contrast)), 1e-6)) & (
        np.abs(offset) < 0.4 * float(across[-1])
    )
    return np.where(valid, offset, np.nan)


def _undistort(points_px: np.ndarray, camera_matrix: np.ndarray, dist_coeffs: np.ndarray) -> np.ndarray:
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 20, 1e-10)
    und = cv2.undistortPoints(
        points_px.reshape(-1, 1, 2).astype(np.float64), camera_matrix, dist_coeffs, criteria=criteria
    )
    return und.reshape(-1, 2)


def _robust_line(points: np.ndarray) -> tuple[np.ndarray, float, int] | None:
    """Total-least-squares line ``[nx, ny, c]``, refitted once without the points beyond three RMS
    (a hand over part of the edge); the RMS residual and the number of points kept."""
    keep = np.ones(len(points), bool)
    for _ in range(2):
        if keep.sum() < 4:
            return None
        p = points[keep]
        centre = p.mean(axis=0)
        q = p - centre
        _, vectors = np.linalg.eigh(q.T @ q)
        normal = vectors[:, 0]  # the direction of least spread
        residual = (points - centre) @ normal
        rms = float(np.sqrt(np.mean(residual[keep] ** 2)))
        keep = np.abs(residual) <= 3.0 * rms + 1e-12
    return np.array([normal[0], normal[1], float(normal @ centre)]), rms, int(keep.sum())


def _intersect(l1: np.ndarray, l2: np.ndarray) -> np.ndarray:
    m = np.array([l1[:2], l2[:2]])
    if abs(float(np.linalg.det(m))) < 1e-12:
        return np.array([np.nan, np.nan])
    return np.linalg.solve(m, np.array([l1[2], l2[2]]))
