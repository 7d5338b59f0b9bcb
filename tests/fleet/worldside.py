"""What ``sextant run sim`` leaves out of the simulated world, for the fleet scenario, in a robot's
namespace: the robot's Wi-Fi card hearing phones (:class:`sextant.drivers.sim.wifi.WifiScanner`, one scan
per simulated second, published as the wifi driver would, at ``sx/<robot>/wifi``), and a note of where the
robot truly stands and of the simulated time (``--truth-file``, ``{"pose": [x, y, yaw], "stamp_ns"}``,
rewritten twice a second), so that a simulator restarted after a SIGKILL resumes there and then, as a
real robot would still stand where its drivers died, and its clock would not jump back. This is the world's
side: it alone reads the truth; no service under test does.

``worldside.py --robot r3 --truth-file F [--phone X,Y]...`` prints ``world up`` once subscribed.
"""

from __future__ import annotations

import argparse
import json
import threading
import time
from pathlib import Path

import numpy as np
from google.protobuf.message import Message

from sextant.drivers.sim.wifi import WifiConfig, WifiScanner, make_phone
from sextant.schemas import GroundTruthPose
from sextant.services.bus.session import Bus, BusConfig

NS = 1_000_000_000
ANTENNA_Z_M = 0.5


class World:
    def __init__(self, bus: Bus, scanner: WifiScanner | None, truth_file: Path) -> None:
        self.bus = bus
        self.scanner = scanner
        self.truth_file = truth_file
        self.lock = threading.Lock()
        self.latest: GroundTruthPose | None = None
        self.next_scan_ns = 0

    def on_truth(self, _key: str, msg: Message) -> None:
        assert isinstance(msg, GroundTruthPose)
        with self.lock:
            self.latest = msg

    def step(self) -> None:
        with self.lock:
            truth = self.latest
        if truth is None:
            return
        stamp = truth.header.stamp_ns
        if self.scanner is not None and stamp >= self.next_scan_ns:
            self.next_scan_ns = stamp + NS
            self.bus.publish("wifi", self.scanner.measure(stamp, (truth.x_m, truth.y_m, ANTENNA_Z_M), 0))

    def note_truth(self) -> None:
        with self.lock:
            truth = self.latest
        if truth is not None:
            tmp = self.truth_file.with_suffix(".tmp")
            note = {"pose": [truth.x_m, truth.y_m, truth.yaw_rad], "stamp_ns": truth.header.stamp_ns}
            tmp.write_text(json.dumps(note))
            tmp.replace(self.truth_file)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--robot", required=True)
    parser.add_argument("--truth-file", type=Path, required=True)
    parser.add_argument("--phone", action="append", default=[], help="x_m,y_m of a phone (repeatable)")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--connect", default="tcp/127.0.0.1:7447")
    args = parser.parse_args()
    rng = np.random.default_rng(args.seed)
    phones = [make_phone(*map(float, p.split(",")), 0.8, 0, rng) for p in args.phone]
    # The hall's few pillars are left out of the radio model: open space, line of sight.
    scanner = WifiScanner(phones, {}, WifiConfig(), rng) if phones else None
    with Bus.open(BusConfig(mode="client", connect=[args.connect]), args.robot, "wifi") as bus:
        world = World(bus, scanner, args.truth_file)
        bus.subscribe_stream("truth", world.on_truth)
        print("world up", flush=True)
        last_note = 0.0
        while True:
            world.step()
            if time.monotonic() - last_note > 0.5:
                world.note_truth()
                last_note = time.monotonic()
            time.sleep(0.05)


if __name__ == "__main__":
    main()
