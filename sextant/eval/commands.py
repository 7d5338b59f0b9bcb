"""The ``eval`` command: one subcommand per registered evaluation (see :mod:`sextant.eval`)."""

from __future__ import annotations

import argparse
import importlib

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
        p.set_defaults(func=module.run)
