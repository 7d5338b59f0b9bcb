"""Recording from the bus into MCAP, and replaying MCAP onto the bus.

The recorder stores each sample's raw protobuf bytes with the type from its encoding, stamped with the
time it arrived; replay republishes the same bytes on the same (or remapped) keys, at the recorded
pace scaled by ``rate`` or as fast as possible.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import zenoh

from sextant.services.bus import streams as st
from sextant.services.bus.session import Bus, Received
from sextant.services.recorder.foxglove import DEFAULT_LASER_MOUNT, MAP_TOPIC, map_scene
from sextant.services.recorder.mcap_io import RecordingDamaged, RecordingWriter, read_recording
from sextant.world.map import MapReadError, WorldMap, read_dxf

log = logging.getLogger(__name__)

RECORD_QOS = st.Qos(drop=False, queue=65536)
"""A recorder must keep up, not drop: a deep FIFO per subscription."""
REPLAY_QOS = st.Qos(drop=False)


@dataclass
class RecordStats:
    messages: int = 0
    skipped_untyped: int = 0


def check_keyexprs(keyexprs: list[str]) -> None:
    """Raise ValueError naming the first key expression Zenoh refuses, and why."""
    for keyexpr in keyexprs:
        try:
            zenoh.KeyExpr(keyexpr)
        except zenoh.ZError as exc:
            why = str(exc).split(" at /", 1)[0]  # the rest is the Rust source location
            raise ValueError(f"{keyexpr!r} is not a Zenoh key expression: {why}") from None


def laser_mount(tables: Mapping[str, Any], where: str) -> tuple[float, float, float]:
    """The laser's (x_m, y_m, yaw_rad) on the robot from a config's ``[estimator]`` table (where the
    robot's laser mount is configured), for the recording's base_link → laser transform."""
    table = tables.get("estimator") or {}
    mount = []
    for key, default in zip(("mount_x_m", "mount_y_m", "mount_yaw_rad"), DEFAULT_LASER_MOUNT, strict=True):
        value = table.get(key, default)
        if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
            raise ValueError(f"{where} [estimator] {key}: must be a finite number, got {value!r}")
        mount.append(float(value))
    return mount[0], mount[1], mount[2]


def drawn_map(tables: Mapping[str, Any], path: str | Path | None, where: str) -> WorldMap | None:
    """The map to draw into a recording: ``path``, else the ``[estimator]`` table's ``map_path`` (the
    map the robot localises on), else none. A map that cannot be read is an error naming it."""
    path = path or (tables.get("estimator") or {}).get("map_path")
    if not path:
        return None
    try:
        return read_dxf(path)
    except (OSError, MapReadError) as exc:
        raise ValueError(f"{where}: the map to draw into the recording, {path}: {exc}") from None


def record(
    bus: Bus,
    keyexprs: list[str],
    out: Path,
    stop: threading.Event,
    laser_mount: tuple[float, float, float] = DEFAULT_LASER_MOUNT,
    world: WorldMap | None = None,
) -> RecordStats:
    """Record every sample on ``keyexprs`` until ``stop`` is set. Samples without a protobuf type
    in their encoding cannot be decoded later and are counted, not recorded. ``world`` is drawn first,
    for Foxglove (``map/foxglove``)."""
    stats = RecordStats()
    lock = threading.Lock()
    with RecordingWriter(out, laser_mount=laser_mount) as writer:
        if world is not None:
            now_ns = time.time_ns()
            writer.write_view(MAP_TOPIC, map_scene(world, now_ns), now_ns, world.report.source or "map")

        def on_sample(rx: Received) -> None:
            with lock:
                if not rx.type_name:
                    stats.skipped_untyped += 1
                    return
                writer.write(rx.key, rx.type_name, rx.payload, time.time_ns())
                stats.messages += 1

        subs = [bus.subscribe_raw(k, on_sample, RECORD_QOS) for k in keyexprs]
        while not stop.wait(1.0):  # a chunk is on disk at most a second after its messages came
            with lock:
                writer.flush()
        for sub in subs:
            sub.close()
    return stats


def parse_remap(pairs: list[str]) -> list[tuple[str, str]]:
    """``["sx/r1=sx/r2"]`` → prefix replacements, checked."""
    out = []
    for pair in pairs:
        src, sep, dst = pair.partition("=")
        if not sep or not src or not dst:
            raise ValueError(f"--remap {pair!r}: expected FROM=TO, e.g. sx/r1=sx/r2")
        try:
            check_keyexprs([src.rstrip("/"), dst.rstrip("/")])
        except ValueError as exc:
            raise ValueError(f"--remap {pair!r}: {exc}") from None
        out.append((src.rstrip("/"), dst.rstrip("/")))
    return out


def remap_key(key: str, remaps: list[tuple[str, str]]) -> str:
    for src, dst in remaps:
        if key == src or key.startswith(src + "/"):
            return dst + key[len(src) :]
    return key


def replay(
    bus: Bus,
    path: Path,
    rate: float | None,
    remaps: list[tuple[str, str]],
    stop: threading.Event,
    sleep: Callable[[float], object] = time.sleep,
) -> tuple[int, RecordingDamaged | None]:
    """Republish a recording; ``rate=None`` is as fast as possible. Returns the count and any damage
    (everything before the damage has been replayed)."""
    count = 0
    start_wall = time.monotonic()
    first_log: int | None = None
    try:
        for msg in read_recording(path):
            if stop.is_set():
                break
            if rate is not None:
                first_log = msg.log_time_ns if first_log is None else first_log
                due = start_wall + (msg.log_time_ns - first_log) / 1e9 / rate
                delay = due - time.monotonic()
                if delay > 0:
                    sleep(delay)
            bus.put_raw(remap_key(msg.topic, remaps), msg.payload, msg.type_name, REPLAY_QOS)
            count += 1
    except RecordingDamaged as damage:
        return count, damage
    return count, None
