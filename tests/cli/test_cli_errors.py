"""The ``sextant`` command line as a user meets it: every command's ``--help`` says what it does, and
wrong input stops it with a message naming what is wrong (exit code 2, no traceback)."""

from __future__ import annotations

import argparse
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from sextant.cli import build_parser

SEXTANT = [sys.executable, "-m", "sextant"]


def sextant(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run([*SEXTANT, *args], capture_output=True, text=True, timeout=60, cwd=cwd)


def commands(parser: argparse.ArgumentParser, path: tuple[str, ...] = ()) -> Iterator[tuple[str, ...]]:
    """The path of every command and sub-command under ``parser``."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, child in action.choices.items():
                yield (*path, name)
                yield from commands(child, (*path, name))


def subparser(path: tuple[str, ...]) -> argparse.ArgumentParser:
    parser = build_parser([])
    for name in path:
        action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
        parser = action.choices[name]
    return parser


ALL_COMMANDS = list(commands(build_parser([])))


def test_there_are_commands_to_check() -> None:
    assert {("run",), ("record",), ("deploy", "install"), ("sim", "make-hall")} <= set(ALL_COMMANDS)


@pytest.mark.parametrize("path", ALL_COMMANDS, ids=" ".join)
def test_every_command_says_what_it_does(path: tuple[str, ...]) -> None:
    description = subparser(path).format_help().split("\n\n")[1]
    assert not description.lstrip().startswith(("positional arguments", "options")), (
        f"`sextant {' '.join(path)} --help` does not say what the command does"
    )


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["run", "sim", "--robot", "r1/x"], "--robot 'r1/x': a robot name is letters, digits"),
        (["run", "sim", "--robot", ""], "--robot '': a robot name"),
        (["deploy", "mote", "--config", "x.toml", "--robot", "*"], "--robot '*'"),
        (["record", "sx//r1", "-o", "x.mcap"], "'sx//r1' is not a Zenoh key expression: "),
        (["record", "sx/r1/**", "-o", "no/such/dir/x.mcap"], "directory"),
        (["record", "sx/r1/**", "-o", "."], "-o .: is a directory"),
        (["record", "sx/r1/**", "-o", "x.mcap", "--duration", "-1"], "--duration -1.0: must be positive"),
        (["sim", "make-hall", "-o", "a-file", "--seed", "1"], "-o a-file: is a file"),
        (["replay", "a-file", "--remap", "sx/r1=sx//r2"], "--remap 'sx/r1=sx//r2': 'sx//r2' is not a Zenoh"),
        (["eval", "gas", "--runs", "1", "--json", "a-file/x.json"], "--json a-file/x.json: cannot make"),
        (["eval", "localization", "--seeds", "1", "--json", "."], "--json .: not a writable file path"),
        (
            ["markers", "detect", "a-file", "--calib", "a-file", "--size-m", "0.1"],
            "a-file: not a camera calibration",
        ),
    ],
)
def test_wrong_input_is_named_without_a_traceback(args: list[str], message: str, tmp_path: Path) -> None:
    (tmp_path / "a-file").write_text("not a directory\n")
    done = sextant(*args, cwd=tmp_path)
    assert done.returncode == 2, done.stderr
    assert message in done.stderr and "Traceback" not in done.stderr, done.stderr
    assert not (tmp_path / "x.mcap").exists()


def test_a_simulator_without_its_venue_names_the_missing_file(tmp_path: Path, write_config) -> None:
    config = write_config('[sim]\nvenue = "no-hall"\n')
    done = sextant("run", "sim", "--robot", "r1", "--config", str(config), cwd=tmp_path)
    assert done.returncode == 2 and "Traceback" not in done.stderr, done.stderr
    assert "[sim]: venue: no-hall/world.dxf does not exist" in done.stderr, done.stderr


def test_the_recorder_service_refuses_a_bad_key_expression(tmp_path: Path, write_config) -> None:
    config = write_config('[recorder]\nkeyexprs = ["sx/r1/"]\n')
    done = sextant("run", "recorder", "--robot", "base", "--config", str(config), cwd=tmp_path)
    assert done.returncode == 2 and "Traceback" not in done.stderr, done.stderr
    assert "[recorder]: keyexprs: 'sx/r1/' is not a Zenoh key expression" in done.stderr, done.stderr
    assert not list(tmp_path.rglob("*.mcap"))


def test_a_service_given_an_unreadable_map_names_it(tmp_path: Path, write_config) -> None:
    (tmp_path / "hall.dxf").write_text("0\nSECTION\nnot a dxf\n")
    config = write_config(f'[estimator]\nmap_path = "{tmp_path / "hall.dxf"}"\n')
    done = sextant("run", "estimator", "--robot", "r1", "--config", str(config), cwd=tmp_path)
    assert done.returncode == 2 and "Traceback" not in done.stderr, done.stderr
    assert f"sextant run: error: {tmp_path / 'hall.dxf'}: not a readable DXF" in done.stderr, done.stderr
