"""Process shell of the detector: ``sextant run detector --robot r1 --config FILE`` (``[detector]``).

``bus.shell.run_core`` with a timer that runs the core's full restart search (``DetectorCore.refine``)
every ``refine_period_s``, under the same lock, off the per-scan path.
"""

from __future__ import annotations

from sextant.services.bus.shell import ServiceContext, run_core
from sextant.services.detector.core import DetectorConfig, DetectorCore


def run(ctx: ServiceContext) -> None:
    config = ctx.table(DetectorConfig)
    core = DetectorCore(ctx.robot, config, config.wall_map())
    run_core(ctx, core, config.refine_period_s, core.refine)
