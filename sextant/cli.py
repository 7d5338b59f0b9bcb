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
    _describe(parser)
    return parser


def _describe(parser: argparse.ArgumentParser) -> None:
    """A command's ``--help`` opens with what it does: its one-line help, unless it has a description."""
    for action in (a for a in parser._actions if isinstance(a, argparse._SubParsersAction)):
        helps = {choice.dest: choice.help or "" for choice in action._choices_actions}
        for name, child in action.choices.items():
            text = helps.get(name, "")
            if child.description is None and text:
                child.description = f"{text[0].upper()}{text[1:]}."
            _describe(child)


USER_ERRORS: dict[str, str] = {"sextant.world.map": "MapReadError"}
"""Module → exception of a user's file that is not a :class:`CommandError` (a DXF that cannot be used),
printed like one. Looked up only in modules the command imported: the command line imports none of them."""


def _is_user_error(exc: Exception) -> bool:
    for module, name in USER_ERRORS.items():
        cls = getattr(sys.modules.get(module), name, None)
        if isinstance(cls, type) and isinstance(exc, cls):
            return True
    return False


def _check_robot(args: argparse.Namespace) -> None:
    """``--robot`` becomes a chunk of every key the process uses: refuse one Zenoh would refuse later."""
    robot = getattr(args, "robot", None)
    if isinstance(robot, str):
        from sextant.services.bus.streams import robot_name_problem

        if problem := robot_name_problem(robot):
            raise CommandError(f"--robot {robot!r}: {problem}")


def main(argv: list[str] | None = None) -> int:
    args = build_parser(argv).parse_args(argv)
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.INFO,
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
    )
    try:
        _check_robot(args)
        return int(args.func(args) or 0)
    except (CommandError, ConfigError) as exc:
        print(f"sextant {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    except Exception as exc:
        if not _is_user_error(exc):
            raise
        print(f"sextant {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
