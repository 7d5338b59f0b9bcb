"""PNG plots of evaluation results drawn with OpenCV (matplotlib is not a dependency)."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

W, H, MARGIN = 360, 260, 40


def _histogram(values: np.ndarray, title: str, lo: float, hi: float, bins: int = 20) -> np.ndarray:
    img = np.full((H, W, 3), 255, np.uint8)
    counts, _ = np.histogram(values, bins=bins, range=(lo, hi))
    top = max(int(counts.max()), 1) if counts.size else 1
    bw = (W - 2 * MARGIN) / bins
    for i, c in enumerate(counts):
        x0 = int(MARGIN + i * bw)
        y0 = int(H - MARGIN - (H - 2 * MARGIN) * c / top)
        cv2.rectangle(img, (x0, y0), (int(x0 + bw) - 1, H - MARGIN), (180, 110, 40), -1)
    cv2.line(img, (MARGIN, H - MARGIN), (W - MARGIN, H - MARGIN), (0, 0, 0), 1)
    font = cv2.FONT_HERSHEY_SIMPLEX
    cv2.putText(img, title, (MARGIN, 22), font, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(img, f"{lo:.0f}", (MARGIN - 10, H - MARGIN + 18), font, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(img, f"{hi:.0f} mm", (W - MARGIN - 30, H - MARGIN + 18), font, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(img, f"max count {top}", (W - 140, 22), font, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
    return img


def write_histograms(path: Path, errors_mm: np.ndarray, label: str) -> None:
    """Absolute, x and y error histograms side by side, as the seed's Figure 14."""
    errors_mm = np.asarray(errors_mm, float).reshape(-1, 2)
    mag = np.hypot(errors_mm[:, 0], errors_mm[:, 1])
    span = max(30.0, float(np.ceil(np.percentile(np.abs(errors_mm), 99) / 10) * 10)) if len(mag) else 30.0
    panels = [
        _histogram(mag, f"{label}: |error| (n={len(mag)})", 0.0, span),
        _histogram(errors_mm[:, 0], "x error", -span, span),
        _histogram(errors_mm[:, 1], "y error", -span, span),
    ]
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), np.hstack(panels))


Series = tuple[np.ndarray, tuple[int, int, int], str]
"""(n, 2) points, BGR colour, "line" or "dots"; NaN rows are gaps."""


def xy_panel(
    series: list[Series], title: str, xlabel: str, ylabel: str, w: int = 420, h: int = 320
) -> np.ndarray:
    """One panel of lines and dots on shared, padded axes, labelled with their ranges."""
    img = np.full((h, w, 3), 255, np.uint8)
    pts = [s[0][np.isfinite(s[0]).all(axis=1)] for s in series]
    allp = np.vstack([p for p in pts if len(p)] or [np.zeros((1, 2))])
    lo, hi = allp.min(axis=0), allp.max(axis=0)
    pad = np.maximum((hi - lo) * 0.05, 1e-9)
    lo, hi = lo - pad, hi + pad
    m = MARGIN

    def px(p: np.ndarray) -> np.ndarray:
        u = m + (p[:, 0] - lo[0]) / (hi[0] - lo[0]) * (w - 2 * m)
        v = h - m - (p[:, 1] - lo[1]) / (hi[1] - lo[1]) * (h - 2 * m)
        return np.stack([u, v], axis=1).round().astype(np.int32)

    for (points, colour, style), finite in zip(series, pts, strict=True):
        if style == "dots":
            for u, v in px(finite):
                cv2.circle(img, (int(u), int(v)), 2, colour, -1, cv2.LINE_AA)
            continue
        ok = np.isfinite(points).all(axis=1)
        breaks = np.flatnonzero(np.diff(ok.astype(int)) != 0) + 1
        for run in np.split(np.arange(len(points)), breaks):
            if len(run) > 1 and ok[run[0]]:
                cv2.polylines(img, [px(points[run])], False, colour, 1, cv2.LINE_AA)
    cv2.rectangle(img, (m, m), (w - m, h - m), (0, 0, 0), 1)
    font, k = cv2.FONT_HERSHEY_SIMPLEX, (0, 0, 0)
    cv2.putText(img, title, (m, 22), font, 0.45, k, 1, cv2.LINE_AA)
    cv2.putText(img, f"{xlabel} {lo[0]:.3g} .. {hi[0]:.3g}", (m, h - m + 18), font, 0.38, k, 1, cv2.LINE_AA)
    cv2.putText(img, f"{ylabel} {lo[1]:.3g} .. {hi[1]:.3g}", (m, h - m + 32), font, 0.38, k, 1, cv2.LINE_AA)
    return img


def write_panels(path: Path, panels: list[np.ndarray], columns: int = 2) -> None:
    """Panels of equal size in a grid, written as one PNG."""
    blank = np.full_like(panels[0], 255)
    rows = [panels[i : i + columns] for i in range(0, len(panels), columns)]
    rows = [r + [blank] * (columns - len(r)) for r in rows]
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), np.vstack([np.hstack(r) for r in rows]))
