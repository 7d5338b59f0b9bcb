"""The ``aggregator`` base service: runs :class:`FleetFusion` on the bus and publishes joint estimates
at ``sx/base/detections/phone/<bssid>`` (``sextant run aggregator --robot base``), and every artifact's
heat map at ``sx/base/heatmap``: a changed map at most once per ``heatmap_period_s``, and every map again
each ``HEATMAP_REPEAT`` periods so that a page opened late fills in."""

from __future__ import annotations

import logging
import threading

from google.protobuf.message import Message

from sextant.services.basestation.fusion import FleetFusion, FusionConfig
from sextant.services.bus import streams as st
from sextant.services.bus.shell import ServiceContext

log = logging.getLogger(__name__)
HEATMAP_REPEAT = 5


class HeatMapPublisher:
    """Remembers what each artifact's map last was, so only changes go out between full rounds."""

    def __init__(self, fusion: FleetFusion, lock: threading.Lock) -> None:
        self.fusion = fusion
        self.lock = lock
        self.sent: dict[tuple[str, int], bytes] = {}
        self.rounds = 0

    def due(self) -> list[Message]:
        with self.lock:
            maps = self.fusion.heat_maps()
        full = self.rounds % HEATMAP_REPEAT == 0
        self.rounds += 1
        out = []
        for m in maps:
            body = f"{m.origin_x},{m.origin_y},{m.resolution_m},{m.width}".encode() + m.cells
            if full or self.sent.get((m.artifact_id, m.floor)) != body:
                self.sent[m.artifact_id, m.floor] = body
                out.append(m)
        return out


def run(ctx: ServiceContext) -> None:
    fusion = FleetFusion(ctx.table(FusionConfig, "aggregator"), ctx.robot)
    lock = threading.Lock()

    def on_message(key: str, msg: Message) -> None:
        with lock:
            outputs = fusion.handle(key, msg)
        for out in outputs:
            ctx.bus.put(st.robot_key(fusion.robot, out.stream), out.msg, st.RECORD)

    for keyexpr, typ in fusion.inputs().items():
        ctx.bus.subscribe(keyexpr, on_message, typ, st.RECORD)
    heat = HeatMapPublisher(fusion, lock)
    stream = st.stream("heatmap")
    key = st.robot_key(st.BASE, "heatmap")
    while not ctx.stop.wait(fusion.config.heatmap_period_s):
        for m in heat.due():
            ctx.bus.put(key, m, stream.qos)
