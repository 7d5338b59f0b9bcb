"""``sextant map check FILE.dxf``: what a DXF map holds for Sextant, and what in it is unusable.

Exit code 0 when every entity on a Sextant layer can be used, 1 when some cannot (each listed with
handle and layer) or when no Sextant layer holds anything (wrong layer names), 2 when the file cannot
be read at all.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from sextant.errors import CommandError
from sextant.world.map import UNIT_ALIASES, LayerConfig, MapReadError, WorldMap, read_dxf


def register(subparsers: argparse._SubParsersAction) -> None:
    map_parser = subparsers.add_parser("map", help="DXF maps")
    map_sub = map_parser.add_subparsers(dest="map_command", required=True, metavar="ACTION")
    check = map_sub.add_parser("check", help="summarise a DXF map and list unusable entities")
    check.add_argument("file", help="DXF file")
    check.add_argument("--layers", default="", help="layer names, e.g. WALLS=MyWalls,PILLARS=Columns")
    check.add_argument("--layers-file", help="TOML file with a [layers] table")
    check.add_argument(
        "--units",
        default="mm",
        type=str.lower,
        choices=list(UNIT_ALIASES),
        help="unit of a file without $INSUNITS (default mm)",
    )
    check.add_argument("--json", action="store_true", help="print the summary as JSON")
    check.set_defaults(func=run_check)
    from sextant.services.estimator import survey_command  # the venue survey: the estimator's batch

    survey_command.register(map_sub)


def run_check(args: argparse.Namespace) -> int:
    try:
        layers = LayerConfig.from_toml(args.layers_file) if args.layers_file else LayerConfig()
        layers = LayerConfig.parse(args.layers, layers)
        world = read_dxf(args.file, layers, strict=False, assume_units=args.units)
    except (ValueError, OSError, MapReadError) as exc:
        raise CommandError(str(exc)) from exc
    summary = summarise(world)
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print(format_summary(summary))
    empty = [
        f"{role.upper()}={getattr(layers, role)}"
        for role, kind in COUNT_OF_ROLE.items()
        if getattr(layers, role) != getattr(LayerConfig(), role) and not summary["counts"][kind]
    ]
    if empty:
        found = ", ".join(summary["ignored_layers"]) or "none"
        msg = f"nothing on the layers you named: {', '.join(empty)} (the file's unused layers: {found})"
        print(msg, file=sys.stderr)
        return 1
    return 1 if world.report.errors else 0


COUNT_OF_ROLE = {
    "walls": "wall", "pillars": "pillar", "grid": "grid", "doors": "door", "glass": "glass",
    "obstacles": "obstacle", "sliding": "sliding", "sticks": "stick", "buildings": "building",
    "ground": "ground", "tracks": "tracks",
}  # fmt: skip
"""LayerConfig field -> its key in ``WorldMap.counts()``."""


def summarise(world: WorldMap) -> dict[str, Any]:
    report = world.report
    x0, y0, x1, y1 = world.bounds_m()
    return {
        "file": report.source,
        "dxf_version": report.dxf_version,
        "units": report.units,
        "insunits": report.insunits,
        "unit_m": report.unit_m,
        "counts": world.counts(),
        "bounds_m": None if x0 != x0 else {"x_min": x0, "y_min": y0, "x_max": x1, "y_max": y1},
        "ignored_layers": dict(report.ignored_layers),
        "ignored_types": dict(report.ignored_types),
        "errors": [
            {"handle": e.handle, "layer": e.layer, "type": e.dxftype, "message": e.message}
            for e in report.errors
        ],
    }


def format_summary(s: dict[str, Any]) -> str:
    lines = [
        f"{s['file']}: DXF {s['dxf_version']}, units {s['units']} ($INSUNITS={s['insunits']}, "
        f"1 unit = {s['unit_m']:g} m)",
        "counts: " + ", ".join(f"{k} {v}" for k, v in s["counts"].items()),
    ]
    b = s["bounds_m"]
    if b is None:
        lines.append("bounds: empty map")
    else:
        w, h = b["x_max"] - b["x_min"], b["y_max"] - b["y_min"]
        lines.append(
            f"bounds: x {b['x_min']:.3f} .. {b['x_max']:.3f} m, y {b['y_min']:.3f} .. {b['y_max']:.3f} m"
            f" ({w:.2f} x {h:.2f} m)"
        )
    ignored = ", ".join(f"{k} ({v})" for k, v in s["ignored_layers"].items()) or "none"
    lines.append(f"ignored layers: {ignored}")
    types = ", ".join(f"{k} ({v})" for k, v in s["ignored_types"].items()) or "none"
    lines.append(f"ignored entity types: {types}")
    lines.append(f"unusable entities: {len(s['errors'])}")
    lines += [f"  handle {e['handle']} layer {e['layer']!r} {e['type']}: {e['message']}" for e in s["errors"]]
    return "\n".join(lines)
