"""The operator at the base, for the fleet scenario: a client of the base's router (loopback).

``operator.py STATUS_JSON`` writes what the operator's page shows of each robot's pose to STATUS_JSON
five times a second, as ``{robot: {"n": poses received, "last_s": wall time of the last, "pose": [x_m,
y_m, yaw_rad], "status": PoseStatus}}``, and prints ``watching`` once subscribed. Each line
``pose ROBOT X Y YAW`` on its standard input is the operator's click: an ``InitialPose`` for ROBOT,
through the base's access control (only the base may give it); it prints ``clicked ROBOT``.
"""

from __future__ import annotations

import json
import sys
import threading
import time
from pathlib import Path

from google.protobuf.message import Message

from sextant.schemas import InitialPose, PoseEstimate
from sextant.services.bus.session import Bus, BusConfig

BASE_LOCAL = "tcp/127.0.0.1:7448"
CLICK_STD_M, CLICK_STD_RAD = 0.3, 0.1


class Page:
    def __init__(self, path: Path) -> None:
        self.path = path
        self.seen: dict[str, dict] = {}
        self.lock = threading.Lock()

    def on_pose(self, key: str, msg: Message) -> None:
        assert isinstance(msg, PoseEstimate)
        robot = key.split("/")[1]
        with self.lock:
            entry = self.seen.setdefault(robot, {"n": 0})
            entry.update(n=entry["n"] + 1, last_s=time.time(), pose=[msg.x_m, msg.y_m, msg.yaw_rad],
                         status=int(msg.status))  # fmt: skip

    def write(self) -> None:
        while True:
            with self.lock:
                text = json.dumps(self.seen)
            tmp = self.path.with_suffix(".tmp")
            tmp.write_text(text)
            tmp.replace(self.path)
            time.sleep(0.2)


def click(bus: Bus, robot: str, x_m: float, y_m: float, yaw_rad: float) -> None:
    msg = InitialPose(x_m=x_m, y_m=y_m, yaw_rad=yaw_rad)
    var_xy, var_yaw = CLICK_STD_M**2, CLICK_STD_RAD**2
    msg.covariance.extend([var_xy, 0, 0, 0, var_xy, 0, 0, 0, var_yaw])
    msg.header.frame_id = "map"  # no stamp: the page does not know the robot's (simulated) clock
    bus.publish("initial_pose", msg, robot=robot)


def main(path: Path) -> None:
    page = Page(path)
    with Bus.open(BusConfig(mode="client", connect=[BASE_LOCAL]), "base", "operator") as bus:
        bus.subscribe_stream("pose", page.on_pose, robot="*")
        threading.Thread(target=page.write, daemon=True).start()
        print("watching", flush=True)
        for line in sys.stdin:
            words = line.split()
            if len(words) == 5 and words[0] == "pose":
                click(bus, words[1], *map(float, words[2:5]))
                print(f"clicked {words[1]}", flush=True)


if __name__ == "__main__":
    main(Path(sys.argv[1]))
