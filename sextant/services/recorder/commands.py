"""CLI commands of the recorder: ``sextant info``, ``sextant record`` and ``sextant replay``.

``sextant info FILE.mcap [--json]`` prints the channels, counts, duration and schema names of a recording;
for a damaged file it prints what is readable and where the damage is, and exits with 1.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
import time
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from sextant.errors import CommandError
from sextant.services.bus.config import from_table, load_toml
from sextant.services.bus.session import Bus, BusConfig
from sextant.services.recorder.live import check_keyexprs, drawn_map, laser_mount, parse_remap, record, replay
from sextant.services.recorder.mcap_io import RecordingDamaged, RecordingInfo, recording_info
from sextant.world.map import WorldMap

EXIT_DAMAGED = 1
_NS_PER_S = 1_000_000_000


def register(sub: argparse._SubParsersAction) -> None:
    register_info(sub)
    register_record(sub)
    register_replay(sub)


# --- sextant record / replay -----------------------------------------------------------------------


def _bus_config(path: str | None) -> BusConfig:
    tables = load_toml(path) if path else {}
    return from_table(BusConfig, tables.get("bus"), f"{path or '<defaults>'} [bus]")


def _mount_and_map(args: argparse.Namespace) -> tuple[tuple[float, float, float], WorldMap | None]:
    """The laser's mount and the map to draw, from ``--config``'s ``[estimator]`` table and ``--map``."""
    tables = load_toml(args.config) if args.config else {}
    where = args.config or "<defaults>"
    try:
        return laser_mount(tables, where), drawn_map(tables, args.map, "--map" if args.map else where)
    except ValueError as exc:
        raise CommandError(str(exc)) from None


def _stop_on_signals(stop: threading.Event) -> None:
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())


def register_record(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("record", help="record key expressions from the bus into MCAP")
    p.add_argument("keyexprs", nargs="+", metavar="KEYEXPR", help="e.g. 'sx/r1/**'")
    p.add_argument("-o", "--output", required=True, type=Path, help="the .mcap file to write")
    p.add_argument("--duration", type=float, help="seconds to record (default: until Ctrl-C)")
    p.add_argument(
        "--config",
        help="TOML: [bus] says how to reach the bus, [estimator] mount_* where the laser sits",
    )
    p.add_argument(
        "--map",
        type=Path,
        help="DXF drawn into the recording for Foxglove (default: --config's [estimator] map_path)",
    )
    p.set_defaults(func=cmd_record)


def _check_record_args(args: argparse.Namespace) -> None:
    try:
        check_keyexprs(args.keyexprs)
    except ValueError as exc:
        raise CommandError(str(exc)) from None
    if args.duration is not None and args.duration <= 0:
        raise CommandError(f"--duration {args.duration}: must be positive")
    out: Path = args.output
    if out.is_dir():
        raise CommandError(f"-o {out}: is a directory; name the .mcap file to write")
    if not out.absolute().parent.is_dir():
        raise CommandError(f"-o {out}: directory {out.absolute().parent} does not exist")


def cmd_record(args: argparse.Namespace) -> int:
    _check_record_args(args)
    mount, world = _mount_and_map(args)
    stop = threading.Event()
    _stop_on_signals(stop)
    if args.duration is not None:
        threading.Timer(args.duration, stop.set).start()
    with Bus.open(_bus_config(args.config), "base", "record") as bus:
        stats = record(bus, args.keyexprs, args.output, stop, mount, world)
    print(f"recorded {stats.messages} messages to {args.output}", file=sys.stderr)
    if stats.skipped_untyped:
        print(f"skipped {stats.skipped_untyped} samples without a protobuf type", file=sys.stderr)
    return 0


def register_replay(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("replay", help="publish a recording on the bus again")
    p.add_argument("file", type=Path, help="recording (.mcap)")
    pace = p.add_mutually_exclusive_group()
    pace.add_argument("--rate", type=float, default=1.0, help="speed factor (default 1: as recorded)")
    pace.add_argument("--fast", action="store_true", help="as fast as possible")
    p.add_argument(
        "--remap", action="append", default=[], metavar="FROM=TO", help="key prefix, e.g. sx/r1=sx/r2"
    )
    p.add_argument("--start-delay", type=float, default=1.0, help="seconds to let subscribers connect first")
    p.add_argument("--config", help="TOML whose [bus] table says how to reach the bus")
    p.set_defaults(func=cmd_replay)


def cmd_replay(args: argparse.Namespace) -> int:

    if args.rate <= 0:
        raise CommandError(f"--rate {args.rate}: must be positive")
    try:
        remaps = parse_remap(args.remap)
    except ValueError as exc:
        raise CommandError(str(exc)) from None
    if not args.file.is_file():
        raise CommandError(f"cannot read {args.file}: no such file")
    stop = threading.Event()
    _stop_on_signals(stop)
    with Bus.open(_bus_config(args.config), "base", "replay") as bus:
        time.sleep(args.start_delay)
        count, damage = replay(bus, args.file, None if args.fast else args.rate, remaps, stop)
    print(f"replayed {count} messages from {args.file}", file=sys.stderr)
    if damage is not None:
        print(f"sextant replay: {damage}", file=sys.stderr)
        return EXIT_DAMAGED
    return 0


# --- sextant info ----------------------------------------------------------------------------------


def register_info(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "info",
        help="describe a recording (channels, counts, duration, damage)",
        description="Describe an MCAP recording. Exit code 1 if the file is damaged.",
    )
    p.add_argument("file", help="recording (.mcap)")
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    p.set_defaults(func=cmd_info)


def cmd_info(args: argparse.Namespace) -> int:

    try:
        info = recording_info(args.file)
    except OSError as exc:
        raise CommandError(f"cannot read {args.file}: {exc.strerror or exc}") from None
    print(json.dumps(info_as_json(info), indent=2) if args.json else format_info(info))
    return EXIT_DAMAGED if info.damage is not None else 0


def damage_as_json(damage: RecordingDamaged) -> dict[str, Any]:
    return {
        "offset_bytes": damage.offset_bytes,
        "reason": damage.reason,
        "messages_readable": damage.messages_readable,
        "message": str(damage),
    }


def info_as_json(info: RecordingInfo) -> dict[str, Any]:
    return {
        "path": info.path,
        "size_bytes": info.size_bytes,
        "library": info.library,
        "message_count": info.message_count,
        "chunk_count": info.chunk_count,
        "compression": list(info.compression),
        "start_time_ns": info.start_time_ns,
        "end_time_ns": info.end_time_ns,
        "duration_ns": info.duration_ns,
        "has_summary": info.has_summary,
        "indexed_message_count": info.indexed_message_count,
        "channels": [
            {
                "id": c.channel_id,
                "topic": c.topic,
                "type": c.type_name,
                "schema_encoding": c.schema_encoding,
                "message_encoding": c.message_encoding,
                "message_count": c.message_count,
                "companion_of": c.companion_of,
            }
            for c in info.channels
        ],
        "damage": None if info.damage is None else damage_as_json(info.damage),
    }


def format_time_ns(stamp_ns: int | None) -> str:
    if stamp_ns is None:
        return "-"
    seconds, nanos = divmod(stamp_ns, _NS_PER_S)
    utc = datetime.fromtimestamp(seconds, tz=UTC).strftime("%Y-%m-%dT%H:%M:%S")
    return f"{utc}.{nanos:09d}Z ({stamp_ns} ns)"


def _channel_table(info: RecordingInfo) -> list[str]:
    topic_width = max([len("topic"), *(len(c.topic) for c in info.channels)])
    type_width = max([len("type"), *(len(c.type_name) for c in info.channels)])
    lines = [f"  {'id':>3}  {'topic':<{topic_width}}  {'type':<{type_width}}  {'messages':>8}"]
    for c in info.channels:
        note = f"  (Foxglove view of {c.companion_of})" if c.companion_of else ""
        row = f"  {c.channel_id:>3}  {c.topic:<{topic_width}}  {c.type_name:<{type_width}}"
        lines.append(f"{row}  {c.message_count:>8}{note}")
    return lines


def format_info(info: RecordingInfo) -> str:
    """The human-readable report of ``sextant info``."""
    compression = ", ".join(info.compression) or "-"
    lines = [
        f"file       {info.path} ({info.size_bytes} bytes, written by {info.library or 'unknown'})",
        f"messages   {info.message_count} in {info.chunk_count} chunks ({compression})",
        f"start      {format_time_ns(info.start_time_ns)}",
        f"end        {format_time_ns(info.end_time_ns)}",
        f"duration   {info.duration_ns / _NS_PER_S:.3f} s",
        f"channels   {len(info.channels)}",
        *_channel_table(info),
    ]
    if info.damage is None:
        lines.append("state      ok" if info.has_summary else "state      ok, but no summary (not indexed)")
        return "\n".join(lines)
    lines.append(f"DAMAGED    {info.damage}")
    if info.indexed_message_count is not None:
        lines.append(f"           the file's index says it holds {info.indexed_message_count} messages")
    lines.append("           the counts above are what is readable before the damage")
    return "\n".join(lines)
