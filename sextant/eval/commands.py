"""The ``eval`` command: one subcommand per registered evaluation (see :mod:`sextant.eval`)."""

from __future__ import annotations

import argparse
import functools
import importlib
import os
import sys
from collections.abc import Callable
from pathlib import Path

EVALS: dict[str, str] = {
    "docking": "sextant.services.docking.evaluation",
    "marker": "sextant.services.docking.eval_marker",
    "localization": "sextant.eval.localization",
    "hall": "sextant.eval.marking",
    "outdoor": "sextant.eval.outdoor",
    "rf": "sextant.eval.rf",
    "gas": "sextant.eval.gas",
}
"""Evaluation name -> module with ``HELP``, ``add_arguments(parser)`` and ``run(args)``."""


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("eval", help="measure a system the way EVALUATION.md prescribes")
    sub = parser.add_subparsers(dest="eval_name", required=True, metavar="EVALUATION")
    for name, module_name in EVALS.items():
        module = importlib.import_module(module_name)
        p = sub.add_parser(name, help=module.HELP)
        module.add_arguments(p)
        p.set_defaults(func=functools.partial(_checked_output, module.run))


def _checked_output(run: Callable[[argparse.Namespace], int], args: argparse.Namespace) -> int:
    """Make sure ``--json``'s folder exists and is writable before an evaluation that may take hours."""
    out = getattr(args, "json", None)
    if out is not None:
        folder = Path(out).parent
        try:
            folder.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            print(f"sextant eval: --json {out}: cannot make its folder: {exc}", file=sys.stderr)
            return 2
        if Path(out).is_dir() or not os.access(folder, os.W_OK):
            print(f"sextant eval: --json {out}: not a writable file path", file=sys.stderr)
            return 2
    return run(args)
