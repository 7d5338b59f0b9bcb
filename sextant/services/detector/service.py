"""Process shell of the detector: ``sextant run detector --robot r1 --config FILE`` (``[detector]``)."""

from __future__ import annotations

from sextant.services.bus.shell import ServiceContext, run_core
from sextant.services.detector.core import DetectorConfig, DetectorCore


def run(ctx: ServiceContext) -> None:
    config = ctx.table(DetectorConfig)
    run_core(ctx, DetectorCore(ctx.robot, config, config.wall_map()))
