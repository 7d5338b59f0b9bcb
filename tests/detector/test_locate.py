"""``sextant locate --csv``: measurements from a file in, estimates out as JSON, bad rows named by line."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np

from tests.detector.samples import l_shape, scan_run, straight


def locate(csv_path: Path, *extra: str) -> subprocess.CompletedProcess[str]:
    argv = [sys.executable, "-m", "sextant", "locate", "--csv", str(csv_path), *extra]
    return subprocess.run(argv, capture_output=True, text=True, timeout=120, check=False)


def write_rssi(path: Path, phone_m: tuple[float, float, float], seed: int) -> None:
    rows, _ = scan_run(l_shape(20.0, 0.5), phone_m, seed)
    lines = [f"{k},{p[0]},{p[1]},{p[2]},PhoneArtifact01,{r}" for k, (p, r) in enumerate(rows)]
    lines = [*lines[::-1], "4,1.0,0.0,0.5,PhoneArtifact01,-200", lines[3]]  # unsorted, sentinel, duplicate
    path.write_text("t, x, y, z, id, rssi_dbm, comment\n" + "\n".join(f"{ln}," for ln in lines) + "\n")


def test_rssi_log_is_cleaned_and_located(tmp_path: Path) -> None:
    csv_path = tmp_path / "phone.csv"
    write_rssi(csv_path, (13.0, 7.0, 0.8), seed=2)
    done = locate(csv_path)
    assert done.returncode == 0, done.stderr
    out = json.loads(done.stdout)["transmitters"]["PhoneArtifact01"]
    assert out["dropped"]["sentinels"] == 1 and out["dropped"]["duplicates"] == 1
    assert any("sorted" in n for n in out["notes"])
    est = np.array(out["sextant"]["position_m"])
    assert np.hypot(est[0] - 13.0, est[1] - 7.0) < 3.0 and out["sextant"]["degenerate"] == ""
    assert len(out["thesis"]["position_m"]) == 3


def test_ranges_on_a_line_report_both_mirror_solutions(tmp_path: Path) -> None:
    rng = np.random.default_rng(5)
    path = straight(30.0, 0.5)
    truth = np.array([18.0, 2.5, 0.5])
    ranges = np.linalg.norm(path - truth, axis=1) + rng.normal(0.0, 0.2, len(path))
    rows = [
        f"{k * 0.5},{p[0]},{p[1]},{p[2]},uwb7,{r:.3f}"
        for k, (p, r) in enumerate(zip(path, ranges, strict=True))
    ]
    (tmp_path / "r.csv").write_text("t,x,y,z,id,range_m\n" + "\n".join(rows) + "\n")
    done = locate(tmp_path / "r.csv")
    assert done.returncode == 0, done.stderr
    est = json.loads(done.stdout)["transmitters"]["uwb7"]["sextant"]
    assert est["degenerate"] == "line" and len(est["alternatives"]) == 2
    best = min(np.hypot(a[0] - 18.0, a[1] - 2.5) for a in est["alternatives"])
    assert best < 0.5
    assert est["horizontal_sigma_m"] > 2.0  # the unknown side is in the uncertainty


def test_bad_rows_are_named_by_line_and_column(tmp_path: Path) -> None:
    cases = {
        "t,x,y,z,id,rssi_dbm\n0,1,2,0,p,-60\n1,1,abc,0,p,-61\n": ":3: column 'y': 'abc' is not a number",
        "t,x,y,id,rssi_dbm\n0,1,2,p,-60\n": ":1: header lacks column(s) z",
        "t,x,y,z,id\n0,1,2,0,p\n": "rssi_dbm or range_m",
        "t,x,y,z,id,range_m\n0,1,2,0,p,5\n1,1,2,0,p\n": ":3: expected 6 columns",
        "t,x,y,z,id,range_m\n0,1,2,0,p,-5\n": ":2: column 'range_m': -5.0 is not a positive distance",
        "t,x,y,z,id,rssi_dbm\n0,1,2,nan,p,-60\n": ":2: column 'z': 'nan' is not finite",
        "t,x,y,z,id,rssi_dbm\n": "no measurement rows",
    }
    for k, (text, message) in enumerate(cases.items()):
        path = tmp_path / f"bad{k}.csv"
        path.write_text(text)
        done = locate(path)
        assert done.returncode == 2 and message in done.stderr, (text, done.stderr)
        assert "Traceback" not in done.stderr
    done = locate(tmp_path / "missing.csv")
    assert done.returncode == 2 and "cannot open" in done.stderr
