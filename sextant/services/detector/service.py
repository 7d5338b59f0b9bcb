"""Process shell of the detector: ``sextant run detector --robot r1 --config FILE`` (``[detector]``).

Like ``bus.shell.run_core``, plus a timer that runs the core's full restart search
(``DetectorCore.refine``) every ``refine_period_s``, under the same lock, off the per-scan path.
"""

from __future__ import annotations

import threading

from google.protobuf.message import Message

from sextant.services.bus import streams as st
from sextant.services.bus.shell import ServiceContext
from sextant.services.detector.core import DetectorConfig, DetectorCore


def run(ctx: ServiceContext) -> None:
    config = ctx.table(DetectorConfig)
    core = DetectorCore(ctx.robot, config, config.wall_map())
    lock = threading.Lock()

    def on_message(key: str, msg: Message) -> None:
        with lock:
            outputs = core.handle(key, msg)
        ctx.emit(outputs)

    for keyexpr, typ in core.inputs().items():
        stream = st.stream_for_key(keyexpr.replace("*", "x"))
        ctx.bus.subscribe(keyexpr, on_message, typ, stream.qos if stream else None)
    while not ctx.stop.wait(config.refine_period_s):
        with lock:
            outputs = core.refine(ctx.now_ns())
        ctx.emit(outputs)
