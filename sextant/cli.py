"""The ``sextant`` command line: one entry point, each command registered by the package it belongs to."""

from __future__ import annotations

import argparse
import importlib
import logging
import sys

from sextant.errors import CommandError
from sextant.services.bus.config import ConfigError

COMMANDS: dict[str, str] = {
    "run": "sextant.services.bus.commands",
    "demo": "sextant.services.bus.commands",
    "record": "sextant.services.recorder.commands",
    "replay": "sextant.services.recorder.commands",
    "info": "sextant.services.recorder.commands",
    "map": "sextant.world.commands",
    "sim": "sextant.drivers.sim.venues.commands",
    "drivers": "sextant.drivers.commands",
    "eval": "sextant.eval.commands",
    "locate": "sextant.services.detector.locate",
    "mission": "sextant.services.mission.commands",
    "calibrate": "sextant.services.docking.commands",
    "markers": "sextant.services.docking.commands",
    "deploy": "sextant.deploy.commands",
    "certs": "sextant.deploy.commands",
    "operators": "sextant.services.ui.commands",
}
"""Command → module whose ``register(subparsers)`` adds it (and its siblings); the handler it sets as
``func`` returns the exit code. Only the module of the command given is imported, so that a service
process does not pay for every other command's imports (scipy, OpenCV, ezdxf) when it starts."""


def build_parser(argv: list[str] | None = None) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="sextant", description="Sextant localisation and fusion stack")
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    words = [a for a in (sys.argv[1:] if argv is None else argv) if not a.startswith("-")]
    chosen = COMMANDS.get(words[0]) if words else None
    for name in [chosen] if chosen else dict.fromkeys(COMMANDS.values()):
        importlib.import_module(name).register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser(argv).parse_args(argv)
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.INFO,
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
    )
    try:
        return int(args.func(args) or 0)
    except (CommandError, ConfigError) as exc:
        print(f"sextant {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
