"""``sextant eval marker``: recognition rate per margin × material × lux at 2 m (the seed's Figure 10).

The simulated sensor is easier than the seed's: its thin-margin failures are not reproduced, and the
figure is labelled so."""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import asdict

from sextant.drivers.sim.camera import MATERIALS as SURFACES
from sextant.drivers.sim.camera import ImagingConfig, lighting_for_lux
from sextant.paths import git_commit
from sextant.services.docking.evaluation import recognition_rate
from sextant.services.docking.markers import MarkerDetectorConfig

HELP = "marker recognition rate at 2 m per margin, material and lux (seed 003 Fig. 10; simulated sensor)"
MARGINS_M = (0.015, 0.02, 0.025, 0.03)
MATERIALS = ("matte", "wrba", "paper")
LUX = (7.0, 30.0, 70.0, 90.0)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--frames", type=int, default=50, help="frames per case (seed: 1500)")
    parser.add_argument("--seed", type=int, default=1000)
    parser.add_argument("--json", help="write the rates here")


def run(args: argparse.Namespace) -> int:
    t0 = time.time()
    rows = []
    for material in MATERIALS:
        for margin in MARGINS_M:
            rates = [recognition_rate(margin, material, lux, args.frames, args.seed) for lux in LUX]
            rows.append(
                {
                    "material": material,
                    "margin_m": margin,
                    "rates": dict(zip(map(str, LUX), rates, strict=True)),
                }
            )
            print(
                f"{material:6} margin {margin * 100:4.1f} cm: "
                + "  ".join(f"{lx:.0f} lux {r:6.1%}" for lx, r in zip(LUX, rates, strict=True))
            )
    result = {
        "cases": rows,
        "label": "simulated sensor: easier than the seed's; thin-margin failures of Fig. 10 not reproduced",
        "conditions": {
            "distance_m": 2.0,
            "frames": args.frames,
            "seed": args.seed,
            "git_commit": git_commit(),
            "git_dirty": "not checked (uncommitted changes are possible)",
            "imaging": asdict(ImagingConfig()),
            "materials": {name: asdict(SURFACES[name]) for name in MATERIALS},
            "lighting": {str(lux): asdict(lighting_for_lux(lux)) for lux in LUX},
            "detector": asdict(MarkerDetectorConfig()),
            "exposure": "the camera's auto exposure on the whole frame (no metering on the marker)",
            "wall_time_s": round(time.time() - t0, 1),
        },
    }
    if args.json:
        with open(args.json, "w", encoding="utf-8") as f:
            json.dump(result, f, indent=2)
    return 0
