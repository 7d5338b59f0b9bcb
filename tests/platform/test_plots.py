"""The evaluations' PNG plots: the ink lands where the data are, gaps stay empty."""

import cv2
import numpy as np

from sextant.eval import plots


def _ink(img: np.ndarray) -> np.ndarray:
    return (img < 128).any(axis=2)


def test_a_line_with_a_gap_is_drawn_where_its_points_are(tmp_path) -> None:
    w, h, m = 420, 320, plots.MARGIN
    line = np.array([[0.0, 0.0], [1.0, 1.0], [np.nan, np.nan], [2.0, 0.0], [3.0, 0.0]])
    img = plots.xy_panel([(line, (0, 0, 0), "line")], "t", "x", "y", w, h)
    pad = 0.05 * 3.0, 0.05 * 1.0

    def px(x: float, y: float) -> tuple[int, int]:
        u = m + (x + pad[0]) / (3.0 + 2 * pad[0]) * (w - 2 * m)
        v = h - m - (y + pad[1]) / (1.0 + 2 * pad[1]) * (h - 2 * m)
        return round(v), round(u)

    ink = _ink(img)
    assert ink[px(0.5, 0.5)] and ink[px(2.5, 0.0)]  # on both pieces
    v, u = px(1.5, 0.5)  # between them: the NaN row is a gap, nothing joins (1, 1) to (2, 0)
    assert not ink[v - 2 : v + 3, u - 2 : u + 3].any()
    path = tmp_path / "p.png"
    plots.write_panels(path, [img, img, img])
    grid = cv2.imread(str(path))
    assert grid.shape == (2 * h, 2 * w, 3)
    assert not _ink(grid[h + m + 1 : 2 * h - m - 1, w + m + 1 : 2 * w - m - 1]).any()  # the blank fourth
