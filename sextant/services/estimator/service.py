"""``sextant run estimator``: the hall estimator on the bus.

Reads the ``[estimator]`` table (``map_path`` names the given map, a DXF in the CAD frame), loads the
map once, with what a venue survey left of each entity's CAD error (``survey.read_surveyed``), and
drives :class:`~sextant.services.estimator.core.EstimatorCore` from ``odom``, ``scan`` and
``initial_pose``; publishes ``pose`` at odometry rate.
"""

from __future__ import annotations

import logging

from sextant.services.bus.config import ConfigError
from sextant.services.bus.shell import ServiceContext, run_core
from sextant.services.estimator.core import EstimatorConfig, EstimatorCore
from sextant.services.estimator.globalinit import movable_walls
from sextant.services.estimator.mapmodel import MapModel
from sextant.services.estimator.survey import read_surveyed

log = logging.getLogger(__name__)


def run(ctx: ServiceContext) -> None:
    config = ctx.table(EstimatorConfig)
    if not config.map_path:
        raise ConfigError(f"{ctx.config_path} [estimator]: map_path is required (the given map, a DXF)")
    world, surveyed = read_surveyed(config.map_path)
    model = MapModel.from_world(world, surveyed)
    log.info(
        "map %s: %d wall lines, %d pillars, %d grid points, %d entities surveyed",
        config.map_path,
        len(model.walls),
        len(model.pillars),
        len(model.grid_m),
        len(surveyed),
    )
    core = EstimatorCore(ctx.robot, model, config)
    core.movable_walls = movable_walls(world, model)  # global initialisation does not trust them
    run_core(ctx, core)
