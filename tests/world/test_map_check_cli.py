"""``sextant map check`` as a user runs it: a separate process, its output and exit code."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from .samples import every_kind, save
from .test_map_errors import broken_drawing


def sextant(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "sextant.cli", *args], capture_output=True, text=True, timeout=120, check=False
    )


def test_a_good_map_passes_with_a_summary(tmp_path: Path) -> None:
    path = save(every_kind(1), tmp_path / "good.dxf")
    done = sextant("map", "check", str(path))
    assert done.returncode == 0, done.stderr
    assert "units Inches ($INSUNITS=1" in done.stdout
    assert "wall 3, pillar 3, glass 1, door 2" in done.stdout
    assert "ignored layers: E-POWER (2)" in done.stdout
    assert "unusable entities: 0" in done.stdout


def test_a_broken_map_fails_naming_each_handle_and_layer(tmp_path: Path) -> None:
    made = broken_drawing(tmp_path / "broken.dxf")
    done = sextant("map", "check", str(tmp_path / "broken.dxf"))
    assert done.returncode == 1
    assert f"unusable entities: {len(made)}" in done.stdout
    for handle, layer in made.values():
        assert f"handle {handle} layer {layer!r}" in done.stdout


def test_json_output_and_layer_names_from_the_command_line(tmp_path: Path) -> None:
    path = save(every_kind(4), tmp_path / "good.dxf")
    done = sextant("map", "check", str(path), "--json", "--layers", "OBSTACLES=E-POWER")
    assert done.returncode == 0, done.stderr
    summary = json.loads(done.stdout)
    assert summary["counts"]["obstacle"] == 2 and summary["ignored_layers"] == {"OBSTACLES": 1}
    assert summary["bounds_m"]["x_max"] == 75.3 and summary["errors"] == []


def test_layer_names_that_hold_nothing_or_an_unknown_unit_are_refused(tmp_path: Path) -> None:
    path = save(every_kind(1), tmp_path / "good.dxf")
    done = sextant("map", "check", str(path), "--layers", "WALLS=A-WALL")
    assert done.returncode == 1
    assert (
        "nothing on the layers you named: WALLS=A-WALL (the file's unused layers: E-POWER, WALLS)"
        in done.stderr
    )
    done = sextant("map", "check", str(path), "--units", "furlongs")
    assert done.returncode == 2 and "invalid choice: 'furlongs'" in done.stderr


def test_unreadable_input_is_exit_code_2(tmp_path: Path) -> None:
    done = sextant("map", "check", str(tmp_path / "none.dxf"))
    assert done.returncode == 2 and "cannot read" in done.stderr
    done = sextant("map", "check", str(tmp_path / "none.dxf"), "--layers", "WALLZ=x")
    assert done.returncode == 2 and "unknown layer role" in done.stderr


def test_generated_hall_from_the_command_line_passes_the_check(tmp_path: Path) -> None:
    done = sextant("sim", "make-hall", "-o", str(tmp_path / "hall"), "--seed", "1", "--sticks", "5")
    assert done.returncode == 0, done.stderr
    assert sorted(p.name for p in (tmp_path / "hall").iterdir()) == [
        "map.dxf",
        "mission.xml",
        "world.dxf",
        "world.json",
    ]
    assert json.loads((tmp_path / "hall" / "world.json").read_text())["fair"]["stands"] == 246
    for name in ("world.dxf", "map.dxf"):
        check = sextant("map", "check", str(tmp_path / "hall" / name), "--json")
        assert check.returncode == 0, check.stdout
        assert json.loads(check.stdout)["counts"]["pillar"] == 20
