"""The recorder as a service (``sextant run recorder``): records the configured key expressions into
one MCAP file per run, until stopped."""

from __future__ import annotations

from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path

from sextant.services.bus.shell import ServiceContext
from sextant.services.recorder.live import check_keyexprs, laser_mount, record


@dataclass
class RecorderConfig:
    keyexprs: list[str] = field(default_factory=lambda: ["sx/**"])
    directory: Path | None = None
    """Where recordings go; default ``<data_dir>/recordings``."""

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
    stats = record(ctx.bus, config.keyexprs, out, ctx.stop, mount)
    ctx.counters["recorded"] = stats.messages
