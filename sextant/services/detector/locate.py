"""``sextant locate --csv FILE``: run measurements from any source through the estimators, print JSON.

The CSV has a header row naming at least ``t, x, y, z, id`` and one of ``rssi_dbm`` or ``range_m``
(``floor`` and ``robot`` are optional; other columns are ignored). ``t`` is in seconds, positions in
metres. RSSI rows go through the log cleaning of :mod:`measurements` (sentinels, duplicates, unsorted
stamps, the noise floor) and Sextant's robust laterator, beside the thesis's linear least squares;
range rows go to a robust range solve. A straight line of receivers is reported as ambiguous, with
its two mirror solutions. A row that cannot be read stops the command with its line number.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy.optimize import least_squares

from sextant.errors import CommandError
from sextant.services.detector.lateration import (
    LaterationConfig,
    RobustLaterator,
    ThesisLaterator,
    line_geometry,
)
from sextant.services.detector.measurements import RssiLog, clean
from sextant.services.detector.pathloss import PathLossModel

HELP = "locate transmitters from a CSV of measurements (t,x,y,z,id, rssi_dbm or range_m); JSON out"
REQUIRED = ("t", "x", "y", "z", "id")
SIGNALS = ("rssi_dbm", "range_m")
NS_PER_S = 1_000_000_000
RANGE_HUBER_M = 1.0


@dataclass
class Rows:
    """The measurements of one transmitter as read: stamp, position, floor, signal, robot, line."""

    stamp_ns: list[int] = field(default_factory=list)
    position_m: list[tuple[float, float, float]] = field(default_factory=list)
    floor: list[int] = field(default_factory=list)
    value: list[float] = field(default_factory=list)
    robot: list[str] = field(default_factory=list)


def _number(text: str, column: str, where: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise CommandError(f"{where}: column {column!r}: {text!r} is not a number") from None
    if column != SIGNALS[0] and not math.isfinite(value):  # RSSI sentinels like -inf are cleaned later
        raise CommandError(f"{where}: column {column!r}: {text!r} is not finite")
    return value


def read_csv(path: Path) -> tuple[str, dict[str, Rows]]:
    """(signal column, rows per transmitter id). Raises ``CommandError`` naming the line of a bad row."""
    try:
        handle = path.open(newline="", encoding="utf-8-sig")
    except OSError as exc:
        raise CommandError(f"{path}: cannot open: {exc.strerror}") from None
    with handle:
        reader = csv.DictReader(handle, skipinitialspace=True)
        header = [h.strip() for h in reader.fieldnames or []]
        reader.fieldnames = header
        missing = [c for c in REQUIRED if c not in header]
        signals = [c for c in SIGNALS if c in header]
        if missing or not signals:
            need = missing + ([] if signals else ["rssi_dbm or range_m"])
            raise CommandError(
                f"{path}:1: header lacks column(s) {', '.join(need)} (has: {', '.join(header)})"
            )
        if len(signals) == 2:
            raise CommandError(f"{path}:1: give rssi_dbm or range_m, not both")
        signal = signals[0]
        per_id: dict[str, Rows] = {}
        for row in reader:
            where = f"{path}:{reader.line_num}"
            if None in row or any(row.get(c) is None for c in (*REQUIRED, signal)):
                raise CommandError(f"{where}: expected {len(header)} columns, got a different number")
            _add_row(per_id, row, signal, where)
    if not per_id:
        raise CommandError(f"{path}: no measurement rows after the header")
    return signal, per_id


def _add_row(per_id: dict[str, Rows], row: dict[str, str], signal: str, where: str) -> None:
    ident = row["id"].strip()
    if not ident:
        raise CommandError(f"{where}: column 'id' is empty")
    t, x, y, z, value = (_number(row[c].strip(), c, where) for c in ("t", "x", "y", "z", signal))
    if signal == "range_m" and value <= 0.0:
        raise CommandError(f"{where}: column 'range_m': {value} is not a positive distance")
    floor_text = (row.get("floor") or "0").strip()
    floor = _number(floor_text, "floor", where)
    if floor != int(floor):
        raise CommandError(f"{where}: column 'floor': {floor_text!r} is not a whole number")
    rows = per_id.setdefault(ident, Rows())
    rows.stamp_ns.append(round(t * NS_PER_S))
    rows.position_m.append((x, y, z))
    rows.floor.append(int(floor))
    rows.value.append(value)
    rows.robot.append((row.get("robot") or "").strip())


def _point(p: np.ndarray | None) -> list[float] | None:
    return None if p is None else [round(float(v), 3) for v in p]


def locate_rssi(rows: Rows, model: PathLossModel, floor_dbm: float) -> dict[str, Any]:
    """Sextant's robust estimate and the thesis's baseline from one transmitter's RSSI rows."""
    log = RssiLog.from_rows(
        list(zip(rows.stamp_ns, *zip(*rows.position_m, strict=True), rows.floor, rows.value, rows.robot,
                 strict=True))
    )  # fmt: skip
    kept, report = clean(log, floor_dbm)
    out: dict[str, Any] = {
        "rows": report.total,
        "used": len(kept),
        "dropped": {
            "sentinels": report.sentinels,
            "below_floor": report.below_floor,
            "duplicates": report.duplicates,
            "non_finite": report.non_finite,
        },
        "notes": list(report.notes),
    }
    robust = RobustLaterator(model, LaterationConfig())
    thesis = ThesisLaterator(model)
    for p, f, r in zip(kept.position_m, kept.floor, kept.rssi_dbm, strict=True):
        robust.add(p, int(f), float(r))
        thesis.add(p, int(f), float(r))
    est = robust.estimate()
    if est is None:
        out["sextant"] = None
        out["notes"].append("no estimate: the measurements span too little to locate anything")
    else:
        out["sextant"] = {
            "position_m": _point(est.position_m),
            "covariance_m2": [round(float(v), 4) for v in est.covariance_m2.ravel()],
            "horizontal_sigma_m": round(est.horizontal_sigma_m, 3),
            "exponent": round(est.exponent, 3),
            "floor": est.floor,
            "degenerate": est.degenerate,
            "alternatives": [_point(a) for a in est.alternatives],
            "note": est.note,
        }
    out["thesis"] = {"position_m": _point(thesis.estimate())}
    return out


def range_residuals(theta: np.ndarray, q: np.ndarray, r: np.ndarray) -> np.ndarray:
    return np.linalg.norm(q - theta[None, :], axis=1) - r


def locate_ranges(rows: Rows) -> dict[str, Any]:
    """Robust (Huber) range multilateration in the plane, the height taken from the receivers, with
    the mirror solution when the receivers are on a line."""
    q = np.asarray(rows.position_m, float)
    r = np.asarray(rows.value, float)
    out: dict[str, Any] = {"rows": len(r), "used": len(r), "notes": []}
    centre, axis, along_m, across_m = line_geometry(q, np.ones(len(q)))
    if len(r) < 3 or along_m < 0.5:
        out["sextant"] = None
        out["notes"].append("no estimate: fewer than 3 ranges or receivers within 1 m of each other")
        return out
    across = np.array([-axis[1], axis[0]])
    seeds = [centre[:2] + s * float(np.median(r)) * across for s in (1.0, -1.0)] + [centre[:2]]
    # Ranges are 3D: their horizontal part is solved in the plane of the receivers.
    r_xy = np.sqrt(np.maximum(r**2 - (q[:, 2] - centre[2]) ** 2, 0.0))
    fits = [
        least_squares(range_residuals, s, args=(q[:, :2], r_xy), loss="huber", f_scale=RANGE_HUBER_M)
        for s in seeds
    ]
    best = min(fits, key=lambda f: f.cost)
    jac = best.jac
    dof = max(len(r) - 2, 1)
    cov = np.linalg.pinv(jac.T @ jac) * max(2.0 * best.cost / dof, 0.01)
    xy = best.x
    result: dict[str, Any] = {"degenerate": "", "alternatives": []}
    if across_m < 0.3:
        offset = float((xy - centre[:2]) @ across)
        mirror = xy - 2.0 * offset * across
        cov = cov + offset**2 * np.outer(across, across)
        result = {
            "degenerate": "line",
            "alternatives": [_point(np.r_[xy, centre[2]]), _point(np.r_[mirror, centre[2]])],
        }
        xy = 0.5 * (xy + mirror)
        result["note"] = f"degenerate: receivers on a line; mirror solutions {abs(offset):.1f} m either side"
    out["sextant"] = {
        "position_m": _point(np.r_[xy, centre[2]]),
        "covariance_m2": [round(float(v), 4) for v in cov.ravel()],
        "horizontal_sigma_m": round(float(math.sqrt(max(np.linalg.eigvalsh(cov).max(), 0.0))), 3),
        **result,
    }
    return out


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--csv", required=True, type=Path, help="measurements: t,x,y,z,id and rssi_dbm or range_m")
    p.add_argument("--a-dbm", type=float, default=-32.0, help="RSSI at 1 m (eq. 7's a)")
    p.add_argument("--n", type=float, default=2.5, help="path-loss exponent to start from")
    p.add_argument("--sigma-db", type=float, default=6.0, help="RSSI spread about the model")
    p.add_argument("--floor-dbm", type=float, default=-80.0, help="RSSI at or below this is not used")


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("locate", help=HELP, description=__doc__)
    add_arguments(parser)
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    try:
        model = PathLossModel(args.a_dbm, args.n, args.sigma_db)
    except ValueError as exc:
        raise CommandError(f"path-loss model: {exc}") from None
    signal, per_id = read_csv(args.csv)
    results = {}
    for ident, rows in sorted(per_id.items()):
        results[ident] = (
            locate_rssi(rows, model, args.floor_dbm) if signal == "rssi_dbm" else locate_ranges(rows)
        )
    out = {"source": str(args.csv), "signal": signal, "transmitters": results}
    print(json.dumps(out, indent=2))
    return 0
