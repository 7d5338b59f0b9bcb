"""Fleet soak: four robots and the base as deployed (mutual TLS, access control, a router per host) in
network namespaces, records flowing from every robot while one robot's link after another is cut.

``sudo python benchmarks/fleet_soak.py --duration-s 1800 --json out/fleet_soak.json``

Every ``--cut-every-s`` the next robot (in turn) loses its link for ``--cut-s``; ``--fallback`` adds a
480 bit/s fallback radio per robot (its mote bridge, the base's fallback router), whose long lease once
made recovery after a cut slow. Printed: per robot the
records sent (stored in its outbox), received (stored by the base), lost, duplicated; and per
reconnection the recovery time: from the link coming back until the base holds every record the robot
had stored before that moment. Targets: 0 lost, 0 duplicated, recovery within 2 s. Needs root and
iproute2 (namespaces); the JSON carries the conditions, including the machine's load.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import statistics
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from sextant.paths import git_commit
from tests.conftest import Processes
from tests.fleet.deployed import Deployed, stored
from tests.fleet.netns import Fabric, available

TARGET_RECOVERY_S = 2.0
FALLBACK_RATE_BIT_S = 480


@dataclass
class RobotLog:
    """The producer's ``appended K`` lines, read on a thread of ours."""

    last: int = 0
    lock: threading.Lock = field(default_factory=threading.Lock)

    def follow(self, stream) -> None:
        def read() -> None:
            for line in stream:
                match = re.match(r"appended (\d+)", line)
                if match:
                    with self.lock:
                        self.last = max(self.last, int(match.group(1)))

        threading.Thread(target=read, daemon=True).start()

    def appended(self) -> int:
        with self.lock:
            return self.last


def soak(args: argparse.Namespace) -> dict:
    robots = [f"r{i}" for i in range(1, args.robots + 1)]
    procs = Processes()
    tmp = Path(tempfile.mkdtemp(prefix="fleet-soak-"))
    cuts: list[dict] = []
    logs = {name: RobotLog() for name in robots}
    started = time.monotonic()
    try:
        with Fabric(robots=args.robots, narrow=args.fallback) as fabric:
            for radio in fabric.narrow_links:
                radio.shape(FALLBACK_RATE_BIT_S)
            fleet = Deployed(fabric, procs, tmp)
            fleet.start_base()
            for name in robots:
                fleet.start_robot(name)
                logs[name].follow(fleet.sender(name, 10**9, args.rate_hz).stdout)
            inbox = fleet.inbox_path
            t0 = time.monotonic()
            turn = 0
            while time.monotonic() - t0 + args.cut_every_s <= args.duration_s:
                time.sleep(args.cut_every_s - args.cut_s)
                name = robots[turn % len(robots)]
                link = fabric.links[turn % len(robots)]
                turn += 1
                link.cut()
                time.sleep(args.cut_s)
                link.restore()
                back = time.monotonic()
                target = logs[name].appended()
                recovery = None
                while time.monotonic() - back < 60:
                    got = stored(inbox, name)
                    if got and max(got) >= target and len(got) >= target:
                        recovery = time.monotonic() - back
                        break
                    time.sleep(0.05)
                cuts.append({"robot": name, "cut_s": args.cut_s, "records_before": target,
                             "recovery_s": recovery})  # fmt: skip
                print(f"cut {turn}: {name} {args.cut_s:.0f} s, {target} records, recovered "
                      f"{'never' if recovery is None else f'{recovery:.2f} s'}", flush=True)  # fmt: skip
            for sender in [p for p in procs.procs if "producer.py" in " ".join(p.args)]:
                sender.kill()  # stop producing; then let everything stored arrive
            time.sleep(1.0)
            drain_start = time.monotonic()
            sent = {name: logs[name].appended() for name in robots}
            while time.monotonic() - drain_start < 30:
                if all(len(set(stored(inbox, n))) >= sent[n] for n in robots):
                    break
                time.sleep(0.2)
            # (a producer killed mid-append may have stored one record it did not print; counted as sent)
            per_robot = {}
            for name in robots:
                got = stored(inbox, name)
                sent_n = max(sent[name], max(got, default=0))
                per_robot[name] = {"sent": sent_n, "received": len(set(got)),
                                   "lost": len(set(range(1, sent_n + 1)) - set(got)),
                                   "duplicated": len(got) - len(set(got)),
                                   "in_order": got == sorted(got)}  # fmt: skip
    finally:
        procs.kill_all()
    recoveries = [c["recovery_s"] for c in cuts if c["recovery_s"] is not None]
    return {
        "robots": per_robot,
        "cuts": cuts,
        "summary": {
            "sent": sum(r["sent"] for r in per_robot.values()),
            "received": sum(r["received"] for r in per_robot.values()),
            "lost": sum(r["lost"] for r in per_robot.values()),
            "duplicated": sum(r["duplicated"] for r in per_robot.values()),
            "reconnections": len(cuts),
            "never_recovered": len(cuts) - len(recoveries),
            "recovery_s_mean": statistics.mean(recoveries) if recoveries else None,
            "recovery_s_max": max(recoveries) if recoveries else None,
            "recovery_within_target": sum(r <= TARGET_RECOVERY_S for r in recoveries),
        },
        "conditions": {
            "duration_s": args.duration_s,
            "robots": args.robots,
            "rate_hz_per_robot": args.rate_hz,
            "cut_every_s": args.cut_every_s,
            "cut_s": args.cut_s,
            "link": "veth, TLS between routers",
            "fallback_radio": f"veth tbf {FALLBACK_RATE_BIT_S} bit/s, mote bridge" if args.fallback else None,
            "target_recovery_s": TARGET_RECOVERY_S,
            "commit": git_commit(),
            "wall_clock_s": time.monotonic() - started,
            "load_average_at_end": os.getloadavg(),
            "cpus": os.cpu_count(),
        },
    }


def print_table(result: dict) -> None:
    print(f"\n{'robot':<6} {'sent':>6} {'received':>9} {'lost':>5} {'duplicated':>11} {'in order':>9}")
    for name, r in result["robots"].items():
        print(f"{name:<6} {r['sent']:>6} {r['received']:>9} {r['lost']:>5} {r['duplicated']:>11} "
              f"{'yes' if r['in_order'] else 'NO':>9}")  # fmt: skip
    s = result["summary"]
    print(f"{'all':<6} {s['sent']:>6} {s['received']:>9} {s['lost']:>5} {s['duplicated']:>11}")
    if s["recovery_s_max"] is None:
        print(f"\nreconnections: {s['reconnections']}, none recovered")
        return
    print(f"\nreconnections: {s['reconnections']}, never recovered: {s['never_recovered']}, "
          f"recovery mean {s['recovery_s_mean']:.2f} s, max {s['recovery_s_max']:.2f} s, "
          f"{s['recovery_within_target']} within {TARGET_RECOVERY_S:.0f} s")  # fmt: skip


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--duration-s", type=float, default=1800.0, help="soak length (the issue: 30 min)")
    parser.add_argument("--robots", type=int, default=4)
    parser.add_argument("--rate-hz", type=float, default=2.0, help="records per second per robot")
    parser.add_argument("--cut-every-s", type=float, default=60.0)
    parser.add_argument("--cut-s", type=float, default=20.0)
    parser.add_argument("--fallback", action="store_true",
                        help=f"also a {FALLBACK_RATE_BIT_S} bit/s fallback radio per robot, its mote bridge, "
                             "and the base's fallback router")  # fmt: skip
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    if args.cut_s >= args.cut_every_s:
        parser.error("--cut-s must be shorter than --cut-every-s")
    reason = available()
    if reason:
        print(f"fleet soak needs network namespaces: {reason}", file=sys.stderr)
        return 2
    result = soak(args)
    print_table(result)
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(result, indent=2))
    s = result["summary"]
    return 0 if s["lost"] == 0 and s["duplicated"] == 0 and s["never_recovered"] == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
