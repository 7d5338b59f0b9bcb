"""``sextant sim make-hall | make-campus | make-building -o DIR --seed N``: write a generated venue.

Each writes ``world.dxf`` (truth), ``map.dxf`` (the map the robot is given), ``world.json`` (truth
for the simulator and the evaluator only) and, for the hall, ``mission.xml``. The building writes
one folder per floor. The same seed writes byte-identical files.
"""

from __future__ import annotations

import argparse
import dataclasses
from collections.abc import Callable
from pathlib import Path
from typing import Any

from sextant.errors import CommandError

from .building import BuildingConfig, make_building
from .campus import CampusConfig, make_campus
from .common import Venue, write_venue
from .given import GivenMapConfig
from .hall import HallConfig, make_hall


def register(subparsers: argparse._SubParsersAction) -> None:
    sim = subparsers.add_parser("sim", help="simulator: generated venues").add_subparsers(
        dest="sim_command", required=True, metavar="ACTION"
    )
    makers: dict[str, tuple[str, Callable[[argparse.Namespace], Venue]]] = {
        "make-hall": ("exhibition hall with a fair and its mission (marking seed)", _hall),
        "make-campus": ("campus with buildings, doors and 50/250/520 m tracks (outdoor seed)", _campus),
        "make-building": ("multi-floor building with phones and gas (SubT seed)", _building),
    }
    for name, (help_text, make) in makers.items():
        p = sim.add_parser(name, help=help_text)
        p.add_argument("-o", "--out", required=True, type=Path, help="output directory")
        p.add_argument("--seed", type=int, default=0, help="random seed (reported figures use >= 1000)")
        p.add_argument(
            "--perfect-map",
            action="store_true",
            help="give the robot the world itself (less temporary objects); results must say so",
        )
        if name == "make-hall":
            p.add_argument("--sticks", type=int, default=0, help="grid points with a stick standing on them")
        p.set_defaults(func=_runner(make))


def _runner(make: Callable[[argparse.Namespace], Venue]) -> Callable[[argparse.Namespace], int]:
    def run(args: argparse.Namespace) -> int:
        if args.out.exists() and not args.out.is_dir():
            raise CommandError(f"-o {args.out}: is a file, not a directory for the venue")
        venue = make(args)
        files = write_venue(args.out, venue)
        for floor in venue.floors:
            counts = ", ".join(f"{k} {v}" for k, v in floor.world.counts().items() if v)
            print(f"{venue.kind} {floor.name}: {counts}")
        print("\n".join(str(f) for f in files))
        return 0

    return run


def _given(args: argparse.Namespace) -> dict[str, Any]:
    return {"given": GivenMapConfig.perfect() if args.perfect_map else GivenMapConfig()}


def _hall(args: argparse.Namespace) -> Venue:
    return make_hall(dataclasses.replace(HallConfig(sticks=args.sticks), **_given(args)), args.seed)


def _campus(args: argparse.Namespace) -> Venue:
    return make_campus(CampusConfig(**_given(args)), args.seed)


def _building(args: argparse.Namespace) -> Venue:
    return make_building(BuildingConfig(**_given(args)), args.seed)
