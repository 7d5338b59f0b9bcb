"""Simulator benchmark: real-time factor of one hall robot (laser, odometry, bumpers, battery, printer)
on one core, and laser ray casts per second against the full generated hall.

    python benchmarks/sim.py [--seconds 120] [--json OUT]
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

from sextant.drivers.sim.robot import SimConfig, SimRobot
from sextant.drivers.sim.venues.common import write_venue
from sextant.drivers.sim.venues.hall import make_hall
from sextant.paths import git_commit
from sextant.schemas import PrintTrigger, VelocityCommand

ROOT = Path(__file__).resolve().parent.parent
NS = 1_000_000_000


def real_time_factor(venue: Path, sim_seconds: float, config: SimConfig) -> dict:
    robot = SimRobot(config, "r1", 0)
    counts: dict[str, int] = {}
    t0 = time.perf_counter()
    steps = int(sim_seconds * 10)
    for i in range(steps):  # a gentle S-curve through the middle of the hall, printing every 2 s
        robot.command(VelocityCommand(linear_mps=0.5, angular_radps=0.15 if (i // 100) % 2 else -0.15))
        if i % 20 == 0:
            robot.print_trigger(PrintTrigger(symbol="cross"))
        for stream, _ in robot.advance((i + 1) * NS // 10):
            counts[stream] = counts.get(stream, 0) + 1
    wall = time.perf_counter() - t0
    return {"sim_s": sim_seconds, "wall_s": wall, "real_time_factor": sim_seconds / wall, "messages": counts}


def main() -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--seconds", type=float, default=120.0, help="simulated seconds")
    parser.add_argument("--seed", type=int, default=1000)
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        venue = Path(tmp)
        write_venue(venue, make_hall(seed=args.seed))
        start = [245.0, 50.0, 0.0]
        rows = {
            f"hall robot, scans at {hz:g} Hz": real_time_factor(
                venue, args.seconds, SimConfig(venue=venue, seed=args.seed, start=start, scan_rate_hz=hz)
            )
            for hz in (5.0, 10.0, 37.5)
        }
    print(f"{'case':32} {'sim s':>7} {'wall s':>7} {'x real time':>12}")
    for name, r in rows.items():
        print(f"{name:32} {r['sim_s']:7.0f} {r['wall_s']:7.2f} {r['real_time_factor']:12.1f}")
    print("laser ray casts per second: python benchmarks/sim_laser.py")
    if args.json:
        conditions = {"seed": args.seed, "git_commit": git_commit(), "python": sys.version.split()[0]}
        args.json.write_text(json.dumps({"rows": rows, "conditions": conditions}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
