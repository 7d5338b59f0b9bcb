"""The recorder as a service (``sextant run recorder``): records the configured key expressions into
one MCAP file per run, until stopped."""

from __future__ import annotations

from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path

from sextant.services.bus.shell import ServiceContext
from sextant.services.recorder.live import check_keyexprs, drawn_map, laser_mount, record


@dataclass
class RecorderConfig:
    keyexprs: list[str] = field(default_factory=lambda: ["sx/**"])
    directory: Path | None = None
    """Where recordings go; default ``<data_dir>/recordings``."""
    map_path: Path | None = None
    """The DXF drawn into each recording for Foxglove (``map/foxglove``); default: the ``[estimator]``
    table's ``map_path`` if the config has one."""

    def validate(self) -> None:
        if not self.keyexprs:
            raise ValueError("keyexprs: record at least one key expression")
        try:
            check_keyexprs(self.keyexprs)
        except ValueError as exc:
            raise ValueError(f"keyexprs: {exc}") from None


def run(ctx: ServiceContext) -> None:
    config = ctx.table(RecorderConfig)
    directory = config.directory or ctx.service.data_dir / "recordings"
    directory.mkdir(parents=True, exist_ok=True)
    stamp = datetime.fromtimestamp(ctx.now_ns() / 1e9, UTC).strftime("%Y%m%dT%H%M%SZ")
    out = directory / f"{ctx.robot}-{stamp}.mcap"
    mount = laser_mount(ctx.tables, ctx.config_path)
    world = drawn_map(ctx.tables, config.map_path, f"{ctx.config_path} [recorder]")
    stats = record(ctx.bus, config.keyexprs, out, ctx.stop, mount, world)
    ctx.counters["recorded"] = stats.messages
